"""The Python side of a rig run against another revision's, in interleaved process pairs (the peer: REV).

    .venv/bin/python bench/host_side_pairs.py REV [--pairs N] [--startup N] [SCENARIO]

Both trees (REV exported with `git archive` to a temporary directory, and this working tree) run the same
scenario in fresh processes, alternately: each process does a warm-up run, then one run with the log and one
without, and reports its CPU time, the part inside the compiled loop (Core.run) and the rest, the Python
around it. On a shared machine the CPU time of a whole run varies by tens of percent; the pairs, and the
ratio Python / loop of each run (the loop's code is the same in both trees when core.py is), are what compare.
Prints every run, then per tree the best and the median of the Python CPU seconds and of Python / loop, with
and without logging, and the ratio of the medians (this tree / REV). With --startup N, also N interleaved
pairs of `rig`'s start-up alone: a fresh process imports the CLI and builds its parser (every subcommand
module), then opens the scenario's emulated board up to its first BOOT (as bench/rig_speed.py --startup).

The emulator's C entries (emulator/cgen.py) are copied into the exported tree when its core sources are the same
(else that tree compiles with numba on its warm-up run).
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIO = "scenarios/paper-10x10-four-obstacles.yaml"

# One process: the scenario with logging on and off after a warm-up run; prints the figures as one line.
RUN_CODE = """
import sys, time, tempfile
sys.path.insert(0, {root!r})
from pathlib import Path
import rig
assert Path(rig.__file__).resolve().is_relative_to(Path({root!r}).resolve()), rig.__file__
from emulator.core import Core
from rig.run import RunOptions, run_scenario
try:
    from rig.world.scenario import load_scenario
except ImportError:   # a tree from before rig/ was cut into packages (16b49b7 and older)
    from rig.scenario import load_scenario
inside = 0.0
run = Core.run
def timed_run(self, *args, **kwargs):
    global inside
    c = time.process_time()
    try:
        return run(self, *args, **kwargs)
    finally:
        inside += time.process_time() - c
Core.run = timed_run
sc = load_scenario(Path({root!r}) / {scenario!r})
with tempfile.TemporaryDirectory() as d:
    run_scenario(sc, sc.learning.methods[-1], RunOptions(out=Path(d) / "warm.mcap"))
    figures = []
    for logging in (True, False):
        inside = 0.0
        c = time.process_time()
        run_scenario(sc, sc.learning.methods[-1], RunOptions(out=Path(d) / f"{{logging}}.mcap", logging=logging))
        cpu = time.process_time() - c
        figures += [cpu, inside]
print(*figures)
"""

# One process: `rig`'s start-up; prints the wall seconds to the parser, to the first BOOT, and its CPU seconds.
STARTUP_CODE = """
import sys, time
t0 = time.perf_counter()
sys.path.insert(0, {root!r})
from pathlib import Path
import rig
assert Path(rig.__file__).resolve().is_relative_to(Path({root!r}).resolve()), rig.__file__
from rig import cli
cli.build_parser()
t_parser = time.perf_counter() - t0
try:
    from rig.board.connection import Connection
    from rig.board.link import emu_url
    from rig.world.scenario import load_scenario
except ImportError:   # a tree from before rig/ was cut into packages (16b49b7 and older)
    from rig.connection import Connection
    from rig.link import emu_url
    from rig.scenario import load_scenario
sc = load_scenario(Path({root!r}) / {scenario!r})
board = Connection(emu_url(sc.robot.firmware, None, sc.learning.seed), sc.robot.baud, "rts", None)
assert board.first_boot() is not None
print(t_parser, time.perf_counter() - t0, time.process_time())
"""


def export(rev: str, into: Path) -> Path:
    """REV's tree in `into`, with this tree's C entries (emulator/cgen.py) when REV's core sources are the same."""
    archive = into / "tree.tar"
    with open(archive, "wb") as f:
        subprocess.run(["git", "archive", rev], cwd=ROOT, stdout=f, check=True)
    tree = into / "tree"
    with tarfile.open(archive) as t:
        t.extractall(tree, filter="data")
    cache = ROOT / "emulator" / "__pycache__"
    for module in cache.glob("entries_c_*"):
        (tree / "emulator" / "__pycache__").mkdir(parents=True, exist_ok=True)
        shutil.copy2(module, tree / "emulator" / "__pycache__" / module.name)  # used only if its sources match
    return tree


