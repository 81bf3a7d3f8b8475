"""Scenario files (YAML, docs/scenarios.md): parsing and validation with errors naming file, line and field.

A scenario says what world the robot lives in, which firmware runs it, how it learns, how the run is driven
(episodes, evaluations, battery cycles) and what must hold at the end (expectations).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from rig.board import protocol as P
from rig.board.mcu import CLOCK_HZ, STEP_BUDGET_CYCLES
from rig.board.settings import SUPPORTED_BAUDS, baud_problem, clock_problem, fixed_problem, grid_problem  # noqa: F401 - SUPPORTED_BAUDS re-exported
from rig.errors import UsageError
from rig.world.grid import Cell, MovingObstacle, World, WorldError, parse_ascii_map

DEFAULT_EVAL_STEP_FACTOR = 2  # an evaluation may take this many times the shortest path before it fails
# A battery must at least carry the robot a few moves past its reserve (rig.world.grid.BATTERY_RESERVE).
MIN_BATTERY_CAPACITY = 20


class ScenarioError(UsageError, ValueError):
    """A malformed scenario: ``str(e)`` is one line, ``FILE:LINE: FIELD: problem``."""


@dataclass(frozen=True)
class WorldSpec:
    width: int
    height: int
    start: Cell
    goal: Cell
    obstacles: tuple[Cell, ...]
    moving: tuple[MovingObstacle, ...]

    def make(self) -> World:
        return World(self.width, self.height, self.start, self.goal, frozenset(self.obstacles), self.moving)


@dataclass(frozen=True)
class RobotSpec:
    firmware: Path
    clock_hz: int
    baud: int
    eeprom: str  # "fresh" (an erased EEPROM file next to the log) or a file path to use and keep
    # the board's policy slots when the run starts: START_ERASED (both slots erased before LOAD, wherever the
    # EEPROM comes from: a served or real board, a kept file) or START_KEEP (LOAD takes what the EEPROM holds)
    start: str = "erased"


@dataclass(frozen=True)
class LearningSpec:
    methods: tuple[str, ...]  # one method, or several for a comparison run
    alpha: float
    gamma: float
    temperature: float
    mu: float
    nu: float
    seed: int
    shaping: float
    # learning.<method>: {field: value} overrides for that method (e.g. a higher T for simplified)
    per_method: dict[str, dict[str, float]] = field(default_factory=dict)
    # switches of the improved method's parts (None: the method's preset, rig.board.protocol.METHOD_NAMES)
    directed: bool | None = None  # `directed: on|off`: equation 2's bonus
    shaped: bool | None = None  # `shaping: off`: the sparse-reward shaping
    mask: bool | None = None  # `mask: on|off`: the sparse state matrix (blocked actions)
    q_start: str = "zero"  # `q_start: zero|random`: the Q table's start
    q_range: float = 0.1  # `q_range`: half-width of the random start
    potential: str = "chebyshev"  # `potential: chebyshev|manhattan`: the shaping potential's distance

    def features(self, method: str) -> int:
        """The CONFIG feature bits this method runs with: its preset, then the switches given."""
        lw = self.for_method(method)
        bits = P.METHOD_NAMES[method]
        for flag, switch in ((P.FEATURE_DIRECTED, lw.directed), (P.FEATURE_SHAPING, lw.shaped),
                             (P.FEATURE_MASK, lw.mask)):
            if switch is not None:
                bits = bits | flag if switch else bits & ~flag
        if bits & P.FEATURE_SHAPING:  # the potential's bit only where there is a potential
            bits |= P.POTENTIALS[lw.potential]
        return bits | (P.FEATURE_RANDOM_Q if lw.q_start == "random" else 0)

    def for_method(self, method: str) -> LearningSpec:
        """The parameters this method runs with (its overrides applied)."""
        return dataclasses.replace(self, methods=(method,), per_method={}, **self.per_method.get(method, {}))


@dataclass(frozen=True)
class RunSpec:
    episodes: int  # learning episodes at most
    step_limit: int  # moves per learning episode before EPISODE_END
    evaluate_every: int  # a greedy evaluation after every K learning episodes
    eval_step_limit: int  # moves an evaluation may take before it counts as failed
    stop_on_convergence: bool
    converged_after: int  # consecutive optimal evaluations that make convergence
    battery_capacity: int  # energy of a full battery
    cycle_at_episodes: tuple[int, ...]  # extra power cycles after these learning episodes


@dataclass(frozen=True)
class ExpectSpec:
    converged_within: int | None = None  # episodes
    eval_path_shortest: bool = False
    eval_path_within: int | None = None  # moves longer than the shortest path allowed (moving obstacles)
    eval_no_collisions: bool = False
    eeprom_stats_match: bool = False
    policy_preserved: bool = False
    step_cycles_max: int | None = None
    power_cycles_min: int | None = None
    no_motor_faults: bool = False

    def names(self) -> list[str]:
        return [k for k, v in self.__dict__.items() if v is not None and v is not False]


@dataclass(frozen=True)
class Scenario:
    name: str
    path: Path
    text: str
    description: str
    world: WorldSpec
    robot: RobotSpec
    learning: LearningSpec
    run: RunSpec
    expect: ExpectSpec
    marks: dict[str, int] = field(default_factory=dict, repr=False, compare=False)

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()

    def config(self, method: str, seed: int | None = None) -> P.Config:
        lw = self.learning.for_method(method)
        w = self.world
        return P.Config(self.learning.features(method), lw.alpha, lw.gamma, lw.temperature, lw.mu, lw.nu,
                        lw.seed if seed is None else seed, w.width, w.height, w.goal[0] * w.width + w.goal[1],
                        lw.shaping, lw.q_range)


# ---- YAML with line numbers ------------------------------------------------------------------------------

# Bounds on a scenario document, so a hostile file fails in milliseconds with one line: its size, the
# nesting of its collections (PyYAML composes recursively) and the values built from it counting every
# alias expansion (an alias bomb: nine levels of `&a [*b, *b, ...]` is 10^9 values from a few lines).
MAX_DOCUMENT_BYTES = 256 * 1024
MAX_NESTING = 32
MAX_VALUES = 100_000


def _check_shape(filename: str, text: str) -> None:
    """Size and nesting, from PyYAML's event stream (iterative: no recursion however deep the file)."""
    if len(text.encode()) > MAX_DOCUMENT_BYTES:
        raise ScenarioError(f"{filename}:1: (file): the scenario is larger than {MAX_DOCUMENT_BYTES} bytes")
    depth = 0
    try:
        for event in yaml.parse(text, Loader=yaml.SafeLoader):
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_NESTING:
                    raise ScenarioError(f"{filename}:{event.start_mark.line + 1}: (file): collections nested "
                                        f"deeper than {MAX_NESTING} levels")
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
    except yaml.YAMLError:
        return  # the composer below reports syntax errors with their line


