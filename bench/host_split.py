"""Where the CPU of a learning step goes, with logging on: the rig's own Python (link, frame coding, world,
judge, messages, MCAP, progress) against the emulator's share (the compiled loop and the emulated board's
Python host side), per learning step.

    nice .venv/bin/python bench/host_split.py [SCENARIO] [--repeat N]

One warm-up run, then --repeat runs with nothing timed inside them (the best counts: the run's CPU), with the
compiled loop (Core.run) timed around each call, and with everything the rig calls on the emulated board timed
at the emu:// port's classes. The same run under cProfile then splits the CPU outside the loop by module
(each function's own time, tottime; a builtin's or a third-party function's goes to the groups of its
callers), its shares scaled to the run's CPU outside the loop (cProfile slows the Python it measures, not the
loop). The cross-check needs no profiler: the run's CPU less the board's time is the rig's, for the whole
run and for the learning episodes' step loops alone (Runner.drive of phase learn and the log's flush at
each episode's end, which encodes the steps' last messages: link, frame coding, world, judge, messages,
MCAP, progress, the target's list) apart from what the run does around them (start,
handshake, evaluations, the EEPROM read-back, the log's open and close: a run's set-up, whose own target is
bench/sweep_setup.py's). The timers read perf_counter (about 0.1 us), not process_time (a system call of
about 1.2 us, half of which would go to the side not being timed, thousands of times a run). The split's
shares are cProfile's times, which slow some code more than other code: the cross-check is the stricter.
All figures are divided by the run's learning steps. Target (issue 22): the rig's side at most 40 us of CPU
per learning step.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from emulator.core import Core  # noqa: E402
from rig.run.runner import RunOptions, run_scenario  # noqa: E402
from rig.world.scenario import load_scenario  # noqa: E402

DEFAULT_SCENARIO = ROOT / "scenarios" / "paper-10x10-four-obstacles.yaml"
TARGET_US = 40.0
# (group, path fragment): the first that matches a function's file names its group
GROUPS = (
    ("emulator: host side (emulator/*.py, the emu:// port)", "/emulator/"),
    ("link (rig/board/link.py, connection.py, pyserial)", "/rig/board/link.py"),
    ("link (rig/board/link.py, connection.py, pyserial)", "/rig/board/connection.py"),
    ("link (rig/board/link.py, connection.py, pyserial)", "/serial/"),
    ("frame coding (rig/board/protocol.py)", "/rig/board/protocol.py"),
    ("world (rig/world/)", "/rig/world/"),
    ("judge (rig/judge/)", "/rig/judge/"),
    ("messages (rig/run/runner.py)", "/rig/run/"),
    ("MCAP log (rig/log/: JSON, records, zstd, Foxglove mirror)", "/rig/log/"),
    ("MCAP log (rig/log/: JSON, records, zstd, Foxglove mirror)", "/foxglove/"),
    ("MCAP log (rig/log/: JSON, records, zstd, Foxglove mirror)", "/zstandard/"),
    ("progress (rig run's reporter: the bar's fields, the PNG's curves)", "/rig/cli/"),
    ("progress (rig run's reporter: the bar's fields, the PNG's curves)", "/rig/view/"),
    ("progress (rig run's reporter: the bar's fields, the PNG's curves)", "/rich/"),
)
OTHER = "other (what no group's code called: the process around the run)"


def plain_run(sc, tmp: Path, tag: str, reporter) -> tuple[float, int]:
    """(CPU s of the run, learning steps), nothing timed inside it: the total both figures divide."""
    c0 = time.process_time()
    res = run_scenario(sc, sc.learning.methods[-1], RunOptions(out=tmp / f"{tag}.mcap"), reporter)
    return time.process_time() - c0, res.summary["steps"]


def _timing(spent: list[float], f, clock=time.perf_counter, calls: list[int] | None = None):
    """f, its time added to spent[0] (a call from within a timed call is not counted twice) and its timed
    calls to calls[0]. The clock is perf_counter, a vDSO read of about 0.1 us, not process_time, a system call
    of about 1.2 us: the wrapped calls are thousands a run, and half of each clock read would go to the side
    that is not being timed. Short intervals on a busy thread: its wall time is its CPU time, but for
    preemption."""
    depth = [0]
    calls = [0] if calls is None else calls

    def call(*args, **kwargs):
        if depth[0]:
            return f(*args, **kwargs)
        depth[0] = 1
        calls[0] += 1
        c = clock()
        try:
            return f(*args, **kwargs)
        finally:
            spent[0] += clock() - c
            depth[0] = 0
    return call


def wrapper_cost(n: int = 200_000) -> tuple[float, float]:
    """(s, s) per call that _timing's wrapper adds outside its timer and inside it (measured on a function
    that does nothing; best of 3): the first is charged to the rig's side of the cross-check for each board
    call, the second to the board's. The cross-check takes both off."""
    def nothing():
        return None
    best = (float("inf"), 0.0)
    for _ in range(3):
        spent = [0.0]
        wrapped = _timing(spent, nothing)
        c = time.process_time()
        for _ in range(n):
            wrapped()
        total = time.process_time() - c
        c = time.process_time()
        for _ in range(n):
            nothing()
        bare = time.process_time() - c
        best = min(best, ((total - spent[0] - bare) / n, (spent[0] - bare) / n))
    return best


