"""How firmly a tuning sweep ranks its variants: per method, each variant's tuning score as `rig bench` ranks
it (rig/bench/report.py tuning_scores: the geometric mean over scenarios of the median learning steps to
convergence; a median not reached makes it infinite, last), its ratio to the chosen variant's with a 95 %
bootstrap interval, and the share of resamples in which it would be chosen. A resample draws every cell's
seeds again with replacement (each cell, scenario x method x variant, on its own) and ranks again, so the
interval says whether the tuning seeds tell the variants apart: an interval that holds 1 does not. A resample
in which the chosen variant's median is not reached on some scenario (and the other's is) gives the ratio 0;
one in which the other's is not reached, "nr" (infinite).

    .venv/bin/python bench/tuning_ci.py DIR

DIR holds a `rig bench` results.csv of a sweep with several variants (e.g. bench/results/generated-tune3).
Used for issue 24's tuning rounds (docs/paper-reproduction.md "A third look at the tuning").
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from rig.bench.report import BOOTSTRAP_RESAMPLES, CONFIDENCE, _medians, _rng, _values  # noqa: E402

METRIC = "learning_steps"


def read_cells(path: Path) -> tuple[list[str], list[str], dict[tuple[str, str, str], list[dict[str, str]]]]:
    """(methods, variants, {(method, variant, scenario): rows}), methods and variants in results.csv's order."""
    cells: dict[tuple[str, str, str], list[dict[str, str]]] = defaultdict(list)
    methods: list[str] = []
    variants: list[str] = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            if r["error"]:
                continue
            methods += [r["method"]] if r["method"] not in methods else []
            variants += [r["variant"]] if r["variant"] not in variants else []
            cells[(r["method"], r["variant"], r["scenario"])].append(r)
    return methods, variants, cells


def score_samples(cells: dict[tuple[str, str, str], list[dict[str, str]]], method: str, variant: str,
                  scenarios: list[str]) -> tuple[float, np.ndarray]:
    """The variant's score (mean over scenarios of log median steps, inf where a median is not reached) and
    its BOOTSTRAP_RESAMPLES resampled scores."""
    point, samples = [], []
    for s in scenarios:
        a = np.asarray(_values(cells.get((method, variant, s), []), METRIC), dtype=float)
        if len(a) == 0:
            point.append(math.inf)
            samples.append(np.full(BOOTSTRAP_RESAMPLES, math.inf))
            continue
        point.append(math.log(np.median(a)))
        samples.append(np.log(_medians(a, _rng(f"tune/{method}/{variant}/{s}"))))
    return float(np.mean(point)), np.mean(np.stack(samples), axis=0)


def ranking(cells: dict[tuple[str, str, str], list[dict[str, str]]], method: str,
            variants: list[str]) -> list[dict]:
    """The variants of one method, best first (ties: the sweep's order, as rig bench), each with its
    geometric mean steps, ratio to the best with its interval, and the share of resamples it ranks first in."""
    scenarios = sorted({s for (m, _, s) in cells if m == method})
    scored = [(v, *score_samples(cells, method, v, scenarios)) for v in variants
              if any((method, v, s) in cells for s in scenarios)]
    scored.sort(key=lambda t: (t[1], variants.index(t[0])))
    best = scored[0]
    stack = np.stack([t[2] for t in scored])                       # variants x resamples
    first = np.argmin(stack, axis=0)                               # the first of equal scores: the sweep's order
    out = []
    for i, (v, score, samples) in enumerate(scored):
        with np.errstate(invalid="ignore"):
            diff = samples - best[2]
        diff = np.where(np.isnan(diff), 0.0, diff)                 # inf - inf: equally not reached
        lo, hi = np.quantile(diff, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2], method="inverted_cdf")
        out.append({"variant": v, "geo_mean": math.exp(score), "ratio": math.exp(score - best[1])
                    if math.isfinite(score) else math.inf, "ci": (math.exp(lo), math.exp(hi)),
                    "chosen_share": float(np.mean(first == i))})
    return out


def _num(x: float) -> str:
    return "nr" if not math.isfinite(x) else f"{x:.2f}"


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    a = ap.parse_args(argv)
    path = Path(a.dir) / "results.csv"
    if not path.is_file():
        print(f"tuning_ci: {path}: no such file", file=sys.stderr)
        return 2
    methods, variants, cells = read_cells(path)
    seeds = sorted({int(r["seed"]) for rows in cells.values() for r in rows})
    print(f"{path}: {len(seeds)} seeds ({seeds[0]}..{seeds[-1]}); score = geometric mean over scenarios of the "
          f"median {METRIC} to convergence")
    for m in methods:
        print()
        print(f"| {m} | geo. mean steps | / the chosen's [95 %] | chosen in resamples |")
        print("|---|---|---|---|")
        for r in ranking(cells, m, variants):
            geo = "not reached" if not math.isfinite(r["geo_mean"]) else f"{r['geo_mean']:.0f}"
            print(f"| {r['variant']} | {geo} | {_num(r['ratio'])} [{_num(r['ci'][0])}-{_num(r['ci'][1])}] | "
                  f"{100 * r['chosen_share']:.0f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
