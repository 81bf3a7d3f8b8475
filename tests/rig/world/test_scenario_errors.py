"""Scenario validation, field by field: each bad input gives exactly one line, ``FILE:LINE: FIELD: problem``
(docs/scenarios.md), naming the line of the field (of its key; the section's when the field is missing), the
field's dotted path and the problem with its limits; and what a good input gives, defaults included.

The limits are docs/scenarios.md's and docs/protocol.md's: grid sides 1..16; alpha (0, 1), gamma [0, 1) and
nu, shaping, q_range in Q0.8 (steps of 1/256, at most 255/256 = 0.996094), temperature and mu in Q8.8 (at most
65535/256 = 255.996); seed 0..65535; step limits u16 (1..65535); battery >= 20; the firmware's bauds 9600 and
57600 at 11.0592 MHz; a file of at most 256 KB, collections nested at most 32 deep, at most 100 000 values."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from rig.board import protocol as P
from rig.world.scenario import ScenarioError, load_scenario, parse_scenario

BASE = """\
name: tiny
description: a small world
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
"""
LINES = BASE.splitlines()
# the map form of the same world, in place of lines 4..7
MAP = "  map: |\n    ...G\n    .#..\n    S...\n"
Q08 = "the robot's Q0.8 (steps of 0.00390625)"
Q88 = "the robot's Q8.8 (steps of 0.00390625)"
WORLD_FIELDS = "size, start, goal, obstacles, map, moving"
LEARNING_FIELDS = ("method, methods, alpha, gamma, temperature, mu, nu, seed, shaping, directed, mask, q_start, "
                   "q_range, potential, simplified, improved")
PARAMS = "alpha, gamma, temperature, mu, nu, seed, shaping, directed, mask, q_start, q_range, potential"


def edit(changes: dict[int, str]) -> str:
    """BASE with lines replaced (1-based line -> text, which may hold several lines or none)."""
    lines = list(LINES)
    for n, text in changes.items():
        lines[n - 1] = text
    return "".join(line + "\n" for line in "\n".join(lines).split("\n") if line != "\x00")


DROP = "\x00"


def parse(text: str, filename: str = "s.yaml"):
    return parse_scenario(text, filename, Path("/base"))


def error_of(text: str, filename: str = "s.yaml") -> str:
    with pytest.raises(ScenarioError) as e:
        parse(text, filename)
    return str(e.value)


def test_the_base_is_good():
    s = parse(BASE)
    assert s.name == "tiny" and s.description == "a small world"
    assert (s.world.width, s.world.height, s.world.start, s.world.goal) == (4, 3, (2, 0), (0, 3))
    assert s.world.obstacles == ((1, 1),) and s.world.moving == ()


# (what, {line: new text}, the exact message)
BAD = [
    # -- the file --
    ("not a mapping", None, "s.yaml:1: (file): expected a mapping of fields "
     "(name, description, world, robot, learning, run, expect)"),
    ("unknown top field", {28: "  eval_path: shortest\nwrold: 1"},
     "s.yaml:29: wrold: unknown field (known: name, description, world, robot, learning, run, expect)"),
    ("a key that is not a name", {7: "  obstacles: [[1, 1]]\n  7: x"}, "s.yaml:8: world.7: keys must be names"),
    ("a top key that is not a name", {1: "name: tiny\n3: x"}, "s.yaml:2: 3: keys must be names"),
    ("a key that is a list", {7: "  obstacles: [[1, 1]]\n  ? [a, b]\n  : 1"},
     "s.yaml:8: world.['a', 'b']: keys must be names"),
    ("duplicate field", {13: "  gamma: 0.9\n  gamma: 0.8"}, "s.yaml:14: learning.gamma: duplicate field"),
    ("world missing", {3: DROP, 4: DROP, 5: DROP, 6: DROP, 7: DROP}, "s.yaml:1: (file): missing field 'world'"),
    ("name with a slash", {1: "name: a/b"}, "s.yaml:1: name: 'a/b' cannot name a log file"),
    ("name with a backslash", {1: "name: 'a\\b'"}, "s.yaml:1: name: 'a\\\\b' cannot name a log file"),
    ("hidden name", {1: "name: .tiny"}, "s.yaml:1: name: '.tiny' cannot name a log file"),
    ("empty name", {1: "name: ''"}, "s.yaml:1: name: '' cannot name a log file"),
    ("name not text", {1: "name: 5"}, "s.yaml:1: name: expected text, got 5"),
    # -- world, size + obstacles --
    ("world not a mapping", {3: "world: 5", 4: DROP, 5: DROP, 6: DROP, 7: DROP},
     f"s.yaml:3: world: expected a mapping of fields ({WORLD_FIELDS})"),
    ("world empty", {3: "world:", 4: DROP, 5: DROP, 6: DROP, 7: DROP},
     f"s.yaml:3: world: expected a mapping of fields ({WORLD_FIELDS})"),
    ("world unknown field", {7: "  obstacles: [[1, 1]]\n  walls: []"},
     f"s.yaml:8: world.walls: unknown field (known: {WORLD_FIELDS})"),
    ("size missing", {4: DROP}, "s.yaml:3: world: missing field 'size'"),
    ("size of one number", {4: "  size: [4]"}, "s.yaml:4: world.size: expected [width, height], got [4]"),
    ("size of three", {4: "  size: [4, 3, 1]"}, "s.yaml:4: world.size: expected [width, height], got [4, 3, 1]"),
    ("size not a list", {4: "  size: 4"}, "s.yaml:4: world.size: expected [width, height], got 4"),
    ("size with a bool", {4: "  size: [4, true]"}, "s.yaml:4: world.size: expected [width, height], got [4, True]"),
    ("size with a bool first", {4: "  size: [true, 3]"},
     "s.yaml:4: world.size: expected [width, height], got [True, 3]"),
    ("size with text", {4: "  size: [4, x]"}, "s.yaml:4: world.size: expected [width, height], got [4, 'x']"),
    ("size with a float", {4: "  size: [4.0, 3]"}, "s.yaml:4: world.size: expected [width, height], got [4.0, 3]"),
    ("too wide", {4: "  size: [17, 3]"}, "s.yaml:4: world.size: grid 17x3 outside 1..16 per side"),
    ("too high", {4: "  size: [4, 17]"}, "s.yaml:4: world.size: grid 4x17 outside 1..16 per side"),
    ("no width", {4: "  size: [0, 3]"}, "s.yaml:4: world.size: grid 0x3 outside 1..16 per side"),
    ("obstacles not a list", {7: "  obstacles: 5"}, "s.yaml:7: world.obstacles: expected a list of [row, col]"),
    ("obstacle off the grid", {7: "  obstacles: [[1, 1], [3, 0]]"},
     "s.yaml:7: world.obstacles[1]: [3, 0] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("obstacle past the last column", {7: "  obstacles: [[1, 4]]"},
     "s.yaml:7: world.obstacles[0]: [1, 4] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("obstacle at a negative row", {7: "  obstacles: [[-1, 0]]"},
     "s.yaml:7: world.obstacles[0]: [-1, 0] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("obstacle at a negative column", {7: "  obstacles: [[0, -1]]"},
     "s.yaml:7: world.obstacles[0]: [0, -1] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("obstacle of one number", {7: "  obstacles: [[1]]"}, "s.yaml:7: world.obstacles[0]: expected [row, col], got [1]"),
    ("obstacle of three", {7: "  obstacles: [[1, 1, 1]]"},
     "s.yaml:7: world.obstacles[0]: expected [row, col], got [1, 1, 1]"),
    ("obstacle not a list", {7: "  obstacles: [1]"}, "s.yaml:7: world.obstacles[0]: expected [row, col], got 1"),
    ("obstacle with a float", {7: "  obstacles: [[1, 1.5]]"},
     "s.yaml:7: world.obstacles[0]: expected [row, col], got [1, 1.5]"),
    ("obstacle with a bool", {7: "  obstacles: [[true, 1]]"},
     "s.yaml:7: world.obstacles[0]: expected [row, col], got [True, 1]"),
    ("obstacle on the start", {7: "  obstacles: [[1, 1], [2, 0]]"},
     "s.yaml:7: world.obstacles[1]: obstacle [2, 0] is on the start"),
    ("obstacle on the goal", {7: "  obstacles:\n    - [1, 1]\n    - [0, 3]"},
     "s.yaml:9: world.obstacles[1]: obstacle [0, 3] is on the goal"),   # the item's own line
    ("start missing", {5: DROP}, "s.yaml:3: world: missing field 'start'"),
    ("goal missing", {6: DROP}, "s.yaml:3: world: missing field 'goal'"),
    ("start off the grid", {5: "  start: [3, 0]"},
     "s.yaml:5: world.start: [3, 0] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("goal off the grid", {6: "  goal: [0, 4]"},
     "s.yaml:6: world.goal: [0, 4] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("start not a cell", {5: "  start: here"}, "s.yaml:5: world.start: expected [row, col], got 'here'"),
    ("start on the goal", {5: "  start: [0, 3]"}, "s.yaml:3: world: start and goal are the same cell"),
    ("goal walled off", {7: "  obstacles: [[0, 2], [1, 2], [2, 2]]"},
     "s.yaml:3: world: the goal [0, 3] cannot be reached from the start [2, 0]"),
    # -- world, the map --
    ("map and size", {4: "  size: [4, 3]\n" + MAP.rstrip("\n"), 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:5: world.map: give either map or size + obstacles, not both"),
    ("map and obstacles", {4: MAP.rstrip("\n"), 5: DROP, 6: DROP},
     "s.yaml:4: world.map: give either map or size + obstacles, not both"),
    ("map not text", {4: "  map: 5", 5: DROP, 6: DROP, 7: DROP}, "s.yaml:4: world.map: expected text, got 5"),
    ("map with an unknown character", {4: MAP.replace("S...", "S..x").rstrip("\n"), 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:4: world.map: map row 2 col 3: unknown character 'x' (use . # S G)"),
    ("map with rows of two widths", {4: MAP.replace("S...", "S..").rstrip("\n"), 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:4: world.map: map row 2 has 3 columns, row 0 has 4"),
    ("map with two goals", {4: MAP.replace("S...", "S.G.").rstrip("\n"), 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:4: world.map: map row 2 col 2: a second goal 'G'"),
    ("map too wide", {4: "  map: |\n    S................G", 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:4: world.map: grid 18x1 outside 1..16 per side"),
    ("map with a start and a start field", {4: MAP.rstrip("\n"), 6: DROP, 7: DROP},
     "s.yaml:8: world.start: the map already has a start 'S'"),
    ("map with a goal and a goal field", {4: MAP.rstrip("\n"), 5: DROP, 7: DROP},
     "s.yaml:8: world.goal: the map already has a goal 'G'"),
    ("map without a start", {4: MAP.replace("S", ".").rstrip("\n"), 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:3: world: missing field 'start'"),
    ("map without a goal", {4: MAP.replace("G", ".").rstrip("\n"), 5: DROP, 6: DROP, 7: DROP},
     "s.yaml:3: world: missing field 'goal'"),
    ("start field on a map obstacle", {4: MAP.replace("S", ".").rstrip("\n"), 5: "  start: [1, 1]", 6: DROP,
                                       7: DROP},
     "s.yaml:4: world.map: obstacle [1, 1] is on the start"),
    # -- world, moving obstacles --
    ("moving not a list", {7: "  obstacles: [[1, 1]]\n  moving: 5"},
     "s.yaml:8: world.moving: expected a list of moving obstacles"),
    ("moving obstacle not a mapping", {7: "  obstacles: [[1, 1]]\n  moving: [5]"},
     "s.yaml:8: world.moving[0]: expected a mapping of fields (path, period_steps, mode)"),
    ("moving obstacle unknown field", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2]]\n      speed: 2"},
     "s.yaml:10: world.moving[0].speed: unknown field (known: path, period_steps, mode)"),
    ("moving obstacle empty", {7: "  obstacles: [[1, 1]]\n  moving:\n    -"},
     "s.yaml:9: world.moving[0]: expected a mapping of fields (path, period_steps, mode)"),
    ("moving path missing", {7: "  obstacles: [[1, 1]]\n  moving:\n    - mode: loop"},
     "s.yaml:9: world.moving[0]: missing field 'path'"),
    ("moving path empty", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: []"},
     "s.yaml:9: world.moving[0].path: expected a non-empty list of [row, col]"),
    ("moving path not a list", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: 5"},
     "s.yaml:9: world.moving[0].path: expected a non-empty list of [row, col]"),
    ("moving path off the grid", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2], [3, 2]]"},
     "s.yaml:9: world.moving[0].path[1]: [3, 2] is outside the 4x3 grid (row 0..2, col 0..3)"),
    ("second moving obstacle", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2]]\n    - path: [[2, 2], [2]]"},
     "s.yaml:10: world.moving[1].path[1]: expected [row, col], got [2]"),
    ("moving period 0", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2]]\n      period_steps: 0"},
     "s.yaml:10: world.moving[0].period_steps: 0 is outside 1..1000"),
    ("moving period 1001", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2]]\n      period_steps: 1001"},
     "s.yaml:10: world.moving[0].period_steps: 1001 is outside 1..1000"),
    ("moving period a bool", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2]]\n      period_steps: true"},
     "s.yaml:10: world.moving[0].period_steps: expected an integer, got True"),
    ("moving mode", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2]]\n      mode: zigzag"},
     "s.yaml:10: world.moving[0].mode: 'zigzag' is not one of loop, bounce"),
    ("moving jump", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2], [0, 2]]"},
     "s.yaml:3: world: moving obstacle 0: [2, 2] -> [0, 2] is not a move to a neighbour"),
    ("moving onto the goal", {7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[1, 3], [0, 3]]"},
     "s.yaml:3: world: moving obstacle 0: cell [0, 3] is on an obstacle, the start or the goal"),
    # -- robot --
    ("robot missing its firmware", {9: "  baud: 9600"}, "s.yaml:8: robot: missing field 'firmware'"),
    ("robot unknown field", {9: "  firmware: fw.ihx\n  port: x"},
     "s.yaml:10: robot.port: unknown field (known: firmware, clock_hz, baud, eeprom, start)"),
    ("firmware not text", {9: "  firmware: 5"}, "s.yaml:9: robot.firmware: expected text, got 5"),
    ("another clock", {9: "  firmware: fw.ihx\n  clock_hz: 12000000"},
     "s.yaml:10: robot.clock_hz: the firmware's baud divisors assume 11059200 Hz, got 12000000"),
    ("clock not a number", {9: "  firmware: fw.ihx\n  clock_hz: fast"},
     "s.yaml:10: robot.clock_hz: expected an integer, got 'fast'"),
    ("another baud", {9: "  firmware: fw.ihx\n  baud: 115200"},
     "s.yaml:10: robot.baud: 115200 is not a firmware baud rate (9600, 57600)"),
    ("baud as text", {9: "  firmware: fw.ihx\n  baud: fast"}, "s.yaml:10: robot.baud: expected an integer, got 'fast'"),
    ("eeprom not text", {9: "  firmware: fw.ihx\n  eeprom: 5"}, "s.yaml:10: robot.eeprom: expected text, got 5"),
    ("robot start", {9: "  firmware: fw.ihx\n  start: wipe"},
     "s.yaml:10: robot.start: 'wipe' is not one of erased, keep"),
    # -- learning --
    ("method and methods", {11: "  method: improved\n  methods: [improved]"},
     "s.yaml:12: learning.methods: give either method or methods"),
    ("no method", {11: DROP}, "s.yaml:10: learning: missing field 'method'"),
    ("method not text", {11: "  method: 5"}, "s.yaml:11: learning.method: expected text, got 5"),
    ("unknown method", {11: "  method: clever"}, "s.yaml:11: learning.method: 'clever' is not one of simplified, improved"),
    ("methods empty", {11: "  methods: []"},
     "s.yaml:11: learning.methods: expected a list of distinct methods from simplified, improved"),
    ("methods not a list", {11: "  methods: improved"},
     "s.yaml:11: learning.methods: expected a list of distinct methods from simplified, improved"),
    ("methods twice the same", {11: "  methods: [improved, improved]"},
     "s.yaml:11: learning.methods: expected a list of distinct methods from simplified, improved"),
    ("methods with an unknown one", {11: "  methods: [improved, clever]"},
     "s.yaml:11: learning.methods[1]: 'clever' is not one of simplified, improved"),
    ("learning unknown field", {18: "  shaping: 0.25\n  epsilon: 0.1"},
     f"s.yaml:19: learning.epsilon: unknown field (known: {LEARNING_FIELDS})"),
    ("alpha missing", {12: DROP}, "s.yaml:10: learning: missing field 'alpha'"),
    ("gamma missing", {13: DROP}, "s.yaml:10: learning: missing field 'gamma'"),
    ("temperature missing", {14: DROP}, "s.yaml:10: learning: missing field 'temperature'"),
    ("alpha 0", {12: "  alpha: 0"},
     f"s.yaml:12: learning.alpha: 0 is outside (0, 0.996094]: the smallest value of {Q08} it takes is 0.00390625"),
    ("alpha vanishes", {12: "  alpha: 0.001"},
     f"s.yaml:12: learning.alpha: 0.001 becomes 0 in {Q08}: the smallest it takes is 0.00390625"),
    ("alpha 1.5", {12: "  alpha: 1.5"}, f"s.yaml:12: learning.alpha: 1.5 is outside 0..0.996094, the range of {Q08}"),
    ("alpha negative", {12: "  alpha: -0.5"}, f"s.yaml:12: learning.alpha: -0.5 is outside 0..0.996094, the range of {Q08}"),
    ("alpha as text", {12: "  alpha: fast"}, "s.yaml:12: learning.alpha: expected a number, got 'fast'"),
    ("alpha a bool", {12: "  alpha: true"}, "s.yaml:12: learning.alpha: expected a number, got True"),
    ("alpha NaN", {12: "  alpha: .nan"}, "s.yaml:12: learning.alpha: expected a finite number, got nan"),
    ("alpha infinite", {12: "  alpha: .inf"}, "s.yaml:12: learning.alpha: expected a finite number, got inf"),
    ("gamma 1", {13: "  gamma: 1.0"}, f"s.yaml:13: learning.gamma: 1 is outside 0..0.996094, the range of {Q08}"),
    ("temperature 0", {14: "  temperature: 0"},
     f"s.yaml:14: learning.temperature: 0 is outside (0, 255.996]: the smallest value of {Q88} it takes is 0.00390625"),
    ("temperature 256", {14: "  temperature: 256"},
     f"s.yaml:14: learning.temperature: 256 is outside 0..255.996, the range of {Q88}"),
    ("mu vanishes", {15: "  mu: 0.001"},
     f"s.yaml:15: learning.mu: 0.001 becomes 0 in {Q88}: write 0 or at least 0.00390625"),
    ("nu 1", {16: "  nu: 1"}, f"s.yaml:16: learning.nu: 1 is outside 0..0.996094, the range of {Q08}"),
    ("seed negative", {17: "  seed: -1"}, "s.yaml:17: learning.seed: -1 is outside 0..65535"),
    ("seed past 16 bits", {17: "  seed: 65536"}, "s.yaml:17: learning.seed: 65536 is outside 0..65535"),
    ("seed as text", {17: "  seed: seven"}, "s.yaml:17: learning.seed: expected an integer, got 'seven'"),
    ("seed a float", {17: "  seed: 7.0"}, "s.yaml:17: learning.seed: expected an integer, got 7.0"),
    ("shaping missing for improved", {18: DROP}, "s.yaml:10: learning: missing field 'shaping'"),
    ("shaping 0 for improved", {18: "  shaping: 0"},
     f"s.yaml:18: learning.shaping: 0 is outside (0, 0.996094]: the smallest value of {Q08} it takes is 0.00390625"),
    ("shaping on", {18: "  shaping: on"},
     "s.yaml:18: learning.shaping: expected off or the shaping scale, a number in (0, 1)"),
    ("directed maybe", {18: "  shaping: 0.25\n  directed: maybe"},
     "s.yaml:19: learning.directed: expected true or false, got 'maybe'"),
    ("mask as a number", {18: "  shaping: 0.25\n  mask: 1"}, "s.yaml:19: learning.mask: expected true or false, got 1"),
    ("q_start", {18: "  shaping: 0.25\n  q_start: ones"},
     "s.yaml:19: learning.q_start: 'ones' is not one of zero, random"),
    ("q_range 0", {18: "  shaping: 0.25\n  q_range: 0"},
     f"s.yaml:19: learning.q_range: 0 is outside (0, 0.996094]: the smallest value of {Q08} it takes is 0.00390625"),
    ("potential", {18: "  shaping: 0.25\n  potential: euclid"},
     "s.yaml:19: learning.potential: 'euclid' is not one of chebyshev, manhattan"),
    ("overrides for a method not run", {18: "  shaping: 0.25\n  simplified:\n    temperature: 0.3"},
     "s.yaml:19: learning.simplified: overrides for simplified, which this scenario does not run"),
    ("overrides not a mapping", {18: "  shaping: 0.25\n  improved: 5"},
     f"s.yaml:19: learning.improved: expected a mapping of fields ({PARAMS})"),
    ("override unknown field", {18: "  shaping: 0.25\n  improved:\n    method: simplified"},
     f"s.yaml:20: learning.improved.method: unknown field (known: {PARAMS})"),
    ("override out of range", {18: "  shaping: 0.25\n  improved:\n    temperature: -1"},
     f"s.yaml:20: learning.improved.temperature: -1 is outside 0..255.996, the range of {Q88}"),
    ("override of shaping 0 for improved", {18: "  shaping: 0.25\n  improved: {shaping: 0}"},
     f"s.yaml:19: learning.improved.shaping: 0 is outside (0, 0.996094]: the smallest value of {Q08} it takes is "
     "0.00390625"),
    ("override shaping on", {18: "  shaping: 0.25\n  improved: {shaping: on}"},
     "s.yaml:19: learning.improved.shaping: expected off or the shaping scale, a number in (0, 1)"),
    ("comparison without a shaping scale", {11: "  methods: [simplified, improved]", 18: DROP},
     "s.yaml:10: learning: missing field 'shaping'"),
    # -- run --
    ("run missing", {19: DROP, 20: DROP, 21: DROP, 22: DROP, 23: DROP, 24: DROP, 25: DROP},
     "s.yaml:1: (file): missing field 'run'"),
    ("run unknown field", {20: "  episodes: 20\n  epsiodes: 3"},
     "s.yaml:21: run.epsiodes: unknown field (known: episodes, step_limit, evaluate_every, eval_step_limit, "
     "stop_on_convergence, converged_after, battery)"),
    ("episodes missing", {20: DROP}, "s.yaml:19: run: missing field 'episodes'"),
    ("episodes 0", {20: "  episodes: 0"}, "s.yaml:20: run.episodes: 0 is outside 1..100000"),
    ("episodes 100001", {20: "  episodes: 100001"}, "s.yaml:20: run.episodes: 100001 is outside 1..100000"),
    ("step_limit missing", {21: DROP}, "s.yaml:19: run: missing field 'step_limit'"),
    ("step_limit 0", {21: "  step_limit: 0"}, "s.yaml:21: run.step_limit: 0 is outside 1..65535"),
    ("step_limit past 16 bits", {21: "  step_limit: 65536"}, "s.yaml:21: run.step_limit: 65536 is outside 1..65535"),
    ("evaluate_every missing", {22: DROP}, "s.yaml:19: run: missing field 'evaluate_every'"),
    ("evaluate_every 0", {22: "  evaluate_every: 0"}, "s.yaml:22: run.evaluate_every: 0 is outside 1..20"),
    ("evaluate_every past the episodes", {22: "  evaluate_every: 21"},
     "s.yaml:22: run.evaluate_every: 21 is outside 1..20"),
    ("eval_step_limit 0", {22: "  evaluate_every: 2\n  eval_step_limit: 0"},
     "s.yaml:23: run.eval_step_limit: 0 is outside 1..65535"),
    ("eval_step_limit past 16 bits", {22: "  evaluate_every: 2\n  eval_step_limit: 65536"},
     "s.yaml:23: run.eval_step_limit: 65536 is outside 1..65535"),
    ("stop_on_convergence", {22: "  evaluate_every: 2\n  stop_on_convergence: maybe"},
     "s.yaml:23: run.stop_on_convergence: expected true or false, got 'maybe'"),
    ("converged_after 0", {22: "  evaluate_every: 2\n  converged_after: 0"},
     "s.yaml:23: run.converged_after: 0 is outside 1..1000"),
    ("converged_after 1001", {22: "  evaluate_every: 2\n  converged_after: 1001"},
     "s.yaml:23: run.converged_after: 1001 is outside 1..1000"),
    ("battery not a mapping", {23: "  battery: 5", 24: DROP, 25: DROP},
     "s.yaml:23: run.battery: expected a mapping of fields (capacity, cycle_at_episodes)"),
    ("battery unknown field", {24: "    capacity: 200\n    volts: 5"},
     "s.yaml:25: run.battery.volts: unknown field (known: capacity, cycle_at_episodes)"),
    ("battery too small", {24: "    capacity: 19"}, "s.yaml:24: run.battery.capacity: 19 is outside 20..65535"),
    ("battery too large", {24: "    capacity: 65536"}, "s.yaml:24: run.battery.capacity: 65536 is outside 20..65535"),
    ("cycles not a list", {25: "    cycle_at_episodes: 5"},
     "s.yaml:25: run.battery.cycle_at_episodes: expected a list of episode numbers"),
    ("cycle at episode 0", {25: "    cycle_at_episodes: [0]"},
     "s.yaml:25: run.battery.cycle_at_episodes[0]: expected an episode number 1..20, got 0"),
    ("cycle past the episodes", {25: "    cycle_at_episodes: [5, 21]"},
     "s.yaml:25: run.battery.cycle_at_episodes[1]: expected an episode number 1..20, got 21"),
    ("cycle a bool", {25: "    cycle_at_episodes: [true]"},
     "s.yaml:25: run.battery.cycle_at_episodes[0]: expected an episode number 1..20, got True"),
    ("cycle as text", {25: "    cycle_at_episodes:\n      - 5\n      - '6'"},
     "s.yaml:27: run.battery.cycle_at_episodes[1]: expected an episode number 1..20, got '6'"),
    ("cycles repeated", {25: "    cycle_at_episodes: [5, 5]"},
     "s.yaml:25: run.battery.cycle_at_episodes: episode numbers must be increasing"),
    ("cycles decreasing", {25: "    cycle_at_episodes: [10, 5]"},
     "s.yaml:25: run.battery.cycle_at_episodes: episode numbers must be increasing"),
    # -- expect --
    ("expect not a mapping", {26: "expect: 5", 27: DROP, 28: DROP},
     "s.yaml:26: expect: expected a mapping of fields (converged_within, eval_path, eval_no_collisions, "
     "eeprom_stats_match, policy_preserved, step_cycles_max, power_cycles_min, no_motor_faults)"),
    ("expect unknown field", {28: "  eval_path: shortest\n  fast: true"},
     "s.yaml:29: expect.fast: unknown field (known: converged_within, eval_path, eval_no_collisions, "
     "eeprom_stats_match, policy_preserved, step_cycles_max, power_cycles_min, no_motor_faults)"),
    ("converged_within 0", {27: "  converged_within: 0"}, "s.yaml:27: expect.converged_within: 0 is outside 1..20"),
    ("converged_within past the episodes", {27: "  converged_within: 21"},
     "s.yaml:27: expect.converged_within: 21 is outside 1..20"),
    ("eval_path longest", {28: "  eval_path: longest"},
     "s.yaml:28: expect.eval_path: expected 'shortest' or 'shortest+N', got 'longest'"),
    ("eval_path a number", {28: "  eval_path: 5"}, "s.yaml:28: expect.eval_path: expected 'shortest' or 'shortest+N', got 5"),
    ("eval_path shortest+x", {28: "  eval_path: shortest+x"},
     "s.yaml:28: expect.eval_path: expected 'shortest' or 'shortest+N', got 'shortest+x'"),
    ("eval_path shortest-1", {28: "  eval_path: shortest+-1"},
     "s.yaml:28: expect.eval_path: expected 'shortest' or 'shortest+N', got 'shortest+-1'"),
    ("eval_path without the +", {28: "  eval_path: shortest2"},
     "s.yaml:28: expect.eval_path: expected 'shortest' or 'shortest+N', got 'shortest2'"),
    ("eval_no_collisions", {28: "  eval_path: shortest\n  eval_no_collisions: 1"},
     "s.yaml:29: expect.eval_no_collisions: expected true or false, got 1"),
    ("eeprom_stats_match", {28: "  eval_path: shortest\n  eeprom_stats_match: yes please"},
     "s.yaml:29: expect.eeprom_stats_match: expected true or false, got 'yes please'"),
    ("policy_preserved", {28: "  eval_path: shortest\n  policy_preserved: 0"},
     "s.yaml:29: expect.policy_preserved: expected true or false, got 0"),
    ("no_motor_faults", {28: "  eval_path: shortest\n  no_motor_faults: []"},
     "s.yaml:29: expect.no_motor_faults: expected true or false, got []"),
    ("step_cycles_max as a word", {28: "  eval_path: shortest\n  step_cycles_max: fast"},
     "s.yaml:29: expect.step_cycles_max: expected a cycle count or 'budget', got 'fast'"),
    ("step_cycles_max 0", {28: "  eval_path: shortest\n  step_cycles_max: 0"},
     "s.yaml:29: expect.step_cycles_max: 0 is outside 1..65535"),
    ("step_cycles_max past 16 bits", {28: "  eval_path: shortest\n  step_cycles_max: 65536"},
     "s.yaml:29: expect.step_cycles_max: 65536 is outside 1..65535"),
    ("step_cycles_max a float", {28: "  eval_path: shortest\n  step_cycles_max: 2.5"},
     "s.yaml:29: expect.step_cycles_max: expected an integer, got 2.5"),
    ("power_cycles_min negative", {28: "  eval_path: shortest\n  power_cycles_min: -1"},
     "s.yaml:29: expect.power_cycles_min: -1 is outside 0..10000"),
    ("power_cycles_min 10001", {28: "  eval_path: shortest\n  power_cycles_min: 10001"},
     "s.yaml:29: expect.power_cycles_min: 10001 is outside 0..10000"),
]


@pytest.mark.parametrize("what,changes,message", BAD, ids=[b[0] for b in BAD])
def test_a_bad_field_gives_one_line_naming_its_place(what, changes, message):
    text = "- a\n- b\n" if changes is None else edit(changes)
    assert error_of(text) == message


# ---- the file as a whole ----

def test_an_empty_file_and_one_of_comments_only():
    assert error_of("") == "s.yaml:1: (file): the scenario is empty"
    assert error_of("# nothing\n\n") == "s.yaml:1: (file): the scenario is empty"
    assert error_of("just text\n") == ("s.yaml:1: (file): expected a mapping of fields "
                                        "(name, description, world, robot, learning, run, expect)")


def test_yaml_syntax_errors_give_the_line_of_the_problem():
    assert error_of(edit({13: "  gamma: [0.9"})) == "s.yaml:14: (file): YAML syntax: expected ',' or ']', but got ':'"
    assert error_of(edit({20: "  episodes: 20\n\tstep_limit: 3"})) == (
        "s.yaml:21: (file): YAML syntax: found character '\\t' that cannot start any token")
    # problems without a context
    assert error_of(edit({13: "  gamma: 0.9: 1"})) == "s.yaml:13: (file): YAML syntax: mapping values are not allowed here"
    assert error_of(edit({12: "  alpha: *a"})) == "s.yaml:12: (file): YAML syntax: found undefined alias 'a'"
    # two documents: the problem is where the second one starts (its '---', line 2), not the first one's start
    assert error_of("a: 1\n---\nb: 2\n") == "s.yaml:2: (file): YAML syntax: but found another document"


def test_a_control_character_is_a_yaml_error_on_line_one():
    assert error_of(edit({2: "description: a\x07bell"})) == (
        "s.yaml:1: (file): YAML error: unacceptable character #x0007: special characters are not allowed")


def test_the_size_bound_counts_bytes():
    pad = 256 * 1024 - len(BASE.encode()) - len("# \n")
    assert parse(BASE + "# " + "x" * pad + "\n").name == "tiny"         # 262144 bytes: taken
    too_big = BASE + "# " + "x" * (pad + 1) + "\n"
    assert error_of(too_big) == "s.yaml:1: (file): the scenario is larger than 262144 bytes"
    # fewer characters than the bound, more bytes (two per é)
    wide = BASE + "# " + "é" * (pad // 2 + 1) + "\n"
    assert len(wide) <= 256 * 1024 < len(wide.encode())
    assert error_of(wide) == "s.yaml:1: (file): the scenario is larger than 262144 bytes"


def test_nesting_counts_the_depth_not_the_collections_before():
    """A collection that ended no longer counts: [[], <31 nested>] is 33 levels with the document's mapping
    and the description's list; [[], <30 nested>] is 32."""
    assert parse(edit({2: "description:\n  [[], " + "[" * 30 + "]" * 30 + "]"})).name == "tiny"
    assert error_of(edit({2: "description:\n  [[], " + "[" * 31 + "]" * 31 + "]"})) == (
        "s.yaml:3: (file): collections nested deeper than 32 levels")
    many = "description: [" + ", ".join(["[[]]"] * 40) + "]"     # 40 siblings, each 2 deep: 4 levels in all
    assert parse(edit({2: many})).name == "tiny"