def timed_run(sc, tmp: Path, tag: str, reporter) -> float:
    """The time inside the compiled loop (Core.run, timed around each call), s."""
    inside = [0.0]
    run = Core.run
    Core.run = _timing(inside, run)
    try:
        run_scenario(sc, sc.learning.methods[-1], RunOptions(out=tmp / f"{tag}.mcap"), reporter)
    finally:
        Core.run = run
    return inside[0]


def boundary_run(sc, tmp: Path, tag: str, reporter) -> tuple[float, float, float, float, int, int]:
    """(s of everything the rig called on the emulated board, s in the learning episodes' step loops
    (Runner.drive of phase learn, and the log's flush at each episode's end: its last batch of the steps'
    messages encoded, the chunk closed), s of the board inside those, the run's CPU s, the board calls,
    those in the loops): the emu://
    port's classes (its Serial, frame reader and probe: the rig's one door to the board) timed at each call
    from the rig, inclusive (the compiled loop, the board's Python, their calls back are not counted twice).
    The rest of the run's CPU is the rig's, with no profiler's shares: a cross-check of the split, whose
    shares scale cProfile's own times (a profiler that slows some code more than other code)."""
    from emulator.urlhandler import protocol_emu
    from rig.run.runner import Runner
    board, loops, calls = [0.0], [0.0], [0]
    board_in_loops = 0.0
    calls_in_loops = 0
    saved = []
    for cls in (protocol_emu.Serial, protocol_emu.FrameReader, protocol_emu.Probe):
        for name, f in list(vars(cls).items()):
            if callable(f) and not name.startswith("__"):
                saved.append((cls, name, f))
                setattr(cls, name, _timing(board, f, calls=calls))
    drive = Runner.drive

    def learning_drive(self, phase, step_limit):
        nonlocal board_in_loops, calls_in_loops
        if phase != "learn":
            return drive(self, phase, step_limit)
        b0, n0, c = board[0], calls[0], time.perf_counter()
        try:
            return drive(self, phase, step_limit)
        finally:
            loops[0] += time.perf_counter() - c
            board_in_loops += board[0] - b0
            calls_in_loops += calls[0] - n0
    saved.append((Runner, "drive", drive))
    Runner.drive = learning_drive
    # the log's batch left at an episode's end is encoded then (its messages are the steps'; the chunk closed
    # there holds them): the loops' work, though it runs after them
    from rig.log.writer import LogWriter
    flush = LogWriter.flush_if_pending

    def episode_flush(self, *args):
        c = time.perf_counter()
        try:
            return flush(self, *args)
        finally:
            loops[0] += time.perf_counter() - c
    saved.append((LogWriter, "flush_if_pending", flush))
    LogWriter.flush_if_pending = episode_flush
    try:
        c0 = time.process_time()
        run_scenario(sc, sc.learning.methods[-1], RunOptions(out=tmp / f"{tag}.mcap"), reporter)
        cpu = time.process_time() - c0
    finally:
        for cls, name, f in saved:
            setattr(cls, name, f)
    return board[0], loops[0], board_in_loops, cpu, calls[0], calls_in_loops


def _group(filename: str) -> str:
    for name, needle in GROUPS:
        if needle in filename:
            return name
    return OTHER


def _is_loop(func: tuple[str, int, str]) -> bool:
    """Core.run (the compiled loop) or timed_run's timer around it (cProfile charges the loop's time to the
    next builtin call there, the clock's)."""
    return ((func[2] == "run" and func[0].endswith("/emulator/core.py"))
            or (func[2] == "timed" and func[0] == __file__))


def groups(prof: cProfile.Profile) -> dict[str, float]:
    """Own time (tottime) per group. A function of no group (a builtin: orjson, zstd, struct, a numba
    dispatch; or third-party or standard-library Python: intelhex parsing the image, copy, dataclasses) goes
    to the groups of the functions that called it, in proportion to the time spent in it from each (up the
    call graph to a function of a group): intelhex loading the emulator's image is the emulator's, the rig's
    own parse of it the rig's. What Core.run calls (the compiled loop) goes to none."""
    stats = pstats.Stats(prof).stats
    memo: dict[tuple, dict[str, float]] = {}

    def shares(func: tuple) -> dict[str, float]:
        if func in memo:
            return memo[func]
        g = None if func[0] == "~" else _group(func[0])
        if g is not None and g != OTHER:
            memo[func] = {g: 1.0}
            return memo[func]
        memo[func] = {OTHER: 1.0}  # (a recursive call of itself: its own group, for the cycle)
        callers = stats[func][4] if func in stats else {}
        total = sum(cct for (_n, _c, _ctt, cct) in callers.values())
        if total <= 0:
            return memo[func]
        out: dict[str, float] = {}
        for caller, (_n, _c, _ctt, cct) in callers.items():
            if _is_loop(caller):
                continue  # the compiled loop's share: to no group
            for g2, f in shares(caller).items():
                out[g2] = out.get(g2, 0.0) + f * cct / total
        memo[func] = out
        return out

    totals: dict[str, float] = {}
    for func, (_cc, _nc, tt, _ct, _callers) in stats.items():
        if _is_loop(func):
            continue
        for g, f in shares(func).items():
            totals[g] = totals.get(g, 0.0) + tt * f
    return totals


