"""A sweep file's numeric fields (rig/bench/sweep.py, read with the scenario's field readers): `timeout_s`
is wall seconds, 1..86400 (a day) both included, default 900; `episodes` 1..100000; each error one line
naming the line and the field."""

from pathlib import Path

import pytest

from rig.bench.sweep import parse_sweep
from rig.world.scenario import ScenarioError

ROOT = Path(__file__).resolve().parents[3]
SWEEP = "scenarios: [paper-8x8-empty.yaml]\nmethods: [improved]\nseeds: [1, 2]\n"


def parse(extra: str = ""):
    return parse_sweep(SWEEP + extra, "x.yaml", ROOT / "scenarios")


def test_timeout_default_and_limits():
    assert parse().timeout_s == 900.0
    assert parse("timeout_s: 1\n").timeout_s == 1.0 and parse("timeout_s: 86400\n").timeout_s == 86400.0
    assert parse("timeout_s: 2.5\n").timeout_s == 2.5 and parse("episodes: 100000\n").episodes == 100000


@pytest.mark.parametrize("extra,message", [
    ("timeout_s: 0.5\n", "x.yaml:4: timeout_s: 0.5 is outside [1, 86400]"),
    ("timeout_s: 86400.5\n", "x.yaml:4: timeout_s: 86400.5 is outside [1, 86400]"),
    ("timeout_s: -1\n", "x.yaml:4: timeout_s: -1 is outside [1, 86400]"),
    ("timeout_s: soon\n", "x.yaml:4: timeout_s: expected a number, got 'soon'"),
    ("timeout_s: false\n", "x.yaml:4: timeout_s: expected a number, got False"),
    ("timeout_s: .inf\n", "x.yaml:4: timeout_s: expected a finite number, got inf"),
    ("episodes: 0\n", "x.yaml:4: episodes: 0 is outside 1..100000"),
], ids=lambda v: v.strip().replace(": ", "-").replace(" ", "-") if v.endswith("\n") else "")
def test_bad_numbers(extra, message):
    with pytest.raises(ScenarioError) as e:
        parse(extra)
    assert str(e.value) == message