def test_nesting_is_bounded_at_32_levels():
    deep = {2: "description:\n  " + "[" * 31 + "]" * 31}     # 32 collections with the document's mapping
    assert parse(edit(deep)).description.startswith("[[[")
    deeper = {2: "description:\n  " + "[" * 32 + "]" * 32}
    assert error_of(edit(deeper)) == "s.yaml:3: (file): collections nested deeper than 32 levels"


def _values(node) -> int:
    """Values a YAML node builds, aliases expanded (keys are names, not values)."""
    if isinstance(node, yaml.MappingNode):
        return 1 + sum(_values(v) for _, v in node.value)
    if isinstance(node, yaml.SequenceNode):
        return 1 + sum(_values(v) for v in node.value)
    return 1


def test_an_alias_bomb_fails_at_the_100000th_value():
    """A list of 1000 zeros, anchored, then aliases of it: each alias builds its 1001 values again. The
    description comes last here, so the 100 001st value is one of its zeros (line 30)."""
    base = _values(yaml.compose(edit({2: DROP})))
    block = "[" + ", ".join(["0"] * 1000) + "]"
    copies = 98

    def doc(zeros: int) -> str:
        tail = ", ".join(["*a"] * copies + ["0"] * zeros)
        return edit({2: DROP, 28: f"  eval_path: shortest\ndescription:\n  - &a {block}\n  - [{tail}]"})

    # the description's list + the anchored list + the second list + copies of the anchored one + the zeros
    zeros = 100_000 - (base + 1 + 1001 + 1 + copies * 1001)
    assert 0 < zeros < 1000
    assert _values(yaml.compose(doc(zeros))) == 100_000
    assert parse(doc(zeros)).name == "tiny"
    assert error_of(doc(zeros + 1)) == (
        f"s.yaml:30: description[1][{copies + zeros}]: more than 100000 values (aliases expanded): not a scenario")


