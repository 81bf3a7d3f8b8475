"""A run over the pty against the same run in process: `rig run S --port PTY` against `python -m emulator serve
IMAGE --pty --speed max`, and `rig run S` (the board in process), in pairs in the same run (issue 25: at most 2x).

    .venv/bin/python bench/pty_speed.py [--scenario S] [--repeat N]

Each pair runs the two one after the other (the order alternating between pairs, so that a change of the
box's load falls on both sides alike), each `rig run` as a fresh process with the same flags. Printed per
run: the `rig run` process's wall and CPU, the serving emulator's CPU (from its start, which includes its
warm-up, to its exit after the run), the run's steps (the two must agree: the same learning), and the
ratio pty / in process of the wall times; then the median ratio, and the box's load average before and
after. The pty run reads the EEPROM back over the link (683 EE_READ for 32 KB) and the Q table at every
evaluation (Q_READ), which the in-process run reads with its memory probe: the pty run has that much more
to do, on both sides of the pty.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMAGE = ROOT / "firmware" / "robot.ihx"
SCENARIO = ROOT / "scenarios" / "paper-10x10-four-obstacles.yaml"
RIG = Path(sys.executable).with_name("rig")
SERVE_READY_S = 240      # the server prints its pty once the compiled executor is loaded


def timed(argv: list[str]) -> tuple[float, float, str]:
    """Run a process to its end: (wall s, CPU s user + system, stdout)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    chunks: dict[int, list[bytes]] = {proc.stdout.fileno(): [], proc.stderr.fileno(): []}
    open_fds = set(chunks)
    while open_fds:     # read both pipes to their end (a full pipe would stall the run)
        ready, _, _ = select.select(list(open_fds), [], [])
        for fd in ready:
            chunk = os.read(fd, 65536)
            if chunk:
                chunks[fd].append(chunk)
            else:
                open_fds.discard(fd)
    out, err = (b"".join(chunks[f.fileno()]) for f in (proc.stdout, proc.stderr))
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"{' '.join(argv)} failed: {err.decode()[-2000:]}")
    return wall, usage.ru_utime + usage.ru_stime, out.decode()


def steps_of(doc: str) -> int:
    return json.loads(doc)["runs"][0]["summary"]["steps"]


def in_process(scenario: Path, out: Path) -> dict:
    wall, cpu, doc = timed([str(RIG), "run", str(scenario), "--out", str(out), "--force", "--json"])
    return {"wall": wall, "cpu": cpu, "steps": steps_of(doc)}


def over_pty(scenario: Path, out: Path) -> dict:
    serve = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--speed", "max"],
                             stdout=subprocess.PIPE, cwd=ROOT)
    try:
        ready, _, _ = select.select([serve.stdout], [], [], SERVE_READY_S)
        if not ready:
            sys.exit("emulator serve printed no pty")
        pty = serve.stdout.readline().decode().strip()
        wall, cpu, doc = timed([str(RIG), "run", str(scenario), "--port", pty, "--out", str(out), "--force",
                                "--json"])
    finally:
        serve.send_signal(signal.SIGTERM)
    _, status, usage = os.wait4(serve.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit("emulator serve did not exit cleanly")
    return {"wall": wall, "cpu": cpu, "serve_cpu": usage.ru_utime + usage.ru_stime, "steps": steps_of(doc)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=SCENARIO)
    ap.add_argument("--repeat", type=int, default=3, help="pairs of runs (default %(default)s)")
    args = ap.parse_args()
    print(f"{args.scenario.name}, {args.repeat} pairs; load average before: {os.getloadavg()}")
    ratios = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.repeat):
            order = ("in process", "pty") if k % 2 == 0 else ("pty", "in process")
            got = {}
            for side in order:
                run = in_process if side == "in process" else over_pty
                got[side] = run(args.scenario, Path(tmp) / f"{side.replace(' ', '-')}.mcap")
            a, b = got["in process"], got["pty"]
            if a["steps"] != b["steps"]:
                sys.exit(f"the two runs learned differently: {a['steps']} against {b['steps']} steps")
            ratios.append(b["wall"] / a["wall"])
            print(f"pair {k + 1}: in process {a['wall']:.2f} s wall, {a['cpu']:.2f} s CPU | pty {b['wall']:.2f} s wall, "
                  f"rig {b['cpu']:.2f} s CPU, serve {b['serve_cpu']:.2f} s CPU | {a['steps']} steps | "
                  f"pty / in process {ratios[-1]:.2f}x wall", flush=True)
    print(f"median pty / in process: {statistics.median(ratios):.2f}x wall; load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
