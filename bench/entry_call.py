"""What a call of the run loop from Python costs on each back end of the compiled entries: the C entries
(emulator/cgen.py, through ctypes) and numba's dispatcher (EMULATOR_AOT=0), in fresh processes, interleaved.

    .venv/bin/python bench/entry_call.py [--calls 20000] [--rounds 3]

Each process opens a Core on firmware/robot.ihx on the interpreter, runs it past its start-up, then times
--calls calls of Core.run with an instruction limit already reached (the loop's set-up and its checks, no
instruction: what the board pays per call on top of the instructions; a 10x10 run makes about 1,400 calls)
and the same number of one-instruction calls. Prints microseconds of CPU per call, the best of --rounds
processes per back end.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = """
import sys, time
from emulator.core import Core
from emulator.hexfile import load_image
from emulator.jit import compiled
core = Core(load_image(sys.argv[1]), engine="interp")
core.run(max_instructions=200_000)
calls = int(sys.argv[2])
for n in (0, 1):
    core.run(max_instructions=n)                 # (the first call of each: its conversions, numba's typing)
    t = time.process_time()
    for _ in range(calls):
        core.run(max_instructions=n)
    print(n, (time.process_time() - t) / calls * 1e6)
print("engine", compiled.engine(), "numba" in sys.modules)
"""


def measure(aot: str, calls: int) -> tuple[dict[int, float], str]:
    proc = subprocess.run([sys.executable, "-c", PROBE, str(ROOT / "firmware" / "robot.ihx"), str(calls)], cwd=ROOT,
                          capture_output=True, text=True, env={**os.environ, "EMULATOR_AOT": aot}, timeout=1800)
    if proc.returncode != 0:
        raise SystemExit(f"error: the probe failed: {(proc.stderr.strip().splitlines() or ['?'])[-1]}")
    out, engine = {}, ""
    for line in proc.stdout.splitlines():
        key, rest = line.split(" ", 1)
        if key == "engine":
            engine = rest
        else:
            out[int(key)] = float(rest)
    return out, engine


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20_000)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    best: dict[str, dict[int, float]] = {}
    engines: dict[str, str] = {}
    for _ in range(args.rounds):
        for aot in ("1", "0"):
            times, engines[aot] = measure(aot, args.calls)
            for n, us in times.items():
                best.setdefault(aot, {})[n] = min(best.get(aot, {}).get(n, us), us)
    for aot, label in (("1", "C entries"), ("0", "numba (EMULATOR_AOT=0)")):
        print(f"{label:24s}: Core.run {best[aot][0]:6.2f} us CPU per call with no instruction, "
              f"{best[aot][1]:6.2f} us with one (best of {args.rounds}; {engines[aot]})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