# ---- what a good input gives ----

def test_defaults():
    s = parse(edit({1: DROP, 2: DROP, 15: DROP, 16: DROP, 17: DROP, 23: DROP, 24: DROP, 25: DROP, 26: DROP,
                    27: DROP, 28: DROP}), "scenarios/my-world.yaml")
    assert s.name == "my-world" and s.description == ""
    assert (s.robot.clock_hz, s.robot.baud, s.robot.eeprom, s.robot.start) == (11_059_200, 57600, "fresh", "erased")
    assert s.robot.firmware == Path("/base/fw.ihx")
    lw = s.learning
    assert (lw.mu, lw.nu, lw.seed, lw.q_start, lw.q_range, lw.potential) == (0.0, 0.0, 1, "zero", 0.1, "chebyshev")
    assert (lw.directed, lw.mask, lw.shaped) == (None, None, None)
    r = s.run
    assert (r.eval_step_limit, r.stop_on_convergence, r.converged_after) == (6, True, 1)   # 2 x 3 moves
    assert (r.battery_capacity, r.cycle_at_episodes) == (65535, ())
    assert s.expect.names() == [] and s.expect.eval_path_within is None and not s.expect.eval_path_shortest


def test_every_field_given_is_taken():
    s = parse(edit({
        9: "  firmware: fw/robot.ihx\n  clock_hz: 11059200\n  baud: 9600\n  eeprom: ee/my.bin\n  start: keep",
        18: "  shaping: 0.25\n  directed: off\n  mask: on\n  q_start: random\n  q_range: 0.5\n  potential: manhattan",
        22: "  evaluate_every: 2\n  eval_step_limit: 9\n  stop_on_convergence: false\n  converged_after: 3",
        28: "  eval_path: shortest+2\n  eval_no_collisions: true\n  eeprom_stats_match: true\n"
            "  policy_preserved: true\n  step_cycles_max: 2000\n  power_cycles_min: 0\n  no_motor_faults: true",
    }))
    assert s.robot.firmware == Path("/base/fw/robot.ihx") and s.robot.eeprom == "/base/ee/my.bin"
    assert (s.robot.baud, s.robot.start) == (9600, "keep")
    lw = s.learning
    assert (lw.alpha, lw.gamma, lw.temperature, lw.mu, lw.nu, lw.seed, lw.shaping) == (0.5, 0.9, 0.125, 0.25, 0.5, 7,
                                                                                      0.25)
    assert (lw.directed, lw.mask, lw.q_start, lw.q_range, lw.potential) == (False, True, "random", 0.5, "manhattan")
    r = s.run
    assert (r.episodes, r.step_limit, r.evaluate_every, r.eval_step_limit, r.stop_on_convergence,
            r.converged_after, r.battery_capacity, r.cycle_at_episodes) == (20, 30, 2, 9, False, 3, 200, (5, 10))
    e = s.expect
    assert (e.converged_within, e.eval_path_shortest, e.eval_path_within, e.step_cycles_max,
            e.power_cycles_min) == (20, False, 2, 2000, 0)
    assert e.names() == ["converged_within", "eval_path_within", "eval_no_collisions", "eeprom_stats_match",
                         "policy_preserved", "step_cycles_max", "power_cycles_min", "no_motor_faults"]


