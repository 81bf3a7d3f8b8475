"""Golden recordings (logs/golden/) and ``rig record-golden``, which refreshes them on purpose, never
silently: docs/viewing-and-checks.md "Golden logs" says when a golden is written, kept or refused."""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rig.judge.check import CheckError, compare_logs
from rig.run.runfiles import output_paths
from rig.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]  # rig/judge/golden.py: the repository
GOLDEN_DIR = ROOT / "logs" / "golden"
SCENARIO_DIR = ROOT / "scenarios"
GOLDEN_SIZE_WARN_BYTES = 2 * 1024 * 1024


@dataclass
class GoldenResult:
    scenario: str
    method: str
    golden: Path
    status: str  # new, unchanged, changed (written with --force), refused (changed, kept), failed (run failed)
    detail: str
    size: int


def golden_path(scenario_name: str, method: str, comparison: bool, golden_dir: Path) -> Path:
    """The golden log of one method, named like `rig run`'s logs."""
    return output_paths(golden_dir / f"{scenario_name}.mcap", method, comparison)


def shipped_scenarios(scenario_dir: Path = SCENARIO_DIR) -> list[Path]:
    return sorted(scenario_dir.glob("*.yaml"))


def record(scenario_path: str | os.PathLike, *, force: bool = False, accept_failing: bool = False,
           golden_dir: Path = GOLDEN_DIR, out=print) -> list[GoldenResult]:
    """Run one scenario (every method) on the emulated board and refresh its golden log(s)."""
    from rig.run.runner import RunOptions, run_scenario
    sc = load_scenario(scenario_path)
    results = []
    golden_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rig-golden-") as tmp:
        for method in sc.learning.methods:
            target = golden_path(sc.name, method, len(sc.learning.methods) > 1, golden_dir)
            new = Path(tmp) / target.name
            res = run_scenario(sc, method, RunOptions(out=new, validate_log=True))  # goldens are schema-checked
            failing = f" (the run FAILS {', '.join(res.failed)}: recorded with --accept-failing)" if not res.ok else ""
            if res.log_path != new or (not res.ok and not accept_failing):
                status, detail = "failed", f"the run failed {', '.join(res.failed)}: not recorded"
            elif not target.exists():
                status, detail = "new", "recorded" + failing
            else:
                try:
                    div = compare_logs(new, target)
                except CheckError as e:  # an unreadable golden is replaced only on purpose too
                    div = f"the old golden is unreadable ({e})"
                if div is None:
                    status, detail = "unchanged", "no divergence" + failing
                elif force:
                    status, detail = "changed", f"replaced (--force): {div}{failing}"
                else:
                    status, detail = "refused", f"{div}; kept the old golden (use --force to replace it)"
            if status in ("new", "changed"):
                shutil.copyfile(new, target)
            r = GoldenResult(sc.name, method, target, status, detail, target.stat().st_size if target.exists() else 0)
            size_note = f", {r.size / 1024:.0f} KB" if r.size else ""
            warn = " WARNING: larger than 2 MB, too big for git" if r.size > GOLDEN_SIZE_WARN_BYTES else ""
            out(f"{r.golden}: {r.status}: {r.detail}{size_note}{warn}")
            results.append(r)
    return results
