"""Scenario validation: the shipped scenarios load; malformed ones fail with FILE:LINE: FIELD: problem."""

import re
from pathlib import Path

import pytest

from rig.board import protocol as P
from rig.board.mcu import STEP_BUDGET_CYCLES
from rig.world.scenario import ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[3]

GOOD = """\
name: tiny
world:
  size: [4, 3]
  start: [2, 0]
  goal: [0, 3]
  obstacles: [[1, 1]]
robot:
  firmware: fw.ihx
learning:
  method: improved
  alpha: 0.5
  gamma: 0.9
  temperature: 0.125
  mu: 0.25
  nu: 0.5
  seed: 7
  shaping: 0.25
run:
  episodes: 20
  step_limit: 30
  evaluate_every: 2
  battery:
    capacity: 200
    cycle_at_episodes: [5, 10]
expect:
  converged_within: 20
  eval_path: shortest
  step_cycles_max: {budget}
""".replace("{budget}", str(STEP_BUDGET_CYCLES))


def parse(text):
    return parse_scenario(text, "s.yaml", Path("/base"))


def err(text):
    with pytest.raises(ScenarioError) as e:
        parse(text)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


def test_step_budget_word_is_the_firmware_budget():
    """`step_cycles_max: budget` is rig/board/mcu.py's real-time budget; a number is taken as written."""
    assert parse(GOOD.replace(f"step_cycles_max: {STEP_BUDGET_CYCLES}", "step_cycles_max: budget")
                 ).expect.step_cycles_max == STEP_BUDGET_CYCLES
    assert parse(GOOD.replace(f"step_cycles_max: {STEP_BUDGET_CYCLES}", "step_cycles_max: 2000")
                 ).expect.step_cycles_max == 2000


def test_good_scenario():
    s = parse(GOOD)
    assert s.name == "tiny" and s.world.width == 4 and s.world.height == 3
    assert s.world.obstacles == ((1, 1),)
    assert s.robot.firmware == Path("/base/fw.ihx") and s.robot.baud == 57600 and s.robot.eeprom == "fresh"
    assert s.run.cycle_at_episodes == (5, 10) and s.run.battery_capacity == 200
    assert s.run.eval_step_limit == 2 * 3  # default: twice the shortest path (3 moves)
    assert s.expect.eval_path_shortest and s.expect.converged_within == 20
    cfg = s.config("improved")
    assert cfg.features == P.METHOD_IMPROVED and cfg.goal == 3 and cfg.width == 4 and cfg.seed == 7
    assert len(cfg.encode()) == P.CONFIG_LEN


@pytest.mark.parametrize("extra,method,features", [
    ("", "improved", P.FEATURE_DIRECTED | P.FEATURE_SHAPING | P.FEATURE_MASK),
    ("", "simplified", 0),
    ("  directed: off\n", "improved", P.FEATURE_SHAPING | P.FEATURE_MASK),
    ("  mask: off\n", "improved", P.FEATURE_DIRECTED | P.FEATURE_SHAPING),
    ("  shaping: off\n", "improved", P.FEATURE_DIRECTED | P.FEATURE_MASK),
    ("  q_start: random\n", "improved", P.METHOD_IMPROVED | P.FEATURE_RANDOM_Q),
    ("  directed: on\n  q_start: random\n", "simplified", P.FEATURE_DIRECTED | P.FEATURE_RANDOM_Q),
    ("  improved: {shaping: off, mask: off}\n", "improved", P.FEATURE_DIRECTED),
    # the potential's distance (docs/protocol.md: bit 4, FEATURE_MANHATTAN), sent only with a potential
    ("  potential: manhattan\n", "improved", P.METHOD_IMPROVED | P.FEATURE_MANHATTAN),
    ("  potential: chebyshev\n", "improved", P.METHOD_IMPROVED),
    ("  potential: manhattan\n", "simplified", 0),
    ("  potential: manhattan\n  shaping: off\n", "improved", P.FEATURE_DIRECTED | P.FEATURE_MASK),
    ("  simplified: {potential: manhattan}\n", "improved", P.METHOD_IMPROVED),
])
def test_feature_switches_reach_the_config(extra, method, features):
    """learning.method is a preset of the CONFIG feature switches; each switch given overrides it."""
    text = GOOD.replace("  shaping: 0.25\n", "", 1).replace("  seed: 7\n", "  seed: 7\n" + extra, 1)
    if "shaping: off" not in extra:
        text = text.replace("  seed: 7\n", "  seed: 7\n  shaping: 0.25\n", 1)
    text = text.replace("  method: improved", "  methods: [simplified, improved]", 1)
    cfg = parse(text).config(method)
    assert cfg.features == features
    assert cfg.encode()[0] == features and len(cfg.encode()) == P.CONFIG_LEN
    if features & P.FEATURE_RANDOM_Q:
        assert cfg.encode()[15] == P.q08(0.1)