def one_process(root: Path, scenario: str) -> tuple[float, float, float, float]:
    """(CPU s with the log, inside the loop; CPU s without, inside the loop) of one fresh process."""
    out = subprocess.run([sys.executable, "-c", RUN_CODE.format(root=str(root), scenario=scenario)], cwd=root,
                         capture_output=True, text=True, check=True).stdout.split()
    on, on_loop, off, off_loop = map(float, out[-4:])
    return on, on_loop, off, off_loop


def startup_process(root: Path, scenario: str) -> tuple[float, float, float]:
    """(wall s to the parser, wall s to the first BOOT, CPU s) of one fresh process."""
    out = subprocess.run([sys.executable, "-c", STARTUP_CODE.format(root=str(root), scenario=scenario)], cwd=root,
                         capture_output=True, text=True, check=True).stdout.split()
    parser, boot, cpu = map(float, out[-3:])
    return parser, boot, cpu


def startup_pairs(trees: dict[str, Path], scenario: str, pairs: int, rev: str) -> None:
    figures: dict[str, list[tuple[float, float, float]]] = {name: [] for name in trees}
    for i in range(pairs):
        for name, root in trees.items():
            parser, boot, cpu = startup_process(root, scenario)
            figures[name].append((parser, boot, cpu))
            print(f"start-up {i + 1} {name:>12}: parser {parser:.3f} s, first BOOT {boot:.3f} s wall, "
                  f"{cpu:.3f} s CPU", flush=True)
    print("start-up:")
    medians = {}
    for name in trees:
        columns = list(zip(*figures[name], strict=True))
        medians[name] = [statistics.median(c) for c in columns]
        print(f"  {name:>12}: median parser {medians[name][0]:.3f} s, first BOOT {medians[name][1]:.3f} s wall, "
              f"{medians[name][2]:.3f} s CPU; best first BOOT {min(columns[1]):.3f} s")
    ratios = [t / r for t, r in zip(medians["this tree"], medians[rev], strict=True)]
    print(f"  this tree / {rev} (medians): parser {ratios[0]:.3f}, first BOOT {ratios[1]:.3f}, CPU {ratios[2]:.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the revision to compare with (the peer), e.g. main")
    ap.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help="relative to each tree's root")
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--startup", type=int, default=0, metavar="N", help="also N start-up pairs (0: none)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        trees = {args.rev: export(args.rev, Path(d)), "this tree": ROOT}
        if args.startup:
            startup_process(trees[args.rev], args.scenario)   # REV's tree compiles or loads its code once first
            startup_pairs(trees, args.scenario, args.startup, args.rev)
        python: dict[str, dict[bool, list[float]]] = {name: {True: [], False: []} for name in trees}
        ratio: dict[str, dict[bool, list[float]]] = {name: {True: [], False: []} for name in trees}
        for i in range(args.pairs):
            for name, root in trees.items():
                on, on_loop, off, off_loop = one_process(root, args.scenario)
                for logging, cpu, loop in ((True, on, on_loop), (False, off, off_loop)):
                    python[name][logging].append(cpu - loop)
                    ratio[name][logging].append((cpu - loop) / loop)
                print(f"pair {i + 1} {name:>12}: with the log {on:.2f} s CPU ({on - on_loop:.2f} Python), "
                      f"without {off:.2f} s ({off - off_loop:.2f} Python)", flush=True)
    for logging in (True, False):
        print(f"{'with' if logging else 'without'} logging:")
        medians = {}
        for name in trees:
            p, r = python[name][logging], ratio[name][logging]
            medians[name] = statistics.median(r)
            print(f"  {name:>12}: Python {min(p):.3f} s best, {statistics.median(p):.3f} s median; "
                  f"Python / loop {min(r):.3f} best, {statistics.median(r):.3f} median")
        print(f"  Python / loop, this tree / {args.rev}: {medians['this tree'] / medians[args.rev]:.3f} (medians)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