def cli_reporter():
    """`rig run`'s reporter (progress bar and PNG curves), its bar disabled as without a terminal."""
    from rich.progress import Progress

    from rig.cli.run import RichReporter
    from rig.view.plots import CurveCollector
    return RichReporter(Progress(disable=True), "split", curves=CurveCollector())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default=str(DEFAULT_SCENARIO))
    ap.add_argument("--repeat", type=int, default=2)
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    with tempfile.TemporaryDirectory(prefix="rig-split-") as d:
        tmp = Path(d)
        plain_run(sc, tmp, "warm", cli_reporter())
        cpu, steps = min(plain_run(sc, tmp, f"p{i}", cli_reporter()) for i in range(a.repeat))
        inside = min(timed_run(sc, tmp, f"t{i}", cli_reporter()) for i in range(a.repeat))
        bounds = [boundary_run(sc, tmp, f"b{i}", cli_reporter()) for i in range(a.repeat)]
        prof = cProfile.Profile()
        prof.enable()
        timed_run(sc, tmp, "prof", cli_reporter())
        prof.disable()
    shares = groups(prof)
    python = cpu - inside
    total_profiled = sum(shares.values())
    per = {g: 1e6 * python * v / total_profiled / steps for g, v in shares.items()}
    emu_host = per.pop(GROUPS[0][0], 0.0)
    print(f"{sc.name}: {steps} learning steps, logging on; CPU {cpu:.2f} s (best of {a.repeat}), "
          f"of which the compiled loop {inside:.2f} s")
    print(f"  emulator: compiled loop              {1e6 * inside / steps:7.1f} us per learning step")
    print(f"  emulator: {GROUPS[0][0][10:]:28s} {emu_host:7.1f} us")
    rig = 0.0
    for g, us in sorted(per.items(), key=lambda kv: -kv[1]):
        print(f"  rig: {g:56s} {us:7.1f} us")
        rig += us
    print(f"the rig's own Python: {rig:.1f} us per learning step (target {TARGET_US:.0f}): "
          f"{'PASS' if rig <= TARGET_US else 'FAIL'}; the emulator's share {1e6 * inside / steps + emu_host:.1f} us")
    outside, inside_cost = wrapper_cost()

    def corrected(bound):
        """The timers' own cost off: the loops' time holds the wrappers' whole cost, the board's their inside
        part, the run's CPU all of it. Returns (board, loops, board in loops, the rig around the loops)."""
        board, loops, board_in_loops, run_cpu, calls, calls_in_loops = bound
        board, board_in_loops = board - calls * inside_cost, board_in_loops - calls_in_loops * inside_cost
        loops -= calls_in_loops * (outside + inside_cost)
        run_cpu -= calls * (outside + inside_cost)
        return board, loops, board_in_loops, run_cpu - board - (loops - board_in_loops), calls_in_loops
    # each figure from its best run (what other work on the box does only adds to it); the whole run's from
    # the runs with nothing timed inside them
    runs = [corrected(b) for b in bounds]
    _, loops, board_in_loops, _, calls_in_loops = min(runs, key=lambda c: c[1] - c[2])
    board = min(r[0] for r in runs)
    rest = min(r[3] for r in runs)
    board_elsewhere = board - board_in_loops
    direct = 1e6 * (cpu - board) / steps
    in_loops = 1e6 * (loops - board_in_loops) / steps
    print(f"cross-check at the board's boundary (no profiler), the run's CPU {cpu:.3f} s less the board's "
          f"{board:.3f} s (best of {a.repeat} each; {calls_in_loops / steps:.1f} board calls per learning "
          f"step, the timer's {1e9 * outside:.0f} + {1e9 * inside_cost:.0f} ns a call taken off):")
    print(f"  the rig, whole run / learning steps  {direct:7.1f} us per learning step "
          f"(target {TARGET_US:.0f}): {'PASS' if direct <= TARGET_US else 'FAIL'}")
    print(f"  the rig in the learning steps        {in_loops:7.1f} us per learning step "
          f"(target {TARGET_US:.0f}): {'PASS' if in_loops <= TARGET_US else 'FAIL'}")
    print(f"  the rig around them                  {1e3 * rest:7.1f} ms per run (start, handshake, evaluations, "
          f"EEPROM read-back, the log's open and close: bench/sweep_setup.py's target is 50 ms of a run's set-up)")
    print(f"  the board                            {1e6 * board / steps:7.1f} us per learning step "
          f"({1e6 * board_in_loops / steps:.1f} in the loop, {1e3 * board_elsewhere:.1f} ms around it)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