@pytest.mark.parametrize("old,new,where", [
    ("  shaping: 0.25", "  shaping: on", r"s\.yaml:17: learning\.shaping: expected off or the shaping scale"),
    ("  shaping: 0.25", "  shaping: 0.25\n  mask: maybe", r"s\.yaml:18: learning\.mask: expected true or false"),
    ("  shaping: 0.25", "  shaping: 0.25\n  q_start: ones", r"s\.yaml:18: learning\.q_start: 'ones' is not one of zero, random"),
    ("  shaping: 0.25", "  shaping: 0.25\n  q_range: 0", r"s\.yaml:18: learning\.q_range: 0 is outside"),
    ("  shaping: 0.25", "  shaping: 0.25\n  potential: euclid",
     r"s\.yaml:18: learning\.potential: 'euclid' is not one of chebyshev, manhattan"),
    ("  size: [4, 3]", "  size: [4, x]", r"s\.yaml:3: world\.size: expected \[width, height\]"),
    ("  start: [2, 0]", "  start: [5, 0]", r"s\.yaml:4: world\.start: \[5, 0\] is outside the 4x3 grid"),
    ("  obstacles: [[1, 1]]", "  obstacles: [[1, 1], [0, 3]]", r"s\.yaml:6: world\.obstacles\[1\]: obstacle \[0, 3\] is on the goal"),
    ("  alpha: 0.5", "  alpha: 1.5", r"s\.yaml:11: learning\.alpha: 1\.5 is outside"),
    ("  method: improved", "  method: clever", r"s\.yaml:10: learning\.method: 'clever' is not one of simplified, improved"),
    ("  seed: 7", "  seed: seven", r"s\.yaml:16: learning\.seed: expected an integer"),
    ("  episodes: 20", "  episodes: 20\n  epsiodes: 3", r"s\.yaml:20: run\.epsiodes: unknown field"),
    ("    cycle_at_episodes: [5, 10]", "    cycle_at_episodes: [10, 5]", r"s\.yaml:24: run\.battery\.cycle_at_episodes: .*increasing"),
    ("  eval_path: shortest", "  eval_path: longest", r"s\.yaml:27: expect\.eval_path: expected 'shortest'"),
    ("  firmware: fw.ihx", "  firmware: fw.ihx\n  baud: 115200", r"s\.yaml:9: robot\.baud: 115200 is not a firmware baud rate"),
    ("  evaluate_every: 2\n", "", r"s\.yaml:18: run: missing field 'evaluate_every'"),
    ("  converged_within: 20", "  converged_within: 50", r"s\.yaml:26: expect\.converged_within: 50 is outside 1\.\.20"),
    ("  step_cycles_max: 2764", "  step_cycles_max: fast", r"s\.yaml:28: expect\.step_cycles_max: expected a cycle count or 'budget'"),
    ("  step_cycles_max: 2764", "  step_cycles_max: 0", r"s\.yaml:28: expect\.step_cycles_max: 0 is outside 1\.\.65535"),
])
def test_errors_name_file_line_field(old, new, where):
    assert old in GOOD
    msg = err(GOOD.replace(old, new, 1))
    assert re.search(where, msg), msg


def test_yaml_syntax_error_has_the_line():
    msg = err(GOOD.replace("  gamma: 0.9", "  gamma: [0.9"))
    assert re.match(r"s\.yaml:\d+: \(file\): YAML syntax", msg), msg