class _Doc:
    """Plain values from a YAML document plus the line of every field (dotted path -> 1-based line)."""

    def __init__(self, filename: str, text: str):
        self.filename = filename
        self.marks: dict[str, int] = {}
        self._values = 0
        _check_shape(filename, text)
        loader = None
        try:
            loader = yaml.SafeLoader(text)   # its reader refuses control characters here (a ReaderError)
            node = loader.get_single_node()
            if node is None:
                raise ScenarioError(f"{filename}:1: (file): the scenario is empty")
            self.root = self._build(loader, node, "")
        except yaml.MarkedYAMLError as e:
            mark = e.problem_mark or e.context_mark
            line = mark.line + 1 if mark else 1
            problem = (e.problem or e.context or "YAML error").strip()
            raise ScenarioError(f"{filename}:{line}: (file): YAML syntax: {problem}") from None
        except yaml.YAMLError as e:
            raise ScenarioError(f"{filename}:1: (file): YAML error: {str(e).splitlines()[0]}") from None
        finally:
            if loader is not None:
                loader.dispose()

    def _build(self, loader: yaml.SafeLoader, node: yaml.Node, path: str) -> Any:
        self._values += 1
        if self._values > MAX_VALUES:
            raise ScenarioError(f"{self.filename}:{node.start_mark.line + 1}: {path}: more than "   # never the root
                                f"{MAX_VALUES} values (aliases expanded): not a scenario")
        self.marks[path] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            out: dict[str, Any] = {}
            for knode, vnode in node.value:
                key = loader.construct_object(knode, deep=True)
                kpath = f"{path}.{key}" if path else str(key)
                if not isinstance(key, str):
                    raise ScenarioError(f"{self.filename}:{knode.start_mark.line + 1}: {kpath}: keys must be names")
                if key in out:
                    raise ScenarioError(f"{self.filename}:{knode.start_mark.line + 1}: {kpath}: duplicate field")
                out[key] = self._build(loader, vnode, kpath)
                self.marks[kpath] = knode.start_mark.line + 1  # the key's line, not its value's
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self._build(loader, v, f"{path}[{i}]") for i, v in enumerate(node.value)]
        return loader.construct_object(node)   # a scalar

    def line(self, path: str) -> int:
        """The line of the field at `path`, else of the nearest one above it the file has (1: none)."""
        while path:
            if path in self.marks:
                return self.marks[path]
            path = path[:max(path.rfind("."), path.rfind("["), 0)]   # up one level: `a.b[2]` -> `a.b` -> `a`
        return 1

    def error(self, path: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.filename}:{self.line(path)}: {path or '(file)'}: {problem}")


