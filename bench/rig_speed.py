"""Rig speed: a scenario to convergence on the emulated board, with logging on and off.

    .venv/bin/python bench/rig_speed.py [SCENARIO] [--repeat N] [--startup N] [--cli N] [--profile]

Prints wall time, robot (emulated) time, robot time / wall time, learning steps per wall second, the
cost of logging (CPU and wall time with the log against without; on a shared machine the CPU time of this
process is the steadier measure), and where the CPU time of a run without logging goes: inside the
compiled loop (Core.run) or in the Python around it (runner, world, judge, link, the board's host side),
per learning step. The first run also warms the numba JIT cache and is not counted. Start-up: a fresh
`python` process that does what `rig run` does before the first frame (import the CLI, build its parser with
every subcommand, open the emulated board, wait for BOOT), best of --startup runs, wall and CPU.
--cli N: the whole `rig run SCENARIO` command in a fresh process, best of N: wall and CPU (user+sys), beside the
in-process run it contains (start-up, the run, the PNG plot of the log, the report: what the issue's wall
figure is about).
--profile adds where the wall time goes (cProfile, by module group: emulator, link, logging, world/runner).
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emulator.board import Board  # noqa: E402
from emulator.core import Core, compiled  # noqa: E402  (compiled: the set, its C back end attached)
from emulator.jit import AOT_ENV  # noqa: E402
from rig import log as L  # noqa: E402
from rig.run import RunOptions, run_scenario  # noqa: E402
from rig.world.scenario import load_scenario  # noqa: E402

DEFAULT_SCENARIO = ROOT / "scenarios" / "paper-10x10-four-obstacles.yaml"
WALL_BUDGET_S = 30.0
LOG_COST_BUDGET = 0.10
STARTUP_BUDGET_S = 1.0   # issue 10: start-up under 1 s with a warm cache
# What `rig run` does before the first frame from the board, in a fresh interpreter (prints wall and CPU s).
STARTUP_CODE = """
import time
t0 = time.perf_counter()
from rig import cli
cli.build_parser()
from rig.board.connection import Connection
from rig.board.link import emu_url
from rig.world.scenario import load_scenario
sc = load_scenario({scenario!r})
board = Connection(emu_url(sc.robot.firmware, None, sc.learning.seed), sc.robot.baud, "rts", None)
assert board.first_boot() is not None
print(time.perf_counter() - t0, time.process_time())
"""
GROUPS = (("emulator", "/emulator/"), ("logging (rig/log/, mcap, json)", "/rig/log/"),
          ("logging (rig/log/, mcap, json)", "/mcap/"), ("logging (rig/log/, mcap, json)", "/json/"),
          ("link (rig/board/link.py, rig/board/protocol.py, pyserial)", "/rig/board/link.py"),
          ("link (rig/board/link.py, rig/board/protocol.py, pyserial)", "/rig/board/protocol.py"),
          ("link (rig/board/link.py, rig/board/protocol.py, pyserial)", "/serial/"),
          ("runner and world (rig/run/runner.py, rig/world/grid.py)", "/rig/run/runner.py"),
          ("runner and world (rig/run/runner.py, rig/world/grid.py)", "/rig/world/grid.py"),
          ("runner and world (rig/run/runner.py, rig/world/grid.py)", "/rig/judge/judge.py"))


def one_run(sc, logging: bool, tmp: Path, tag: str):
    opts = RunOptions(out=tmp / f"{tag}.mcap", logging=logging)
    exits = Board.loop_exits.count
    t0, c0 = time.perf_counter(), time.process_time()
    res = run_scenario(sc, sc.learning.methods[-1], opts)
    return res, time.perf_counter() - t0, time.process_time() - c0, Board.loop_exits.count - exits


def compiled_loop_split(sc, tmp: Path) -> tuple[float, float, int]:
    """(CPU s of a run without logging, CPU s of it inside Core.run, firmware instructions it executed)."""
    inside = 0.0
    instructions = 0
    run = Core.run

    def timed_run(self, *args, **kwargs):
        nonlocal inside, instructions
        c, i = time.process_time(), self.instructions
        try:
            return run(self, *args, **kwargs)
        finally:
            inside += time.process_time() - c
            instructions += self.instructions - i

    Core.run = timed_run
    try:
        _, _, cpu, _ = one_run(sc, False, tmp, "split")
    finally:
        Core.run = run
    return cpu, inside, instructions


def log_writer_cpu(sc, tmp: Path) -> tuple[float, float, int]:
    """(CPU s of a run with logging, CPU s of it inside the log writer: JSON, MCAP records, zstd, the
    Foxglove mirror; messages written). Steadier than the difference of two runs on a shared machine: both
    figures come from the same run."""
    inside = 0.0
    messages = 0
    depth = 0  # LogWriter.log calls message and flush_if_pending calls flush: count the outer call only
    originals = {name: getattr(L.LogWriter, name)
                 for name in ("__init__", "message", "metadata", "attachment", "flush", "flush_if_pending", "close")}

    def timed(method):
        def call(self, *args, **kwargs):
            nonlocal inside, depth, messages
            messages += method is originals["message"]
            depth += 1
            c = time.process_time()
            try:
                return method(self, *args, **kwargs)
            finally:
                depth -= 1
                if depth == 0:
                    inside += time.process_time() - c
        return call

    for name, method in originals.items():
        setattr(L.LogWriter, name, timed(method))
    try:
        _, _, cpu, _ = one_run(sc, True, tmp, "writer")
    finally:
        for name, method in originals.items():
            setattr(L.LogWriter, name, method)
    return cpu, inside, messages


def startup(scenario: str, runs: int, aot: bool = True) -> tuple[float, float]:
    """Best (wall s, CPU s) of `runs` fresh processes doing what `rig run` does up to the first frame, on the
    emulator's C entries when there (emulator/cgen.py; or on numba: aot=False)."""
    best = (float("inf"), float("inf"))
    for _ in range(runs):
        out = subprocess.run([sys.executable, "-c", STARTUP_CODE.format(scenario=scenario)], cwd=ROOT,
                             capture_output=True, text=True, check=True,
                             env={**os.environ, AOT_ENV: "1" if aot else "0"}).stdout.split()
        wall, cpu = float(out[0]), float(out[1])
        best = min(best, (wall, cpu))
    return best


