"""Reading a long log: `rig check` (with validation), `rig check --golden` (the log against itself), `rig
plot` and `rig view --save` on the 16x16 soak log with 12 battery cycles (issue 22), this tree against a
peer revision (default: the merge base with main) in the same run.

    nice .venv/bin/python bench/log_read_speed.py [--log /tmp/rig-read-16x16.mcap] [--peer REV] [--repeat N]

The log is made once (bench/soak.py's world and robot: a 16x16 grid, 10-move episodes, a 4000-unit battery;
--steps learning steps, about 12 power cycles at the default) and kept at --log; a later run reuses it.
Each command runs in a fresh process (`python -m rig ...`, the peer's from a `git worktree` of it under
/tmp with this virtualenv); printed: wall, CPU (user + system of the child) and peak RSS (the child's
ru_maxrss), best of --repeat, and the targets of issue 22 (check <= 3 s, --golden <= 3 s, plot <= 3 s,
view --save <= 6 s, RSS <= 200 MB) with PASS or FAIL for this tree.
"""

from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

RSS_BUDGET_MB = 200
# command -> (arguments after `rig`, wall budget in s); {log} and {out} are filled in
COMMANDS = {
    "check": (["check", "{log}"], 3.0),
    "check --golden": (["check", "{log}", "--golden", "{log}"], 3.0),
    "plot": (["plot", "{log}", "--out", "{out}.png"], 3.0),
    "view --save": (["view", "{log}", "--save", "{out}.rrd"], 6.0),
}
DEFAULT_LOG = Path(tempfile.gettempdir()) / "rig-read-16x16.mcap"
DEFAULT_STEPS = 50_800  # bench/soak.py at this many steps: 12 power cycles


def make_log(path: Path, steps: int) -> None:
    from bench.soak import SCENARIO, STEP_LIMIT
    from rig.run.runner import RunOptions, run_scenario
    from rig.world.scenario import parse_scenario

    episodes = math.ceil(steps / STEP_LIMIT)
    text = SCENARIO.format(firmware=ROOT / "firmware" / "robot.ihx", episodes=episodes, step_limit=STEP_LIMIT,
                           battery=4000)
    sc = parse_scenario(text, str(path.with_suffix(".yaml")))
    t0 = time.perf_counter()
    res = run_scenario(sc, "improved", RunOptions(out=path))
    s = res.summary
    if res.log_path != path:
        raise SystemExit(f"the run did not leave its log at {path}: {res.log_path} ({', '.join(res.failed)})")
    print(f"made {path}: {s['steps']} learning steps, {s['power_cycles']} power cycles, "
          f"{path.stat().st_size / 1e6:.1f} MB, {time.perf_counter() - t0:.0f} s")


def peer_tree(rev: str) -> Path:
    """A worktree of rev under /tmp (made once)."""
    sha = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True, capture_output=True,
                         text=True).stdout.strip()
    tree = Path(tempfile.gettempdir()) / f"rig-peer-{sha}"
    if not (tree / "rig").is_dir():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree), sha], check=True,
                       capture_output=True)
    return tree


def timed(tree: Path, args: list[str]) -> tuple[float, float, float, int, str]:
    """(wall s, CPU s, peak RSS MB, exit code, last line) of `python -m rig ARGS` run from `tree`."""
    env = dict(os.environ, PYTHONPATH=str(tree), RERUN_ANALYTICS="0")
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "rig", *args], cwd=tree, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    out = proc.stdout.read()
    _, status, ru = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    last = out.strip().splitlines()[-1] if out.strip() else ""
    return wall, ru.ru_utime + ru.ru_stime, ru.ru_maxrss / 1024, proc.returncode, last


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--log", type=Path, default=DEFAULT_LOG, help="the log to read (made when missing)")
    ap.add_argument("--steps", type=int, default=DEFAULT_STEPS, help="learning steps of the log when it is made")
    ap.add_argument("--peer", default=None, help="the revision to compare with (default: merge base with main)")
    ap.add_argument("--no-peer", action="store_true", help="measure this tree only")
    ap.add_argument("--repeat", type=int, default=1, help="runs per command and tree (the best counts)")
    ap.add_argument("--only", action="append", choices=sorted(COMMANDS), help="measure only these commands")
    a = ap.parse_args()
    if not a.log.exists():
        make_log(a.log, a.steps)
    size = a.log.stat().st_size
    trees = [("this tree", ROOT)]
    if not a.no_peer:
        rev = a.peer or subprocess.run(["git", "-C", str(ROOT), "merge-base", "HEAD", "main"], check=True,
                                       capture_output=True, text=True).stdout.strip()
        trees.insert(0, (f"peer {rev[:10]}", peer_tree(rev)))
    print(f"log {a.log}: {size / 1e6:.1f} MB; best of {a.repeat}; wall s / CPU s / peak RSS MB")
    ok = True
    with tempfile.TemporaryDirectory(prefix="rig-read-") as tmp:
        for name, (argv, budget) in COMMANDS.items():
            if a.only and name not in a.only:
                continue
            row = []
            for label, tree in trees:
                args = [x.format(log=a.log, out=Path(tmp) / label.replace(" ", "-")) for x in argv]
                runs = [timed(tree, args) for _ in range(a.repeat)]
                wall, cpu, rss, code, last = min(runs)
                row.append((label, wall, cpu, rss, code, last))
            mine = row[-1]
            passed = mine[1] <= budget and mine[3] <= RSS_BUDGET_MB and mine[4] in (0, 1)
            ok &= passed
            cells = "  ".join(f"{label}: {w:6.2f} / {c:6.2f} / {r:5.0f} (exit {code})"
                              for label, w, c, r, code, _ in row)
            ratio = f"  {row[0][1] / mine[1]:.1f}x faster, {row[0][3] / mine[3]:.1f}x less memory" if len(row) > 1 else ""
            print(f"rig {name:15s} {cells}{ratio}  [target {budget:.0f} s, {RSS_BUDGET_MB} MB: "
                  f"{'PASS' if passed else 'FAIL'}]", flush=True)
            for label, *_, code, last in row:
                if code not in (0, 1):
                    print(f"    {label}: exit {code}: {last}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
