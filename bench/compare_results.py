"""Cells of several `rig bench` results side by side: median steps and robot time to convergence with 95 %
bootstrap intervals, and each cell's ratio to a reference cell (rig/bench/report.py's statistics).

    .venv/bin/python bench/compare_results.py REF_DIR:METHOD:VARIANT DIR:METHOD:VARIANT [...]

Cells are matched by scenario; every scenario present in all the named cells is reported. Used for the
held-out check of the improvement search (docs/paper-reproduction.md, step 5)."""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rig.bench.report import _values, median_ci, ratio_ci  # noqa: E402


def load(spec: str) -> tuple[str, dict[str, list[dict[str, str]]]]:
    d, method, variant = spec.rsplit(":", 2)
    rows: dict[str, list[dict[str, str]]] = defaultdict(list)
    with open(Path(d) / "results.csv", newline="") as f:
        for r in csv.DictReader(f):
            if r["method"] == method and r["variant"] == variant:
                rows[r["scenario"]].append(r)
    return f"{Path(d).name}:{method}:{variant}", rows


def fmt(x: dict, key: str = "median") -> str:
    v, ci = x[key], x["ci"] or (None, None)
    if v is None:
        return "not reached"
    lo, hi = ("nr" if c is None else f"{c:.2f}" if v < 10 else f"{c:.0f}" for c in ci)
    return f"{v:.2f} [{lo}-{hi}]" if v < 10 else f"{v:.0f} [{lo}-{hi}]"


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    cells = [load(a) for a in argv]
    (ref_name, ref), others = cells[0], cells[1:]
    scenarios = [s for s in ref if all(s in rows for _, rows in others)]
    print(f"reference: {ref_name}")
    print("| scenario | cell | converged | median steps [95 %] | robot time (s) [95 %] | steps / reference [95 %] |")
    print("|---|---|---|---|---|---|")
    for s in scenarios:
        for name, rows in cells:
            r = rows[s]
            conv = sum(x["converged"] == "true" for x in r)
            steps = median_ci(_values(r, "learning_steps"), f"cmp/{s}/{name}/steps")
            t = median_ci(_values(r, "robot_time_s"), f"cmp/{s}/{name}/time")
            ratio = ratio_ci(_values(r, "learning_steps"), _values(ref[s], "learning_steps"), f"cmp/{s}/{name}")
            rel = "1 (reference)" if name == ref_name else fmt(ratio, "ratio")
            print(f"| {s} | {name} | {conv}/{len(r)} | {fmt(steps)} | {fmt(t)} | {rel} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
