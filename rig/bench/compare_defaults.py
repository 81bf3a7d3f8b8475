"""`rig compare`'s defaults, apart from rig/bench/compare.py: the command line shows them in its help, and
every `rig` command builds that help's parser (compare.py imports numpy and the sweep engine)."""

from __future__ import annotations

from pathlib import Path

DEFAULT_SEEDS = tuple(range(1, 31))
DEFAULT_MAX_SLOWDOWN = 1.05
DEFAULT_METHOD = "improved"
DEFAULT_SCENARIO = Path(__file__).with_name("scenarios") / "compare-8x8.yaml"  # 60 runs well under 2 min on 2 cores
