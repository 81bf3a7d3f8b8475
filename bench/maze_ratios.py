"""Per maze, improved / simplified median learning steps to convergence with its 95 % bootstrap interval
(rig/bench_report.py's ratio_ci: both groups resampled independently), for one or more improved cells
against one simplified cell; over the mazes, the median ratio and how many mazes have an interval entirely
below 1 (and entirely above 1), and a 95 % interval of that median ratio (family_median_ci: the mazes
resampled, and each drawn maze's seeds with them). Prints a markdown table; with --figure, a PNG of every maze's ratio and
interval per improved cell (log scale).

    .venv/bin/python bench/maze_ratios.py SWEEP.yaml SIMPLIFIED_CELL IMPROVED_CELL [IMPROVED_CELL ...]
                                          [--figure OUT.png] [--target 0.3]

A cell is DIR:METHOD:VARIANT (DIR holds a `rig bench` results.csv). SWEEP.yaml names the mazes (any sweep
whose scenarios are those of the cells, e.g. bench/generated-heldout.yaml): their order, size and shortest
path. Used for issue 24's generated family (docs/paper-reproduction.md "Generated mazes").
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

from rig.bench.report import (  # noqa: E402
    BOOTSTRAP_RESAMPLES,
    CONFIDENCE,
    _interval,
    _medians,
    _rng,
    _values,
    median_ci,
    ratio_ci,
)
from rig.bench.sweep import load_sweep  # noqa: E402

METRIC = "learning_steps"


def load(spec: str) -> tuple[str, dict[str, list[dict[str, str]]]]:
    d, method, variant = spec.rsplit(":", 2)
    rows: dict[str, list[dict[str, str]]] = defaultdict(list)
    with open(Path(d) / "results.csv", newline="") as f:
        for r in csv.DictReader(f):
            if r["method"] == method and r["variant"] == variant:
                rows[r["scenario"]].append(r)
    if not rows:
        raise SystemExit(f"maze_ratios: {spec}: no runs of method {method!r}, variant {variant!r} in {d}")
    return f"{method}:{variant}", rows


def maze_ratio(num: list[float], den: list[float], label: str) -> dict:
    """ratio_ci, and where the simplified method's median is not reached but the improved one's is, the
    ratio 0 with the same resamples' interval (a resample's finite / inf is 0): the improved method is then
    faster by more than any finite factor, which ratio_ci leaves undefined."""
    r = ratio_ci(num, den, label)
    a, b = np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if r["ratio"] is None and len(a) and len(b) and math.isfinite(np.median(a)) and not math.isfinite(np.median(b)):
        rng = _rng(label)
        with np.errstate(invalid="ignore", divide="ignore"):
            samples = _medians(a, rng) / _medians(b, rng)
        return {"ratio": 0.0, "ci": _interval(samples)}
    return r


def ratio_samples(num: list[float], den: list[float], label: str) -> np.ndarray:
    """The bootstrap resamples of one maze's ratio of medians, as maze_ratio draws them (the same generator per
    label); a resample whose two medians are not reached (inf / inf) counts as inf: against the improved method."""
    rng = _rng(label)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = _medians(np.asarray(num, dtype=float), rng) / _medians(np.asarray(den, dtype=float), rng)
    return np.where(np.isnan(s), math.inf, s)


def family_median_samples(per_maze: list[np.ndarray], label: str) -> np.ndarray:
    """The two-level bootstrap of the median ratio over a family of mazes: each resample draws as many mazes as
    there are, with replacement, and for each drawn maze one of its own resampled ratios (its seeds resampled,
    both groups), and takes the median over the drawn mazes."""
    s = np.stack(per_maze)                               # mazes x resamples
    n = s.shape[0]
    draw = _rng(label).integers(0, n, size=(BOOTSTRAP_RESAMPLES, n))
    return np.median(s[draw, np.arange(BOOTSTRAP_RESAMPLES)[:, None]], axis=1)


def family_median_ci(per_maze: list[np.ndarray], label: str) -> tuple[float, float]:
    """95 % interval of the median ratio over a family of mazes (family_median_samples). The mazes are a sample
    of the generator's, so the interval says how far the median generated maze's ratio is pinned down by them."""
    meds = family_median_samples(per_maze, label)
    lo, hi = np.quantile(meds, [(1 - CONFIDENCE) / 2, (1 + CONFIDENCE) / 2], method="inverted_cdf")
    return float(lo), float(hi)


def share_at_most(per_maze: list[np.ndarray], label: str, target: float) -> float:
    """The share of family_median_samples' resamples whose median ratio is at most `target` (issue 24's 0.3):
    near 1 or 0, the mazes decide the target; in between, they do not."""
    return float(np.mean(family_median_samples(per_maze, label) <= target))


def _num(x: float | None) -> str:
    return "nr" if x is None or not math.isfinite(x) else f"{x:.2f}"


def fmt_ratio(r: dict) -> str:
    if r["ratio"] is None:
        return "not reached"
    lo, hi = r["ci"] or (None, None)
    return f"{r['ratio']:.2f} [{_num(lo)}-{_num(hi)}]"


def below(r: dict) -> bool:
    return r["ci"] is not None and r["ci"][1] is not None and r["ci"][1] < 1


def above(r: dict) -> bool:
    return r["ci"] is not None and r["ci"][0] is not None and r["ci"][0] > 1


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep")
    ap.add_argument("simplified")
    ap.add_argument("improved", nargs="+")
    ap.add_argument("--figure")
    ap.add_argument("--target", type=float, help="also the share of resamples with the median ratio at most this")
    a = ap.parse_args(argv)
    sweep = load_sweep(a.sweep)
    _, sim = load(a.simplified)
    imps = [load(s) for s in a.improved]
    mazes = [sc for sc in sweep.loaded if sc.name in sim and all(sc.name in rows for _, rows in imps)]
    ratios: dict[str, list[dict]] = {name: [] for name, _ in imps}
    samples: dict[str, list[np.ndarray]] = {name: [] for name, _ in imps}
    print(f"simplified: {a.simplified}; improved: {', '.join(a.improved)}; metric: median {METRIC} to convergence")
    print()
    print("| maze | size | shortest | simplified: converged, median steps | "
          + " | ".join(f"{name}: converged, ratio [95 %]" for name, _ in imps) + " |")
    print("|---|---|---|---|" + "---|" * len(imps))
    for sc in mazes:
        s = sim[sc.name]
        conv_s = sum(r["converged"] == "true" for r in s)
        med_s = median_ci(_values(s, METRIC), f"maze/{sc.name}/simplified")["median"]
        cells = []
        for name, rows in imps:
            r = maze_ratio(_values(rows[sc.name], METRIC), _values(s, METRIC), f"maze/{sc.name}/{name}")
            ratios[name].append(r)
            samples[name].append(ratio_samples(_values(rows[sc.name], METRIC), _values(s, METRIC),
                                               f"maze/{sc.name}/{name}"))
            conv = sum(x["converged"] == "true" for x in rows[sc.name])
            cells.append(f"{conv}/{len(rows[sc.name])}, {fmt_ratio(r)}")
        w = sc.world
        print(f"| {sc.name} | {w.width}x{w.height} | {w.make().shortest_path_length()} | {conv_s}/{len(s)}, "
              f"{'not reached' if med_s is None or not math.isfinite(med_s) else f'{med_s:.0f}'} | "
              + " | ".join(cells) + " |")
    print()
    print("| over the mazes | " + " | ".join(name for name, _ in imps) + " |")
    print("|---|" + "---|" * len(imps))
    n = len(mazes)
    # a maze without a ratio (the improved method's median not reached) counts against it: +inf
    meds = {name: float(np.median([r["ratio"] if r["ratio"] is not None else math.inf for r in ratios[name]]))
            for name, _ in imps}
    print("| median ratio | " + " | ".join(_num(meds[name]) for name, _ in imps) + " |")
    cis = {name: family_median_ci(samples[name], f"family/{name}") for name, _ in imps}
    print("| its 95 % interval (mazes and seeds resampled) | "
          + " | ".join(f"[{_num(cis[name][0])}-{_num(cis[name][1])}]" for name, _ in imps) + " |")
    if a.target is not None:
        print(f"| resamples with the median at most {a.target:g} | "
              + " | ".join(f"{100 * share_at_most(samples[name], f'family/{name}', a.target):.0f} %" for name, _ in imps)
              + " |")
    print("| mazes with the interval below 1 | "
          + " | ".join(f"{sum(below(r) for r in ratios[name])}/{n}" for name, _ in imps) + " |")
    print("| mazes with the interval above 1 | "
          + " | ".join(f"{sum(above(r) for r in ratios[name])}/{n}" for name, _ in imps) + " |")
    print("| mazes with a ratio not reached | "
          + " | ".join(f"{sum(r['ratio'] is None for r in ratios[name])}/{n}" for name, _ in imps) + " |")
    if a.figure:
        draw(a.figure, [sc.name for sc in mazes], ratios)
    return 0


def draw(path: str, names: list[str], ratios: dict[str, list[dict]]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lo_edge, hi_edge = 0.05, 20.0  # ratios beyond are drawn at the edge (0: the simplified median not reached)
    fig, ax = plt.subplots(figsize=(11, 0.32 * len(names) + 1.8))
    k = len(ratios)
    for j, (name, rs) in enumerate(ratios.items()):
        y = np.arange(len(names)) + (j - (k - 1) / 2) * 0.8 / k
        for yi, r in zip(y, rs, strict=True):
            if r["ratio"] is None:
                continue
            lo, hi = r["ci"] or (r["ratio"], r["ratio"])
            lo = r["ratio"] if lo is None or not math.isfinite(lo) else lo
            hi = hi_edge if hi is None or not math.isfinite(hi) else hi
            ax.plot([min(max(lo, lo_edge), hi_edge), min(max(hi, lo_edge), hi_edge)], [yi, yi], color=f"C{j}", lw=1.5)
            x = min(max(r["ratio"], lo_edge), hi_edge)
            ax.plot([x], [yi], "<" if r["ratio"] < lo_edge else "o", color=f"C{j}",
                    label=name if yi == y[0] else None)
    ax.axvline(1.0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlim(lo_edge * 0.9, hi_edge * 1.1)
    ax.set_yticks(range(len(names)), [n.split("-", 3)[-1] for n in names], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlabel("improved / simplified, median learning steps to convergence (95 % bootstrap interval)")
    ax.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