def test_duplicate_field():
    msg = err(GOOD.replace("  gamma: 0.9", "  gamma: 0.9\n  gamma: 0.8"))
    assert msg.startswith("s.yaml:13: learning.gamma: duplicate field"), msg


def test_unreachable_goal_and_map_errors():
    walled = GOOD.replace("  obstacles: [[1, 1]]", "  obstacles: [[0, 2], [1, 2], [2, 2]]")
    assert "cannot be reached" in err(walled)
    mapped = GOOD.replace("  size: [4, 3]\n  start: [2, 0]\n  goal: [0, 3]\n  obstacles: [[1, 1]]\n",
                          "  map: |\n    ...G\n    .#..\n    S..x\n")
    msg = err(mapped)
    assert msg.startswith("s.yaml:3: world.map: map row 2 col 3: unknown character 'x'"), msg
    ok = parse(mapped.replace("S..x", "S..."))
    assert ok.world.start == (2, 0) and ok.world.goal == (0, 3) and ok.world.obstacles == ((1, 1),)


def test_moving_obstacle_validation():
    moving = GOOD.replace("  obstacles: [[1, 1]]\n",
                          "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2], [0, 2]]\n      period_steps: 2\n")
    msg = err(moving)
    assert msg.startswith("s.yaml:2: world: moving obstacle 0: [2, 2] -> [0, 2] is not a move to a neighbour"), msg
    ok = parse(moving.replace("[[2, 2], [0, 2]]", "[[2, 2], [1, 2]]"))
    assert ok.world.moving[0].path == ((2, 2), (1, 2)) and ok.world.moving[0].period_steps == 2
    msg = err(moving.replace("period_steps: 2", "period_steps: 0"))
    assert msg.startswith("s.yaml:9: world.moving[0].period_steps: 0 is outside 1..1000"), msg


def test_comparison_methods():
    s = parse(GOOD.replace("  method: improved", "  methods: [simplified, improved]"))
    assert s.learning.methods == ("simplified", "improved")
    msg = err(GOOD.replace("  method: improved", "  methods: [simplified, simplified]"))
    assert "learning.methods: expected a list of distinct methods" in msg


def test_empty_and_missing_files(tmp_path):
    assert err("") == "s.yaml:1: (file): the scenario is empty"
    assert err("- a\n- b\n").startswith("s.yaml:1: (file): expected a mapping")
    with pytest.raises(ScenarioError, match=r"nope\.yaml:1: \(file\): no such scenario file"):
        load_scenario(tmp_path / "nope.yaml")


@pytest.mark.parametrize("path", sorted((ROOT / "scenarios").glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    s = load_scenario(path)
    assert s.name == path.stem
    assert s.robot.firmware.resolve() == (ROOT / "firmware" / "robot.ihx").resolve()
    assert s.world.make().shortest_path_length() is not None
    assert s.expect.names()


def test_shipped_set_is_complete():
    names = {p.stem for p in (ROOT / "scenarios").glob("*.yaml")}
    assert {"paper-8x8-empty", "paper-10x10-four-obstacles", "battery-cycles"} <= names
    assert any(load_scenario(ROOT / "scenarios" / f"{n}.yaml").world.moving for n in names)
    assert any(len(load_scenario(ROOT / "scenarios" / f"{n}.yaml").learning.methods) == 2 for n in names)
    assert load_scenario(ROOT / "scenarios" / "battery-cycles.yaml").expect.power_cycles_min >= 3


def test_per_method_overrides():
    text = GOOD.replace("  method: improved", "  methods: [simplified, improved]").replace(
        "  shaping: 0.25\n", "  shaping: 0.25\n  simplified:\n    temperature: 0.3\n")
    s = parse(text)
    assert s.config("simplified").temperature == 0.3 and s.config("improved").temperature == 0.125
    assert s.config("simplified").alpha == s.config("improved").alpha == 0.5
    msg = err(text.replace("    temperature: 0.3", "    temperature: -1"))
    assert msg.startswith("s.yaml:19: learning.simplified.temperature: -1 is outside"), msg
    msg = err(GOOD.replace("  shaping: 0.25\n", "  shaping: 0.25\n  simplified:\n    temperature: 0.3\n"))
    assert "learning.simplified: overrides for simplified, which this scenario does not run" in msg