class _Section:
    """Typed access to one mapping of the document; unknown fields are errors."""

    def __init__(self, doc: _Doc, value: Any, path: str, known: tuple[str, ...], required: bool = True):
        self.doc, self.path = doc, path
        if value is None and not required:
            value = {}
        if not isinstance(value, dict):
            raise doc.error(path, f"expected a mapping of fields ({', '.join(known)})")
        for k in value:
            if k not in known:
                raise doc.error(self.sub(k), f"unknown field (known: {', '.join(known)})")
        self.value = value

    def sub(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.value

    def raw(self, key: str, default: Any = ..., ) -> Any:
        if key not in self.value:
            if default is ...:
                raise self.doc.error(self.path, f"missing field '{key}'")
            return default
        return self.value[key]

    def int(self, key: str, default: Any = ..., lo: int | None = None, hi: int | None = None) -> int:
        """An integer field, in lo..hi when given (the bounds come as a pair)."""
        v = self.raw(key, default)
        if v is None and default is None:
            return None  # type: ignore[return-value]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.doc.error(self.sub(key), f"expected an integer, got {v!r}")
        if lo is not None and not lo <= v <= hi:
            raise self.doc.error(self.sub(key), f"{v} is outside {lo}..{hi}")
        return v

    def num(self, key: str, default: Any = ..., lo: float | None = None, hi: float | None = None) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.doc.error(self.sub(key), f"expected a number, got {v!r}")
        if not math.isfinite(v):
            raise self.doc.error(self.sub(key), f"expected a finite number, got {v!r}")
        if lo is not None and not lo <= v <= hi:   # the bounds come as a pair
            raise self.doc.error(self.sub(key), f"{v} is outside [{lo}, {hi}]")
        return float(v)

    def fixed(self, key: str, fmt: P.FixedFormat, default: Any = ..., min_raw: int = 0) -> float:
        """A CONFIG field the robot holds in fixed point: the value must be one the format represents
        (after rounding to its nearest step), at least min_raw steps, and not vanish (a non-zero value
        that becomes 0 on the robot)."""
        v = self.num(key, default)
        problem = fixed_problem(v, fmt, min_raw)  # the rule `rig send CONFIG` applies too (rig/board/settings.py)
        if problem:
            raise self.doc.error(self.sub(key), problem)
        return float(v)

    def bool(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.doc.error(self.sub(key), f"expected true or false, got {v!r}")
        return v

    def str(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.doc.error(self.sub(key), f"expected text, got {v!r}")
        if choices and v not in choices:
            raise self.doc.error(self.sub(key), f"{v!r} is not one of {', '.join(choices)}")
        return v

    def section(self, key: str, known: tuple[str, ...], required: bool = True) -> _Section:
        return _Section(self.doc, self.raw(key, ... if required else None), self.sub(key), known, required)


def _grid_cell(doc: _Doc, v: Any, path: str, width: int, height: int) -> Cell:
    """A [row, col] of the scenario file as a cell of the grid (an error naming its place otherwise)."""
    if (not isinstance(v, list) or len(v) != 2 or any(isinstance(x, bool) or not isinstance(x, int) for x in v)):
        raise doc.error(path, f"expected [row, col], got {v!r}")
    r, c = v
    if not (0 <= r < height and 0 <= c < width):
        raise doc.error(path, f"[{r}, {c}] is outside the {width}x{height} grid (row 0..{height - 1}, col 0..{width - 1})")
    return (r, c)


# ---- the schema ------------------------------------------------------------------------------------------

TOP = ("name", "description", "world", "robot", "learning", "run", "expect")
WORLD = ("size", "start", "goal", "obstacles", "map", "moving")
MOVING = ("path", "period_steps", "mode")
ROBOT = ("firmware", "clock_hz", "baud", "eeprom", "start")
START_ERASED, START_KEEP = "erased", "keep"  # robot.start
LEARNING_PARAMS = ("alpha", "gamma", "temperature", "mu", "nu", "seed", "shaping", "directed", "mask", "q_start",
                   "q_range", "potential")
LEARNING = ("method", "methods", *LEARNING_PARAMS, *P.METHOD_NAMES)
RUN = ("episodes", "step_limit", "evaluate_every", "eval_step_limit", "stop_on_convergence", "converged_after",
       "battery")
BATTERY = ("capacity", "cycle_at_episodes")
EXPECT = ("converged_within", "eval_path", "eval_no_collisions", "eeprom_stats_match", "policy_preserved",
          "step_cycles_max", "power_cycles_min", "no_motor_faults")


def _world(doc: _Doc, s: _Section) -> WorldSpec:
    start = goal = None
    obstacles: list[Cell]   # from the map or the obstacles field
    if s.has("map"):
        if s.has("size") or s.has("obstacles"):
            raise doc.error(s.sub("map"), "give either map or size + obstacles, not both")
        text = s.str("map")
        try:
            width, height, start, goal, obstacles = parse_ascii_map(text)
        except WorldError as e:
            raise doc.error(s.sub("map"), str(e)) from None
        if grid_problem(width, height):
            raise doc.error(s.sub("map"), grid_problem(width, height))
    else:
        size = s.raw("size")
        if (not isinstance(size, list) or len(size) != 2
                or any(isinstance(x, bool) or not isinstance(x, int) for x in size)):
            raise doc.error(s.sub("size"), f"expected [width, height], got {size!r}")
        width, height = size
        if grid_problem(width, height):
            raise doc.error(s.sub("size"), grid_problem(width, height))
        obs = s.raw("obstacles", [])
        if not isinstance(obs, list):
            raise doc.error(s.sub("obstacles"), "expected a list of [row, col]")
        obstacles = [_grid_cell(doc, o, f"{s.sub('obstacles')}[{i}]", width, height) for i, o in enumerate(obs)]
    if s.has("start") or start is None:
        if start is not None:
            raise doc.error(s.sub("start"), "the map already has a start 'S'")
        start = _grid_cell(doc, s.raw("start"), s.sub("start"), width, height)
    if s.has("goal") or goal is None:
        if goal is not None:
            raise doc.error(s.sub("goal"), "the map already has a goal 'G'")
        goal = _grid_cell(doc, s.raw("goal"), s.sub("goal"), width, height)
    for i, o in enumerate(obstacles):
        if o in (start, goal):
            raise doc.error(f"{s.sub('obstacles')}[{i}]" if s.has("obstacles") else s.sub("map"),
                            f"obstacle {list(o)} is on the {'start' if o == start else 'goal'}")
    moving = []
    mv = s.raw("moving", [])
    if not isinstance(mv, list):
        raise doc.error(s.sub("moving"), "expected a list of moving obstacles")
    for i, m in enumerate(mv):
        mpath = f"{s.sub('moving')}[{i}]"
        ms = _Section(doc, m, mpath, MOVING)
        cells = ms.raw("path")
        if not isinstance(cells, list) or not cells:
            raise doc.error(ms.sub("path"), "expected a non-empty list of [row, col]")
        path = tuple(_grid_cell(doc, c, f"{ms.sub('path')}[{j}]", width, height) for j, c in enumerate(cells))
        moving.append(MovingObstacle(path, ms.int("period_steps", 1, lo=1, hi=1000),
                                     ms.str("mode", "loop", choices=("loop", "bounce"))))
    spec = WorldSpec(width, height, start, goal, tuple(obstacles), tuple(moving))
    try:
        world = spec.make()
    except WorldError as e:
        raise doc.error(s.path, str(e)) from None
    if world.shortest_path_length() is None:
        raise doc.error(s.path, f"the goal {list(goal)} cannot be reached from the start {list(start)}")
    return spec


def method_list(doc: _Doc, path: str, ms: Any) -> tuple[str, ...]:
    """A list of distinct learning methods (a scenario's learning.methods, a sweep's methods)."""
    names = tuple(P.METHOD_NAMES)
    if not isinstance(ms, list) or not ms or len(set(map(str, ms))) != len(ms):
        raise doc.error(path, f"expected a list of distinct methods from {', '.join(names)}")
    for i, m in enumerate(ms):
        if m not in names:
            raise doc.error(f"{path}[{i}]", f"{m!r} is not one of {', '.join(names)}")
    return tuple(ms)


def _learning(doc: _Doc, s: _Section) -> LearningSpec:
    if s.has("method") and s.has("methods"):
        raise doc.error(s.sub("methods"), "give either method or methods")
    names = tuple(P.METHOD_NAMES)
    methods = method_list(doc, s.sub("methods"), s.raw("methods")) if s.has("methods") else \
        (s.str("method", choices=names),)
    def shaping_off_in_own_block(m: str) -> bool:
        block = s.raw(m, None)
        return isinstance(block, dict) and block.get("shaping") is False

    # the improved method needs a shaping scale unless its own block switches shaping off
    base = _learning_params(s, tuple(m for m in methods if not shaping_off_in_own_block(m)), required=True)
    per_method = {}
    for m in names:
        if s.has(m):
            if m not in methods:
                raise doc.error(s.sub(m), f"overrides for {m}, which this scenario does not run")
            sub = s.section(m, LEARNING_PARAMS)
            per_method[m] = _learning_params(sub, (m,), required=False)
    return LearningSpec(methods=methods, per_method=per_method, **base)


def _learning_params(s: _Section, methods: tuple[str, ...], required: bool) -> dict:
    """The numeric learning fields present in s (all of them, with defaults, when required). Each range is
    what the robot's fixed point holds (docs/protocol.md, CONFIG payload): alpha, temperature and (for the
    improved method) shaping must stay above zero after rounding."""
    improved = "improved" in methods
    specs = {
        "alpha": lambda: s.fixed("alpha", P.Q0_8, min_raw=1),
        "gamma": lambda: s.fixed("gamma", P.Q0_8),
        "temperature": lambda: s.fixed("temperature", P.Q8_8, min_raw=1),
        "mu": lambda: s.fixed("mu", P.Q8_8, 0.0),
        "nu": lambda: s.fixed("nu", P.Q0_8, 0.0),
        "seed": lambda: s.int("seed", 1, lo=0, hi=P.SEED_MAX),
        "shaping": lambda: s.fixed("shaping", P.Q0_8, 0.0 if not improved else ..., min_raw=1 if improved else 0),
        "directed": lambda: s.bool("directed"),
        "mask": lambda: s.bool("mask"),
        "q_start": lambda: s.str("q_start", "zero", choices=("zero", "random")),
        "q_range": lambda: s.fixed("q_range", P.Q0_8, 0.1, min_raw=1),
        "potential": lambda: s.str("potential", "chebyshev", choices=tuple(P.POTENTIALS)),
    }
    out = {}
    if s.raw("shaping", None) is False:  # `shaping: off`: the switch, and no scale needed
        out["shaped"], out["shaping"] = False, 0.0
    elif s.raw("shaping", None) is True:
        raise s.doc.error(s.sub("shaping"), "expected off or the shaping scale, a number in (0, 1)")
    switches = ("directed", "mask")
    for k, f in specs.items():
        if k not in out and (s.has(k) or (required and k not in switches)):
            out[k] = f()
    return out


def _run(doc: _Doc, s: _Section, world: WorldSpec) -> RunSpec:
    shortest = world.make().shortest_path_length()   # not None: _world refused an unreachable goal
    b = s.section("battery", BATTERY, required=False)
    cycles = b.raw("cycle_at_episodes", [])
    episodes = s.int("episodes", lo=1, hi=100_000)
    if not isinstance(cycles, list):
        raise doc.error(b.sub("cycle_at_episodes"), "expected a list of episode numbers")
    for i, c in enumerate(cycles):
        if isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= episodes:
            raise doc.error(f"{b.sub('cycle_at_episodes')}[{i}]", f"expected an episode number 1..{episodes}, got {c!r}")
    if sorted(set(cycles)) != list(cycles):
        raise doc.error(b.sub("cycle_at_episodes"), "episode numbers must be increasing")
    return RunSpec(
        episodes=episodes,
        step_limit=s.int("step_limit", lo=1, hi=0xFFFF),
        evaluate_every=s.int("evaluate_every", lo=1, hi=episodes),
        eval_step_limit=s.int("eval_step_limit", DEFAULT_EVAL_STEP_FACTOR * shortest, lo=1, hi=0xFFFF),
        stop_on_convergence=s.bool("stop_on_convergence", True),
        converged_after=s.int("converged_after", 1, lo=1, hi=1000),
        battery_capacity=b.int("capacity", 0xFFFF, lo=MIN_BATTERY_CAPACITY, hi=0xFFFF),
        cycle_at_episodes=tuple(cycles),
    )


def _expect(doc: _Doc, s: _Section, run: RunSpec) -> ExpectSpec:
    eval_path = s.raw("eval_path", None)
    shortest = within = None
    if eval_path == "shortest":
        shortest = True
    elif eval_path is not None:
        within = -1
        if isinstance(eval_path, str) and eval_path.startswith("shortest+"):
            with suppress(ValueError):
                within = int(eval_path.removeprefix("shortest+"))
        if within < 0:
            raise doc.error(s.sub("eval_path"), f"expected 'shortest' or 'shortest+N', got {eval_path!r}")
    return ExpectSpec(
        converged_within=s.int("converged_within", None, lo=1, hi=run.episodes),
        eval_path_shortest=bool(shortest),
        eval_path_within=within,
        eval_no_collisions=s.bool("eval_no_collisions", False),
        eeprom_stats_match=s.bool("eeprom_stats_match", False),
        policy_preserved=s.bool("policy_preserved", False),
        step_cycles_max=_step_cycles_max(s),
        power_cycles_min=s.int("power_cycles_min", None, lo=0, hi=10_000),
        no_motor_faults=s.bool("no_motor_faults", False),
    )


STEP_BUDGET_WORD = "budget"  # `step_cycles_max: budget`: rig/board/mcu.py's real-time budget, written only there


def _step_cycles_max(s: Any) -> int | None:
    v = s.raw("step_cycles_max", None)
    if v == STEP_BUDGET_WORD:
        return STEP_BUDGET_CYCLES
    if isinstance(v, str):
        raise s.doc.error(s.sub("step_cycles_max"), f"expected a cycle count or {STEP_BUDGET_WORD!r}, got {v!r}")
    return s.int("step_cycles_max", None, lo=1, hi=0xFFFF)


def parse_scenario(text: str, filename: str = "<scenario>", base_dir: Path | None = None) -> Scenario:
    doc = _Doc(filename, text)
    top = _Section(doc, doc.root, "", TOP)
    name = top.str("name", Path(filename).stem)
    if not name or any(ch in name for ch in "/\\") or name.startswith("."):
        raise doc.error("name", f"{name!r} cannot name a log file")
    world = _world(doc, top.section("world", WORLD))
    r = top.section("robot", ROBOT)
    base = base_dir if base_dir is not None else Path(filename).parent
    fw = r.str("firmware")
    clock = r.int("clock_hz", CLOCK_HZ)
    if clock_problem(clock):  # the board's settings' rules (rig/board/settings.py), as a flag's or a URL's
        raise doc.error(r.sub("clock_hz"), clock_problem(clock))
    baud = r.int("baud", P.DEFAULT_BAUD)
    if baud_problem(baud):
        raise doc.error(r.sub("baud"), baud_problem(baud))
    eeprom = r.str("eeprom", "fresh")
    robot = RobotSpec((base / fw), clock, baud, eeprom if eeprom == "fresh" else str(base / eeprom),
                      r.str("start", START_ERASED, choices=(START_ERASED, START_KEEP)))
    learning = _learning(doc, top.section("learning", LEARNING))
    run = _run(doc, top.section("run", RUN), world)
    expect = _expect(doc, top.section("expect", EXPECT, required=False), run)
    return Scenario(name, Path(filename), text, str(top.raw("description", "")), world, robot, learning, run,
                    expect, doc.marks)


def read_source(p: Path, what: str, error: type[Exception] = ScenarioError) -> str:
    """The text of a scenario or sweep file (read with its bound: rig/files/inputs.py), or `error` in the
    file:line form."""
    from rig.files.inputs import InputError, read_bounded

    try:
        return read_bounded(p, f"{what} file", MAX_DOCUMENT_BYTES).decode()
    except InputError as e:
        raise error(f"{p}:1: (file): {e.problem}") from None
    except UnicodeDecodeError as e:
        raise error(f"{p}:1: (file): cannot read: {e}") from None


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    return parse_scenario(read_source(p, "scenario"), str(p))   # relative paths: from the file's directory
