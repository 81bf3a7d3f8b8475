"""The figures of a sweep (`rig bench`), drawn from DIR/results.csv and DIR/episodes.csv:

- the paper's Figure 8: learning steps per episode, median and quartile band across seeds, each method;
- the paper's Figures 4 and 7: reward of each episode against robot time, median and quartile band;
- an ablation chart: median steps to convergence with its 95 % interval for every method and variant.

The curves of one cell (scenario x method x variant x firmware) are drawn while at least half of its runs
are still learning (runs stop at convergence), so a median is always over most of the seeds.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from rig.bench.report import METRICS

FIG8, FIG47, ABLATION = "fig8-steps-per-episode.png", "fig4-7-reward-vs-robot-time.png", "ablation.png"

COLORS = {"simplified": "tab:blue", "improved": "tab:red"}
TIME_GRID_POINTS = 200


def _axes(n: int, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 3.8 * rows), squeeze=False)
    fig.suptitle(title)
    flat = [a for row in axes for a in row]
    for a in flat[n:]:
        a.set_visible(False)
    return plt, fig, flat[:n]


def _runs(episodes: list[dict[str, str]], scenario: str, method: str, variant: str, firmware: str):
    by_seed: dict[int, list[tuple[int, int, int, float]]] = defaultdict(list)
    for e in episodes:
        if (e["scenario"], e["method"], e["variant"], e["firmware"]) == (scenario, method, variant, firmware):
            by_seed[int(e["seed"])].append((int(e["episode"]), int(e["steps"]), int(e["reward_sum"]),
                                            float(e["t_end_s"])))
    return [sorted(v) for _, v in sorted(by_seed.items())]


def _draw_band(ax, xs, columns: list[list[float]], method: str, n_runs: int) -> None:
    """The median across seeds as a line, the quartiles as a band, in the method's colour."""
    med = [float(np.median(c)) for c in columns]
    q1, q3 = ([float(np.quantile(c, q)) for c in columns] for q in (0.25, 0.75))
    color = COLORS.get(method)
    ax.plot(xs, med, color=color, label=f"{method} (median of {n_runs})")
    ax.fill_between(xs, q1, q3, color=color, alpha=0.2, linewidth=0)


def _label(ax, title: str, xlabel: str, ylabel: str | None = None) -> None:
    ax.set_title(title, fontsize=9)
    ax.set_xlabel(xlabel)
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


def _save(plt, fig, png: Path) -> Path:
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return png


def figure8(summary: dict, episodes: list[dict[str, str]], png: Path) -> Path:
    v, f = summary["variants"][0], summary["firmwares"][0]
    plt, fig, axes = _axes(len(summary["scenarios"]), f"Figure 8: learning steps per episode "
                           f"(median, quartiles; {len(summary['seeds'])} seeds; variant {v})")
    for ax, s in zip(axes, summary["scenarios"], strict=True):
        for m in summary["methods"]:
            runs = _runs(episodes, s, m, v, f)
            if not runs:
                continue
            need = math.ceil(len(runs) / 2)
            xs, cols = [], []
            for ep in range(1, max(len(r) for r in runs) + 1):
                col = [r[ep - 1][1] for r in runs if len(r) >= ep]
                if len(col) < need:
                    break
                xs.append(ep)
                cols.append(col)
            if not xs:
                continue
            _draw_band(ax, xs, cols, m, len(runs))
        _label(ax, s, "learning episode", "steps (actions) in the episode")
    return _save(plt, fig, png)


def figure47(summary: dict, episodes: list[dict[str, str]], png: Path) -> Path:
    v, f = summary["variants"][0], summary["firmwares"][0]
    plt, fig, axes = _axes(len(summary["scenarios"]), f"Figures 4 and 7: reward of each episode against robot "
                           f"time (median, quartiles; {len(summary['seeds'])} seeds; variant {v})")
    for ax, s in zip(axes, summary["scenarios"], strict=True):
        for m in summary["methods"]:
            runs = [r for r in _runs(episodes, s, m, v, f) if r]
            if not runs:
                continue
            ends = sorted(r[-1][3] for r in runs)
            t_max = ends[len(ends) // 2]  # while at least half the runs are still learning
            grid = np.linspace(0, t_max, TIME_GRID_POINTS)
            cols = []
            for t in grid:
                col = []
                for r in runs:
                    if r[-1][3] >= t:
                        t_ends = [e[3] for e in r]
                        col.append(r[int(np.searchsorted(t_ends, t))][2])
                cols.append(col)
            _draw_band(ax, grid, cols, m, len(runs))
        ax.axhline(0, color="0.6", linewidth=0.6)
        _label(ax, s, "robot time (emulated s)", "sum of rewards in the episode")
    return _save(plt, fig, png)


def ablation_chart(summary: dict, png: Path) -> Path:
    f = summary["firmwares"][0]
    metric = METRICS[0][0]
    plt, fig, axes = _axes(len(summary["scenarios"]), f"Median learning steps to convergence, 95 % interval "
                           f"({len(summary['seeds'])} seeds; not reached = no bar)")
    for ax, s in zip(axes, summary["scenarios"], strict=True):
        labels, meds, los, his, colors, notes = [], [], [], [], [], []
        for c in summary["cells"]:
            if c["scenario"] != s or c["firmware"] != f:
                continue
            d = c[metric]
            m = d["median"]
            labels.append(f"{c['method']} / {c['variant']}")
            meds.append(m if m is not None else 0.0)
            lo, hi = (d["ci"] or (None, None))
            los.append(m - lo if m is not None and lo is not None else 0.0)
            his.append(hi - m if m is not None and hi is not None else 0.0)
            colors.append(COLORS.get(c["method"], "0.5"))
            open_above = m is not None and hi is None  # under half the resamples converged: no upper bound
            notes.append(f"{c['converged']}/{c['runs']}" + (", interval open above" if open_above else ""))
        y = np.arange(len(labels))
        ax.barh(y, meds, xerr=[los, his], color=colors, alpha=0.75, capsize=3)
        for yi, m, note in zip(y, meds, notes, strict=True):
            ax.text(m, yi, f" {note}", va="center", fontsize=7)
        ax.set_yticks(y, labels, fontsize=7)
        ax.invert_yaxis()
        _label(ax, s, "learning steps to convergence (converged/runs beside)")
    return _save(plt, fig, png)


def draw_all(summary: dict, rows: list[dict[str, str]], episodes: list[dict[str, str]], out: Path) -> list[Path]:
    return [figure8(summary, episodes, out / FIG8), figure47(summary, episodes, out / FIG47),
            ablation_chart(summary, out / ABLATION)]
