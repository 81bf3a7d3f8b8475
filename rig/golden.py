"""Golden recordings: logs/golden/<scenario>.mcap (comparison scenarios: <scenario>-<method>.mcap), one per
shipped scenario and method, recorded on the emulated board (docs/viewing-and-checks.md).

``rig record-golden [SCENARIO...]`` refreshes them on purpose, never silently: it runs each scenario into a
temporary directory and compares the new log with the golden one (``rig.check.compare_with_golden``):

- no golden yet: the new log is written (``new``);
- no divergence: the golden file is left as it is (``unchanged``; the host-software metadata may differ);
- a divergence: it prints the first one and keeps the old golden unless ``--force`` is given (exit 1);
- a run that fails its own expectations is not recorded (``failed``) unless ``--accept-failing`` is given:
  then it is recorded as a snapshot of a known-failing state (the replay test still fails on the
  expectations, and the golden shows the behaviour that changes when the cause is fixed).

It prints every golden's size and warns above ``GOLDEN_SIZE_WARN_BYTES`` (they are committed to git).
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rig import log as L
from rig.runfiles import output_paths

ROOT = Path(__file__).resolve().parents[1]
GOLDEN_DIR = ROOT / "logs" / "golden"
SCENARIO_DIR = ROOT / "scenarios"
GOLDEN_SIZE_WARN_BYTES = 2 * 1024 * 1024
EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


@dataclass
class GoldenResult:
    scenario: str
    method: str
    golden: Path
    status: str  # new, unchanged, changed (written with --force), refused (changed, kept), failed (run failed)
    detail: str
    size: int


def golden_path(scenario_name: str, method: str, comparison: bool, golden_dir: Path = GOLDEN_DIR) -> Path:
    return output_paths(golden_dir / f"{scenario_name}.mcap", method, comparison)  # named like `rig run`'s logs


def golden_paths_for(scenario_path: str | os.PathLike, golden_dir: Path = GOLDEN_DIR) -> list[tuple[str, Path]]:
    """(method, golden log) of every method of a scenario file."""
    from rig.scenario import load_scenario
    sc = load_scenario(scenario_path)
    comparison = len(sc.learning.methods) > 1
    return [(m, golden_path(sc.name, m, comparison, golden_dir)) for m in sc.learning.methods]


def shipped_scenarios(scenario_dir: Path = SCENARIO_DIR) -> list[Path]:
    return sorted(scenario_dir.glob("*.yaml"))


def record(scenario_path: str | os.PathLike, *, force: bool = False, accept_failing: bool = False,
           golden_dir: Path = GOLDEN_DIR, out=print) -> list[GoldenResult]:
    """Run one scenario (every method) on the emulated board and refresh its golden log(s)."""
    from rig.check import compare_with_golden
    from rig.run import RunOptions, run_scenario
    from rig.scenario import load_scenario
    sc = load_scenario(scenario_path)
    comparison = len(sc.learning.methods) > 1
    results = []
    golden_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rig-golden-") as tmp:
        for method in sc.learning.methods:
            target = golden_path(sc.name, method, comparison, golden_dir)
            new = Path(tmp) / target.name
            res = run_scenario(sc, method, RunOptions(out=new, validate_log=True))  # goldens are schema-checked
            failing = f" (the run FAILS {', '.join(res.failed)}: recorded with --accept-failing)" if not res.ok else ""
            if res.log_path != new or (not res.ok and not accept_failing):
                r = GoldenResult(sc.name, method, target, "failed", f"the run failed {', '.join(res.failed)}: "
                                 "not recorded", target.stat().st_size if target.exists() else 0)
            elif not target.exists():
                shutil.copyfile(new, target)
                r = GoldenResult(sc.name, method, target, "new", "recorded" + failing, target.stat().st_size)
            else:
                try:
                    div = compare_with_golden(L.read_log(new), L.read_log(target))
                except L.LogError as e:  # an unreadable golden is replaced only on purpose too
                    div = f"the old golden is unreadable ({e})"
                if div is None:
                    r = GoldenResult(sc.name, method, target, "unchanged", "no divergence" + failing,
                                     target.stat().st_size)
                elif force:
                    shutil.copyfile(new, target)
                    r = GoldenResult(sc.name, method, target, "changed", f"replaced (--force): {div}{failing}",
                                     target.stat().st_size)
                else:
                    r = GoldenResult(sc.name, method, target, "refused", f"{div}; kept the old golden (use --force "
                                     "to replace it)", target.stat().st_size)
            size_note = f", {r.size / 1024:.0f} KB" if r.size else ""
            warn = " WARNING: larger than 2 MB, too big for git" if r.size > GOLDEN_SIZE_WARN_BYTES else ""
            out(f"{r.golden}: {r.status}: {r.detail}{size_note}{warn}")
            results.append(r)
    return results


def cmd_record_golden(args) -> int:
    from rig.link import LinkError
    from rig.run import RigInputError
    from rig.scenario import ScenarioError
    paths = [Path(p) for p in args.scenarios] or shipped_scenarios()
    results: list[GoldenResult] = []
    try:
        for p in paths:
            results += record(p, force=args.force, accept_failing=args.accept_failing)
    except (ScenarioError, RigInputError, LinkError) as e:
        print(f"rig record-golden: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    bad = [r for r in results if r.status in ("refused", "failed")]
    return EXIT_FAILED if bad else EXIT_OK


def register(sub) -> None:
    g = sub.add_parser("record-golden", help="re-record the golden logs (logs/golden/) of scenarios, on purpose")
    g.add_argument("scenarios", nargs="*", metavar="SCENARIO.yaml", help="default: every scenarios/*.yaml")
    g.add_argument("--force", action="store_true", help="replace a golden log that diverges from the new run")
    g.add_argument("--accept-failing", action="store_true",
                   help="record a run that fails its expectations (a snapshot of a known-failing state)")
    g.set_defaults(func=cmd_record_golden)