def cli_run(scenario: str, runs: int, tmp: Path) -> tuple[float, float]:
    """Best (wall s, CPU s of the child: user + sys) of `runs` whole `rig run SCENARIO --out ...` processes."""
    rig = Path(sys.executable).with_name("rig")
    command = [str(rig)] if rig.exists() else [sys.executable, "-c", "import sys; from rig.cli import main; "
                                                                    "sys.exit(main())"]
    best = (float("inf"), float("inf"))
    for i in range(runs):
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run([*command, "run", scenario, "--out", str(tmp / f"cli{i}.mcap")], cwd=ROOT,
                       capture_output=True, check=True)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime
        best = min(best, (wall, cpu))
    return best


def profile_groups(prof: cProfile.Profile) -> list[tuple[str, float]]:
    st = pstats.Stats(prof)
    totals: dict[str, float] = {}
    for (filename, _line, _fn), (_cc, _nc, tt, _ct, _callers) in st.stats.items():
        group = "other (numba dispatch, builtins, ...)"
        for name, needle in GROUPS:
            if needle in filename:
                group = name
                break
        totals[group] = totals.get(group, 0.0) + tt
    return sorted(totals.items(), key=lambda kv: -kv[1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO))
    ap.add_argument("--repeat", type=int, default=2, help="timed runs per mode (the best counts)")
    ap.add_argument("--startup", type=int, default=3, metavar="N", help="start-up runs (0: none)")
    ap.add_argument("--cli", type=int, default=0, metavar="N", help="whole `rig run` processes (0: none)")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    sc = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        res, warm, _, _ = one_run(sc, True, tmp, "warmup")
        print(f"warm-up run (JIT cache): {warm:.2f} s wall")
        walls = {True: [], False: []}
        cpus = {True: [], False: []}
        for i in range(args.repeat):
            for logging in (True, False):
                res_i, wall, cpu, exits_i = one_run(sc, logging, tmp, f"r{i}-{logging}")
                walls[logging].append(wall)
                cpus[logging].append(cpu)
                if logging:
                    res, exits = res_i, exits_i
        s = res.summary
        best_on, best_off = min(walls[True]), min(walls[False])
        robot = s["robot_time_s"]
        print(f"scenario {sc.name} [{res.method}]: {'PASS' if res.ok else 'FAIL ' + ', '.join(res.failed)}")
        print(f"  episodes {s['episodes']}, learning steps {s['steps']}, converged after episode "
              f"{s['converged_episode']} ({s['converged_time_s'] and round(s['converged_time_s'], 1)} s robot time)")
        print(f"  wall time, logging on : {best_on:.2f} s  (runs: {', '.join(f'{w:.2f}' for w in walls[True])})")
        print(f"  wall time, logging off: {best_off:.2f} s  (runs: {', '.join(f'{w:.2f}' for w in walls[False])})")
        print(f"  robot time {robot:.1f} s; robot time / wall time = {robot / best_on:.1f}x (logging on)")
        print(f"  learning steps per wall second: {s['steps'] / best_on:.0f}")
        print(f"  exits from the compiled loop: {exits} ({exits / s['steps']:.1f} per learning step)")
        cost = (best_on - best_off) / best_on
        cpu_on, cpu_off = min(cpus[True]), min(cpus[False])
        cpu_cost = (cpu_on - cpu_off) / cpu_on
        print(f"  CPU time (this process), logging on / off: {cpu_on:.2f} s / {cpu_off:.2f} s")
        print(f"  logging cost: {100 * cpu_cost:.1f}% of the CPU time, {100 * cost:.1f}% of the wall time "
              f"(budget {100 * LOG_COST_BUDGET:.0f}%; the wall figure includes other processes' load)")
        cpu_all, cpu_loop, instructions = compiled_loop_split(sc, tmp)
        print(f"  CPU time without logging: {cpu_all:.2f} s = {cpu_loop:.2f} s inside the compiled loop (Core.run) "
              f"+ {cpu_all - cpu_loop:.2f} s of Python around it "
              f"({1e6 * (cpu_all - cpu_loop) / s['steps']:.0f} us per learning step; Python / loop = "
              f"{(cpu_all - cpu_loop) / cpu_loop:.2f}, the figure other processes' load disturbs least)")
        ticks = robot * 1000    # the firmware's 1 ms timer-0 tick (TICKS_PER_SECOND, firmware/include/board.h)
        print(f"  firmware instructions: {instructions / 1e6:.1f} M, {instructions / ticks:.0f} per robot millisecond "
              f"(one firmware tick), {instructions / s['steps']:.0f} per learning step; the compiled loop ran them "
              f"at {instructions / cpu_loop / 1e6:.1f} M/s, {1e6 * cpu_loop / ticks:.2f} us CPU per robot millisecond "
              f"(compare bench/firmware_tick.py, bench/loop_rate.py)")
        cpu_logged, cpu_writer, messages = log_writer_cpu(sc, tmp)
        print(f"  CPU time inside the log writer (rig/log/: JSON, MCAP, zstd, Foxglove mirror): {cpu_writer:.2f} s "
              f"of {cpu_logged:.2f} s = {100 * cpu_writer / cpu_logged:.1f}% of a run with logging, "
              f"{messages} messages ({1e6 * cpu_writer / max(messages, 1):.1f} us each; from one run: steadier "
              f"than the difference of two)")
        log_size = res.log_path.stat().st_size if res.log_path else 0
        print(f"  log size: {log_size / 1024:.0f} KB")
        print(f"  wall budget {WALL_BUDGET_S:.0f} s: {'met' if best_on <= WALL_BUDGET_S else 'MISSED'}")
        if args.startup > 0:
            wall, cpu = startup(str(Path(args.scenario).resolve()), args.startup)
            print(f"  start-up to the first frame (fresh process, compiled code warm, best of {args.startup}): "
                  f"{wall:.2f} s wall, {cpu:.2f} s CPU (budget {STARTUP_BUDGET_S:.0f} s: "
                  f"{'met' if wall <= STARTUP_BUDGET_S else 'MISSED'}; {compiled.engine()})")
            wall, cpu = startup(str(Path(args.scenario).resolve()), args.startup, aot=False)
            print(f"  the same on numba ({AOT_ENV}=0, numba cache warm): {wall:.2f} s wall, {cpu:.2f} s CPU")
        if args.cli > 0:
            wall, cpu = cli_run(str(Path(args.scenario).resolve()), args.cli, tmp)
            print(f"  the whole `rig run` (fresh process: start-up, the run, the log's PNG plot, the report; best of "
                  f"{args.cli}): {wall:.2f} s wall, {cpu:.2f} s CPU; the run inside it, in process: "
                  f"{best_on:.2f} s wall, {cpu_on:.2f} s CPU")
        if args.profile:
            prof = cProfile.Profile()
            prof.enable()
            one_run(sc, True, tmp, "profile")
            prof.disable()
            print("  where the wall time goes (cProfile, own time by group; profiling slows Python code):")
            total = sum(t for _, t in profile_groups(prof))
            for name, t in profile_groups(prof):
                print(f"    {name:50s} {t:7.2f} s  {100 * t / total:5.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
