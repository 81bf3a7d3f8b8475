"""bench/maze_ratios.py's interval of the median ratio over a family of mazes (issue 24): the mazes and each
maze's seeds are resampled. Checked on families made for it, where the answer is known without the code."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
_spec = importlib.util.spec_from_file_location("maze_ratios", ROOT / "bench" / "maze_ratios.py")
maze_ratios = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(maze_ratios)


def family(ratios: list[float], seeds: int = 10) -> list[np.ndarray]:
    """Per maze, the resampled ratios of a maze whose every seed needs the same steps (no spread)."""
    return [maze_ratios.ratio_samples([1000 * r] * seeds, [1000.0] * seeds, f"m{i}") for i, r in enumerate(ratios)]


def test_mazes_without_spread_and_one_ratio_give_that_ratio_as_the_whole_interval():
    assert maze_ratios.family_median_ci(family([0.3] * 20), "t") == (0.3, 0.3)


def test_one_outlying_maze_does_not_move_the_interval_of_the_median():
    lo, hi = maze_ratios.family_median_ci(family([0.25] * 19 + [8.0]), "t")
    assert (lo, hi) == (0.25, 0.25)


def test_the_interval_spans_the_mazes_when_half_are_fast_and_half_slow():
    lo, hi = maze_ratios.family_median_ci(family([0.2] * 10 + [2.0] * 10), "t")
    assert lo == 0.2 and hi == 2.0


def test_a_maze_the_simplified_method_never_solves_counts_as_zero_and_neither_solving_as_infinite():
    never = [math.inf] * 10
    assert set(maze_ratios.ratio_samples([500.0] * 10, never, "a")) == {0.0}
    assert set(maze_ratios.ratio_samples(never, never, "b")) == {math.inf}
    lo, hi = maze_ratios.family_median_ci([maze_ratios.ratio_samples(never, never, "b")] * 3, "t")
    assert lo == hi == math.inf


def test_the_share_of_resamples_at_most_the_target_is_all_or_none_without_spread_and_half_between():
    assert maze_ratios.share_at_most(family([0.25] * 20), "t", 0.3) == 1.0
    assert maze_ratios.share_at_most(family([0.35] * 20), "t", 0.3) == 0.0
    # 10 mazes at 0.2 and 11 at 0.4: the median of a resample is 0.4 whenever it draws 11 or more of the slow ones
    share = maze_ratios.share_at_most(family([0.2] * 10 + [0.4] * 11), "t", 0.3)
    assert 0.25 < share < 0.5