@pytest.mark.parametrize("value,within", [("shortest+0", 0), ("shortest+12", 12)])
def test_eval_path_with_a_margin(value, within):
    e = parse(edit({28: f"  eval_path: {value}"})).expect
    assert e.eval_path_within == within and not e.eval_path_shortest and "eval_path_within" in e.names()


def test_the_limits_themselves_are_taken():
    s = parse(edit({
        4: "  size: [16, 16]", 6: "  goal: [15, 15]", 13: "  gamma: 0", 17: "  seed: 65535",
        20: "  episodes: 100000", 21: "  step_limit: 65535", 22: "  evaluate_every: 100000",
        24: "    capacity: 20\n    cycle_at_episodes: [1, 100000]", 25: DROP,
        27: "  converged_within: 100000",
    }))
    assert (s.world.width, s.world.height, s.learning.seed, s.learning.gamma) == (16, 16, 65535, 0.0)
    assert (s.run.episodes, s.run.step_limit, s.run.evaluate_every, s.run.battery_capacity) == (100000, 65535,
                                                                                                  100000, 20)
    assert s.run.cycle_at_episodes == (1, 100000) and s.expect.converged_within == 100000
    s = parse(edit({4: "  size: [1, 3]", 5: "  start: [2, 0]", 6: "  goal: [0, 0]", 7: DROP,
                    22: "  evaluate_every: 1\n  converged_after: 1000", 25: "    cycle_at_episodes: [20]"}))
    assert (s.world.width, s.run.evaluate_every, s.run.converged_after, s.run.cycle_at_episodes) == (1, 1, 1000, (20,))


