"""Mutation score of the modules where one wrong line costs most (mutmut 3, configured in pyproject.toml
[tool.mutmut]): the judge, the frame codec, the link, the world's reward rule, the EEPROM layout, the
scenario validation. Runs mutmut on each module's mutants (only the tests that reach a mutated function run
for it) and prints, per module, the mutants killed, survived and without tests, and the score.

    .venv/bin/python bench/mutation_score.py [--module judge --module codec ...] [--report] [--survivors]
    make mutation

--report prints the figures of the last run without running anything (mutmut keeps its results in
build/mutants/). Not part of `make test`: the judge alone takes about 8 minutes on 2 shared cores. The
survivors, and why each is equivalent or accepted, are listed in docs/testing.md. Exit code 1 when a module
measured is under the target (90 % killed).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = ROOT / "build" / "mutants"
TARGET = 90.0
# module -> (source file, mutant name patterns): mutmut names a mutant <module>.x_<function>__mutmut_<n>, or
# <module>.xǁ<Class>ǁ<method>__mutmut_<n>
MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "judge": ("rig/judge/judge.py", ("rig.judge.judge.*",)),
    "codec": ("rig/board/protocol.py", tuple(f"rig.board.protocol.{f}__mutmut_*" for f in (
        "x_crc16", "x_encode_frame", "x__checked_frame", "x_decode_frame", "xǁFrameǁ*", "xǁFrameDecoderǁ*"))),
    "reward": ("rig/world/grid.py", ("rig.world.grid.x_reward_from_energy__mutmut_*",
                                     "rig.world.grid.xǁStepResultǁexpected_reward__mutmut_*")),
    "eeprom_layout": ("rig/board/eeprom_layout.py", ("rig.board.eeprom_layout.*",)),
    "scenario": ("rig/world/scenario.py", ("rig.world.scenario.*",)),
    "link": ("rig/board/link.py", ("rig.board.link.*",)),
}
KILLED = {"killed", "timeout", "caught by type check"}


def statuses(source: str) -> dict[str, str]:
    """mutant -> status of the last run, from mutmut's record beside the mutated copy."""
    from mutmut.stats import status_by_exit_code
    meta = MUTANTS / (source + ".meta")
    if not meta.exists():
        return {}
    codes = json.loads(meta.read_text())["exit_code_by_key"]
    return {name: status_by_exit_code[code] for name, code in codes.items()}


def figures(module: str) -> dict:
    source, patterns = MODULES[module]
    mine = {n: s for n, s in statuses(source).items() if any(fnmatch.fnmatchcase(n, p) for p in patterns)}
    killed = sum(s in KILLED for s in mine.values())
    unchecked = sum(s in ("not checked", "skipped") for s in mine.values())
    measured = len(mine) - unchecked
    return {"module": module, "source": source, "mutants": len(mine), "killed": killed,
            "timeouts": sorted(n for n, s in mine.items() if s == "timeout"),
            "survived": sorted(n for n, s in mine.items() if s == "survived"),
            "no_tests": sorted(n for n, s in mine.items() if s == "no tests"),
            "other": sorted(f"{n} ({s})" for n, s in mine.items() if s not in KILLED | {"survived", "no tests",
                                                                                         "not checked", "skipped"}),
            "unchecked": unchecked, "score": 100.0 * killed / measured if measured else None}


def run(module: str, children: int) -> int:
    """mutmut on every mutant of the module (mutmut re-tests every mutant it is given by name: a run on a
    subset would leave the others of the file without a result)."""
    env = {**os.environ, "EMULATOR_AOT": os.environ.get("EMULATOR_AOT", "0"),
           "QROBOT_PROPERTY_EXAMPLES": os.environ.get("QROBOT_PROPERTY_EXAMPLES", "40")}
    cmd = [str(Path(sys.executable).with_name("mutmut")), "run", "--max-children", str(children),
           *MODULES[module][1]]
    return subprocess.run(["nice", "-n", "10", *cmd], cwd=ROOT, env=env, stdout=subprocess.DEVNULL).returncode


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--module", action="append", choices=list(MODULES), help="default: all, in this order")
    ap.add_argument("--report", action="store_true", help="print the last run's figures, run nothing")
    ap.add_argument("--survivors", action="store_true", help="list the surviving mutants")
    ap.add_argument("--children", type=int, default=2, help="mutants tested in parallel (default 2)")
    a = ap.parse_args()
    modules = a.module or list(MODULES)
    rows = []
    for module in modules:
        if not a.report:
            code = run(module, a.children)
            if code:
                print(f"{module}: mutmut exited with {code}", file=sys.stderr)
        rows.append(figures(module))
    print(f"{'module':<14} {'source':<28} {'mutants':>7} {'killed':>6} {'(timeout)':>9} {'survived':>8} "
          f"{'no tests':>8} {'score':>7}")
    below = []
    for r in rows:
        score = "-" if r["score"] is None else f"{r['score']:.1f} %"
        print(f"{r['module']:<14} {r['source']:<28} {r['mutants']:>7} {r['killed']:>6} {len(r['timeouts']):>9} "
              f"{len(r['survived']):>8} {len(r['no_tests']):>8} {score:>7}" + (f"  ({r['unchecked']} not checked)" if r["unchecked"] else ""))
        if r["score"] is not None and r["score"] < TARGET:
            below.append(r["module"])
    if a.survivors:
        for r in rows:
            for name in r["survived"]:
                print(f"  {r['module']}: survived {name}")
            for name in r["no_tests"]:
                print(f"  {r['module']}: no tests {name}")
            for name in r["timeouts"] + r["other"]:
                print(f"  {r['module']}: timeout {name}" if name in r["timeouts"] else f"  {r['module']}: {name}")
    print(f"target {TARGET:.0f} % killed: " + (f"missed by {', '.join(below)}" if below else "met by every module measured"))
    return 1 if below else 0


if __name__ == "__main__":
    sys.exit(main())
