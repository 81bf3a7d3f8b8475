"""Where `rig record-golden` looks by default: the repository's scenarios/ and logs/golden/ (a module moved one
package deeper once pointed both into rig/, and record-golden then recorded nothing and exited 0)."""

from __future__ import annotations

from pathlib import Path

from rig.judge.golden import GOLDEN_DIR, SCENARIO_DIR, shipped_scenarios

REPO = Path(__file__).resolve().parents[3]


def test_the_default_places_are_the_repositorys():
    assert SCENARIO_DIR == REPO / "scenarios"
    assert GOLDEN_DIR == REPO / "logs" / "golden"


def test_every_shipped_scenario_is_listed_and_has_a_golden_log():
    listed = shipped_scenarios()
    assert listed == sorted((REPO / "scenarios").glob("*.yaml")) and len(listed) >= 6
    assert {p.name for p in GOLDEN_DIR.glob("*.mcap")} >= {"paper-8x8-empty.mcap", "paper-10x10-four-obstacles.mcap"}
