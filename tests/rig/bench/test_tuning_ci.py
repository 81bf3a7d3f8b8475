"""bench/tuning_ci.py: how firmly a tuning sweep ranks its variants (issue 24). Checked on results made for it,
where the answer is known without the code: steps without spread give the ratio exactly, a median not reached
ranks last, and variants whose seeds overlap widely are not told apart."""

from __future__ import annotations

import csv
import importlib.util
import math
from pathlib import Path

from rig.bench.columns import RESULT_COLUMNS

ROOT = Path(__file__).resolve().parents[3]
_spec = importlib.util.spec_from_file_location("tuning_ci", ROOT / "bench" / "tuning_ci.py")
tuning_ci = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tuning_ci)


def results(tmp: Path, steps: dict[tuple[str, str], list[float | None]]) -> Path:
    """results.csv of method m, variants and scenarios s1, s2: steps[(variant, scenario)] per seed, None: not
    converged."""
    rows = []
    for (variant, scenario), per_seed in steps.items():
        for seed, n in enumerate(per_seed, 101):
            rows.append({c: "" for c in RESULT_COLUMNS} | {
                "scenario": scenario, "method": "m", "variant": variant, "firmware": "scenario", "seed": seed,
                "converged": "false" if n is None else "true", "learning_steps": 20000 if n is None else n})
    with open(tmp / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, RESULT_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    return tmp


def rank(tmp: Path, steps) -> dict[str, dict]:
    _, variants, cells = tuning_ci.read_cells(results(tmp, steps) / "results.csv")
    return {r["variant"]: r for r in tuning_ci.ranking(cells, "m", variants)}


def test_a_variant_twice_as_slow_everywhere_without_spread_is_2_with_no_doubt(tmp_path):
    r = rank(tmp_path, {("a", "s1"): [1000] * 5, ("a", "s2"): [400] * 5,
                        ("b", "s1"): [2000] * 5, ("b", "s2"): [800] * 5})
    assert r["a"]["ratio"] == 1 and r["a"]["chosen_share"] == 1
    assert math.isclose(r["b"]["ratio"], 2) and all(math.isclose(x, 2) for x in r["b"]["ci"])
    assert math.isclose(r["b"]["geo_mean"], math.sqrt(2000 * 800)) and r["b"]["chosen_share"] == 0


def test_a_median_not_reached_on_one_scenario_ranks_last_whatever_the_others(tmp_path):
    r = rank(tmp_path, {("fast", "s1"): [None, None, None, 10, 10], ("fast", "s2"): [10] * 5,
                        ("slow", "s1"): [5000] * 5, ("slow", "s2"): [5000] * 5})
    assert list(r) == ["slow", "fast"] and r["fast"]["ratio"] == math.inf


def test_variants_whose_seeds_overlap_are_not_told_apart(tmp_path):
    spread = [500, 1000, 2000, 4000, 8000]
    r = rank(tmp_path, {("a", "s1"): spread, ("a", "s2"): spread,
                        ("b", "s1"): [x * 1.05 for x in spread], ("b", "s2"): [x * 1.05 for x in spread]})
    lo, hi = r["b"]["ci"]
    assert lo < 1 < hi and 0.2 < r["b"]["chosen_share"] < 0.8