def test_the_map_form():
    s = parse(edit({4: MAP.rstrip("\n"), 5: DROP, 6: DROP, 7: DROP}))
    assert (s.world.width, s.world.height, s.world.start, s.world.goal, s.world.obstacles) == (4, 3, (2, 0), (0, 3),
                                                                                              ((1, 1),))
    s = parse(edit({4: MAP.replace("S", ".").replace("G", ".").rstrip("\n"), 5: "  start: [2, 1]",
                    6: "  goal: [0, 2]", 7: DROP}))
    assert (s.world.start, s.world.goal) == ((2, 1), (0, 2))


def test_moving_obstacles():
    s = parse(edit({7: "  obstacles: [[1, 1]]\n  moving:\n    - path: [[2, 2], [1, 2]]\n"
                       "    - path: [[1, 3]]\n      period_steps: 1000\n      mode: bounce"}))
    a, b = s.world.moving
    assert (a.path, a.period_steps, a.mode) == (((2, 2), (1, 2)), 1, "loop")
    assert (b.path, b.period_steps, b.mode) == (((1, 3),), 1000, "bounce")


def test_the_config_sent_to_the_robot():
    """CONFIG (docs/protocol.md): the goal as row * width + col, the seed as given or overridden."""
    s = parse(edit({6: "  goal: [1, 3]", 11: "  methods: [simplified, improved]",
                    18: "  shaping: 0.25\n  simplified: {temperature: 0.5, seed: 9}"}))
    c = s.config("improved")
    assert (c.width, c.height, c.goal, c.seed, c.temperature, c.alpha) == (4, 3, 7, 7, 0.125, 0.5)
    assert (c.gamma, c.mu, c.nu, c.shaping, c.q_range) == (0.9, 0.25, 0.5, 0.25, 0.1)
    c = s.config("simplified", seed=123)
    assert (c.features, c.seed, c.temperature, c.goal) == (P.METHOD_SIMPLIFIED, 123, 0.5, 7)
    assert s.config("simplified").seed == 9
    assert s.learning.for_method("simplified").methods == ("simplified",)
    assert s.learning.for_method("simplified").per_method == {}
    assert s.learning.methods == ("simplified", "improved") and s.learning.temperature == 0.125


def test_shaping_off_in_the_methods_own_block_needs_no_scale():
    s = parse(edit({11: "  methods: [simplified, improved]", 18: "  improved: {shaping: off}"}))
    assert s.config("improved").features == P.FEATURE_DIRECTED | P.FEATURE_MASK
    assert s.learning.for_method("improved").shaping == 0.0 and s.learning.shaping == 0.0
    s = parse(edit({18: "  shaping: off"}))
    assert s.learning.shaped is False and s.learning.shaping == 0.0


def test_the_marks_give_each_fields_line():
    s = parse(BASE)
    assert s.marks["world.start"] == 5 and s.marks["learning.alpha"] == 12 and s.marks["run.battery.capacity"] == 24
    assert s.marks["world.obstacles[0]"] == 7 and s.marks[""] == 1


def test_a_name_from_the_file_name_is_checked_too():
    assert error_of(edit({1: DROP}), "scenarios/.yaml") == "scenarios/.yaml:1: name: '.yaml' cannot name a log file"


# ---- files ----

def test_files(tmp_path):
    (tmp_path / "sub").mkdir()
    good = tmp_path / "sub" / "w.yaml"
    good.write_text(edit({1: DROP}))
    s = load_scenario(good)
    assert s.name == "w" and s.robot.firmware == tmp_path / "sub" / "fw.ihx" and s.path == good
    assert s.text == edit({1: DROP})
    with pytest.raises(ScenarioError) as e:
        load_scenario(tmp_path / "nope.yaml")
    assert str(e.value) == f"{tmp_path / 'nope.yaml'}:1: (file): no such scenario file"
    with pytest.raises(ScenarioError) as e:
        load_scenario(tmp_path / "sub")
    assert str(e.value) == f"{tmp_path / 'sub'}:1: (file): is a directory, not a scenario file"
    binary = tmp_path / "b.yaml"
    binary.write_bytes(b"\xffname: x\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(binary)
    assert str(e.value) == (f"{binary}:1: (file): cannot read: 'utf-8' codec can't decode byte 0xff in position 0: "
                            "invalid start byte")
    bad = tmp_path / "bad.yaml"
    bad.write_text(edit({12: "  alpha: 2"}))
    with pytest.raises(ScenarioError) as e:
        load_scenario(bad)
    assert str(e.value) == f"{bad}:12: learning.alpha: 2 is outside 0..0.996094, the range of {Q08}"


def test_an_error_at_a_place_without_a_line_takes_its_nearest_fields():
    """The dotted path of a field the file does not have (a default, a value inside a value) is placed at the
    line of the nearest field above it that the file has: the same rule for the scenario and the sweep."""
    from rig.world.scenario import _Doc

    doc = _Doc("s.yaml", BASE)
    assert doc.line("world.obstacles[0][5]") == 7 and doc.line("world.obstacles[3]") == 7
    assert doc.line("run.battery.volts") == 23 and doc.line("run.battery.cycle_at_episodes[1]") == 25
    assert doc.line("learning.simplified.alpha") == 10 and doc.line("world.moving[2].path") == 3
    assert doc.line("robot") == 8 and doc.line("nothing.at.all") == 1 and doc.line("") == 1
    assert str(doc.error("run.battery.volts", "x")) == "s.yaml:23: run.battery.volts: x"
    assert str(doc.error("", "x")) == "s.yaml:1: (file): x"
    assert doc.line("robotic") == 1 and doc.line("run.battery.capacityx") == 23    # a name is not its prefix's
    items = _Doc("s.yaml", edit({7: "  obstacles:\n    - [1, 1]\n    - [0, 2]"}))
    assert items.line("world.obstacles[1][5]") == 9 and items.line("world.obstacles[1]") == 9


def test_the_scenarios_digest_is_that_of_its_bytes(tmp_path):
    import hashlib

    f = tmp_path / "d.yaml"
    f.write_text(edit({2: "description: déjà vu"}), encoding="utf-8")
    assert load_scenario(f).sha256 == hashlib.sha256(f.read_bytes()).hexdigest()


def test_a_name_is_any_file_name_without_a_separator_or_a_leading_dot():
    for name in ("X-ray", "tiny.v2", "a b", "XX"):
        assert parse(edit({1: f"name: {name}"})).name == name


def test_text_without_a_file_name_is_named_scenario():
    with pytest.raises(ScenarioError) as e:
        parse_scenario(edit({12: "  alpha: 2"}))
    assert str(e.value) == f"<scenario>:12: learning.alpha: 2 is outside 0..0.996094, the range of {Q08}"
    assert parse_scenario(edit({1: DROP})).name == "<scenario>"
