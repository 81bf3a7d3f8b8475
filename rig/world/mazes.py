"""Generated mazes: seeded families of worlds no one tunes on (docs/paper-reproduction.md "Generated mazes").

A maze is a grid of at most MAX_GRID_SIDE cells per side (the firmware's limit), a start, a goal and static
obstacles, drawn from one family by a generator seeded with the sweep's seed and the maze's index, so the same
(generator, count, seed, sizes) gives the same mazes everywhere. Only ``random.Random.random`` is used (seeded
with a text): it is the one part of the random module whose sequence Python promises to keep across versions.
Every maze is checked solvable with the world's own BFS (rig.world.World.shortest_path), which gives its
shortest path; a draw that is not solvable, or whose path is shorter than MIN_SHORTEST moves, is drawn again
from the same stream (still deterministic).

Walls are straight rows or columns of cells: the robot moves one cell at a time in 8 directions, so a move
across a straight wall must land on one of its cells, and only a gap lets it through. Each maze is drawn in a
canonical frame (start south, goal north) and then turned by one of the grid's 8 symmetries.

The sweep key ``mazes: {generator, count, seed, sizes, template}`` (rig/sweep.py) turns the generated mazes
into scenarios: the template scenario with its world replaced. ``python -m rig.world.mazes`` writes them as files.
"""

from __future__ import annotations

import argparse
import os
import random
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import yaml

from rig.board.protocol import MAX_GRID_SIDE
from rig.world.grid import Cell, World

MIN_SIDE = 5  # below it there is no room for a wall with a gap between the start and the goal
MIN_SHORTEST = 4  # moves: a maze the robot solves in fewer is no test of learning
MAX_COUNT = 200
MAX_DRAWS = 200  # draws per maze before the generator gives up (none of the families needs more than a few)
SEED_LIMIT = 2**31 - 1


@dataclass(frozen=True)
class Maze:
    name: str
    family: str
    width: int
    height: int
    start: Cell
    goal: Cell
    obstacles: frozenset[Cell]
    shortest: int  # moves of the shortest path (the world's BFS)

    def world(self) -> World:
        return World(self.width, self.height, self.start, self.goal, self.obstacles)

    def ascii_map(self) -> str:
        """The scenario's `world.map` (rig.world.parse_ascii_map reads it back)."""
        def ch(cell: Cell) -> str:
            return "S" if cell == self.start else "G" if cell == self.goal else "#" if cell in self.obstacles else "."
        return "\n".join("".join(ch((r, c)) for c in range(self.width)) for r in range(self.height)) + "\n"


class _Draw:
    """Integers and choices from random.Random.random only (see the module docstring)."""

    def __init__(self, key: str):
        self._rng = random.Random(key)

    def int(self, lo: int, hi: int) -> int:
        """Uniform in lo..hi, both included."""
        return lo + min(hi - lo, int(self._rng.random() * (hi - lo + 1)))

    def pick(self, items):
        return items[self.int(0, len(items) - 1)]

    def chance(self, p: float) -> bool:
        return self._rng.random() < p


# ---- the families, each in the canonical frame: width W (columns), height H (rows), start in the south ------
# Each returns (start, goal, obstacles); the caller checks solvability and turns the maze.

Layout = tuple[Cell, Cell, set[Cell]]


def _scatter(d: _Draw, w: int, h: int, keep: set[Cell], density: float) -> set[Cell]:
    """Single cells and short bars scattered over the grid, off the cells in keep."""
    obs: set[Cell] = set()
    for _ in range(int(density * w * h)):
        r, c = d.int(0, h - 1), d.int(0, w - 1)
        horizontal = d.chance(0.5)
        for k in range(d.int(1, 2)):
            cell = (r, c + k) if horizontal else (r + k, c)
            if 0 <= cell[0] < h and 0 <= cell[1] < w and cell not in keep:
                obs.add(cell)
    return obs


def _straight(d: _Draw, w: int, h: int) -> Layout:
    """The goal straight ahead of the start (same column), obstacles scattered, some on the line."""
    c = d.int(0, w - 1)
    start, goal = (h - 1, c), (d.int(0, 1), c)
    return start, goal, _scatter(d, w, h, {start, goal}, 0.10)


def _diagonal(d: _Draw, w: int, h: int) -> Layout:
    """The goal on the start's diagonal, as far as the grid allows, obstacles scattered."""
    k = min(w, h) - 1 - d.int(0, 1)
    start = (h - 1, 0)
    goal = (h - 1 - k, k)
    return start, goal, _scatter(d, w, h, {start, goal}, 0.10)


def _row_wall(w: int, r: int, gaps: set[int]) -> set[Cell]:
    return {(r, c) for c in range(w) if c not in gaps}


def _wall_gaps(d: _Draw, w: int, h: int) -> Layout:
    """One or two walls across the grid, each with one or two gaps anywhere along it."""
    start, goal = (h - 1, d.int(0, w - 1)), (0, d.int(0, w - 1))
    walls = 1 if h < 7 else d.int(1, 2)
    rows = [h // 2] if walls == 1 else [h // 3, (2 * h) // 3]
    obs: set[Cell] = set()
    for r in rows:
        obs |= _row_wall(w, r, {d.int(0, w - 1) for _ in range(d.int(1, 2))})
    return start, goal, obs


def _transposed(family: Callable[[_Draw, int, int], Layout], d: _Draw, w: int, h: int) -> Layout:
    """family drawn on the h x w grid, its cells mirrored back onto the w x h one."""
    start, goal, obs = family(d, h, w)
    return (start[1], start[0]), (goal[1], goal[0]), {(c, r) for r, c in obs}


def _detour(d: _Draw, w: int, h: int) -> Layout:
    """Start and goal near one side, a wall across the line between them whose only gap is at the far side:
    the shortest path leaves the start-goal line (distance-to-goal shaping pulls the robot into the wall).
    The line runs along the shorter side: a diagonal move gains a column per row, so on a grid much taller
    than wide a far gap would cost no detour at all."""
    if h > w:
        return _transposed(_detour, d, w, h)
    c = d.int(0, 1)
    start, goal = (h - 1, c), (d.int(0, 1), c)
    r = d.int(2, h - 3)
    gap = d.int(w - 2, w - 1)
    return start, goal, _row_wall(w, r, {gap})


def _serpentine(d: _Draw, w: int, h: int) -> Layout:
    """A corridor that winds: parallel walls across the longer side, their single gaps at alternating ends."""
    if h > w:
        return _transposed(_serpentine, d, w, h)
    n = max(2, min((h - 1) // 2, d.int(2, 4)))
    rows = sorted({round((i + 1) * h / (n + 1)) for i in range(n)} - {0, h - 1})
    east_first = d.chance(0.5)
    obs: set[Cell] = set()
    for i, r in enumerate(rows):
        gap = w - 1 if (i % 2 == 0) == east_first else 0
        obs |= _row_wall(w, r, {gap})
    start = (h - 1, 0 if east_first else w - 1)
    goal = (0, d.int(0, w - 1))
    return start, goal, obs


def _cup(r_base: int, c_lo: int, c_hi: int, depth: int) -> set[Cell]:
    """A U open to the south (toward the start): a base row and two arms going south."""
    cells = {(r_base, c) for c in range(c_lo, c_hi + 1)}
    for k in range(1, depth + 1):
        cells |= {(r_base + k, c_lo), (r_base + k, c_hi)}
    return cells


def _dead_ends(d: _Draw, w: int, h: int) -> Layout:
    """Cups open toward the start across the start-goal line: greedy progress toward the goal ends in them."""
    c = d.int(1, w - 2)
    start, goal = (h - 1, c), (0, d.int(max(0, c - 1), min(w - 1, c + 1)))
    half = d.int(1, max(1, w // 3))
    depth = d.int(1, max(1, h // 3))
    r_base = d.int(1, max(1, h - 3 - depth))
    obs = _cup(r_base, max(0, c - half), min(w - 1, c + half), depth)
    if w >= 8 and d.chance(0.7):  # a second, smaller cup beside the first
        c2 = d.pick([x for x in range(1, w - 1) if abs(x - c) > half + 2] or [c])
        obs |= _cup(d.int(1, max(1, h - 4)), max(0, c2 - 1), min(w - 1, c2 + 1), 1)
    return start, goal, obs - {start, goal}


def _room(d: _Draw, w: int, h: int) -> Layout:
    """The goal inside a walled room with one door, the door on a side facing away from the start."""
    rw, rh = d.int(4, max(4, w // 2 + 1)), d.int(4, max(4, h // 2 + 1))
    c0, r0 = d.int(0, w - rw), d.int(0, max(0, h - rh - 2))
    ring = {(r, c) for r in range(r0, r0 + rh) for c in range(c0, c0 + rw)
            if r in (r0, r0 + rh - 1) or c in (c0, c0 + rw - 1)}
    # the door: on the north side, or on the east/west side away from the start's column, never a corner;
    # a door on the grid's edge leads nowhere, so those sides are left out
    sides = []
    if r0 > 0:
        sides.append([(r0, c) for c in range(c0 + 1, c0 + rw - 1)])
    if c0 > 0:
        sides.append([(r, c0) for r in range(r0 + 1, r0 + rh - 1)])
    if c0 + rw < w:
        sides.append([(r, c0 + rw - 1) for r in range(r0 + 1, r0 + rh - 1)])
    if not sides:  # the room fills the width and touches the north edge: the door faces the start
        sides.append([(r0 + rh - 1, c) for c in range(c0 + 1, c0 + rw - 1)])
    door = d.pick(d.pick(sides))
    goal = (d.int(r0 + 1, r0 + rh - 2), d.int(c0 + 1, c0 + rw - 2))
    start = (h - 1, d.int(0, w - 1))
    return start, goal, ring - {door}


def _corridors(d: _Draw, w: int, h: int) -> Layout:
    """A maze of corridors and dead ends: a depth-first (recursive backtracker) maze on the lattice of even
    cells, its walls on the odd ones, a few walls knocked out so that it has loops as well. (A diagonal move
    never crosses a wall here: of the four cells of any 2x2 block one is an always-wall odd-odd cell.)"""
    rows, cols = (h + 1) // 2, (w + 1) // 2
    seen = {(0, 0)}
    open_cells = {(0, 0)}
    stack = [(0, 0)]
    while stack:
        r, c = stack[-1]
        nbrs = [(r + dr, c + dc) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
                if 0 <= r + dr < rows and 0 <= c + dc < cols and (r + dr, c + dc) not in seen]
        if not nbrs:
            stack.pop()
            continue
        nr, nc = d.pick(nbrs)
        seen.add((nr, nc))
        open_cells |= {(2 * nr, 2 * nc), (r + nr, c + nc)}  # the lattice cell and the passage to it
        stack.append((nr, nc))
    for r in range(h):  # knock out about one wall in eight between two lattice cells: loops
        for c in range(w):
            if (r + c) % 2 == 1 and r <= 2 * (rows - 1) and c <= 2 * (cols - 1) and d.chance(0.12):
                open_cells.add((r, c))
    obs = {(r, c) for r in range(h) for c in range(w) if (r, c) not in open_cells}
    start = (2 * (rows - 1), 2 * d.int(0, (cols - 1) // 2))
    goal = (0, 2 * d.int(cols // 2, cols - 1))
    return start, goal, obs - {start, goal}


FAMILIES: dict[str, Callable[[_Draw, int, int], Layout]] = {
    "straight": _straight,
    "diagonal": _diagonal,
    "wall-gaps": _wall_gaps,
    "detour": _detour,
    "serpentine": _serpentine,
    "dead-ends": _dead_ends,
    "room": _room,
    "corridors": _corridors,
}
# the least detour (moves beyond the Chebyshev distance start-goal) a family's maze must force, else it is
# drawn again: a wall across a grid whose gap happens to lie on the way is no detour
MIN_DETOUR = {"detour": 4, "serpentine": 4}
MIXED = "mixed"  # the generator that cycles through every family: maze i is of family i mod len(FAMILIES)
GENERATORS = (MIXED, *FAMILIES)


def _turn(cell: Cell, k: int, w: int, h: int) -> Cell:
    """The grid's symmetry k (0..7) of a cell of a w x h grid: k & 4 transposes, k & 1 / k & 2 flip."""
    r, c = cell
    if k & 1:
        r = h - 1 - r
    if k & 2:
        c = w - 1 - c
    return (c, r) if k & 4 else (r, c)


def generate(generator: str, count: int, seed: int, sizes: tuple[int, int] = (MIN_SIDE, MAX_GRID_SIDE)) -> list[Maze]:
    """`count` solvable mazes of `generator` (a family, or MIXED), sides in sizes[0]..sizes[1]."""
    assert generator in GENERATORS, generator
    assert MIN_SIDE <= sizes[0] <= sizes[1] <= MAX_GRID_SIDE, sizes
    out = []
    for i in range(count):
        family = list(FAMILIES)[i % len(FAMILIES)] if generator == MIXED else generator
        d = _Draw(f"rig.mazes:{generator}:{seed}:{i}")  # the seed label of the mazes as first shipped: kept
        for _ in range(MAX_DRAWS):
            w, h = d.int(*sizes), d.int(*sizes)
            start, goal, obs = FAMILIES[family](d, w, h)
            k = d.int(0, 7)
            tw, th = (h, w) if k & 4 else (w, h)
            start, goal = _turn(start, k, w, h), _turn(goal, k, w, h)
            obs = frozenset(_turn(o, k, w, h) for o in obs) - {start, goal}
            if start == goal:
                continue
            n = World(tw, th, start, goal, obs).shortest_path_length()
            detour = MIN_DETOUR.get(family, 0)
            if n is not None and n >= MIN_SHORTEST and n >= max(abs(start[0] - goal[0]), abs(start[1] - goal[1])) + detour:
                out.append(Maze(f"gen-{generator}-s{seed}-{i:02d}-{family}", family, tw, th, start, goal, obs, n))
                break
        else:  # pragma: no cover - the families are built to be solvable; this guards a broken one
            raise RuntimeError(f"{generator} maze {i} (seed {seed}): no solvable draw in {MAX_DRAWS}")
    return out


def scenario_text(maze: Maze, template_text: str, firmware: str, origin: str) -> str:
    """The template scenario with the maze as its world, `robot.firmware` as given, named after the maze."""
    d = yaml.safe_load(template_text)
    d.pop("world", None)
    head = {"name": maze.name,
            "description": f"generated maze ({origin}): {maze.family}, {maze.width}x{maze.height}, "
                           f"shortest path {maze.shortest} moves"}
    d.pop("name", None)
    d.pop("description", None)
    d.setdefault("robot", {})["firmware"] = firmware
    world = "world:\n  map: |\n" + "".join(f"    {row}\n" for row in maze.ascii_map().splitlines())
    return (f"# {origin}\n" + yaml.safe_dump(head, sort_keys=False, width=1000) + world
            + yaml.safe_dump(d, sort_keys=False, width=1000))


# ---- the sweep key -----------------------------------------------------------------------------------------

SWEEP_FIELDS = ("generator", "count", "seed", "sizes", "template")


def sweep_scenarios(s, base: Path, sweep_file: str) -> list:
    """The scenarios of a sweep's `mazes:` section s (a rig.scenario._Section): errors name its line."""
    from rig.world.scenario import ScenarioError, load_scenario, parse_scenario

    doc = s.doc
    generator = s.str("generator", choices=GENERATORS)
    count = s.int("count", lo=1, hi=MAX_COUNT)
    seed = s.int("seed", lo=0, hi=SEED_LIMIT)
    sizes = s.raw("sizes", [MIN_SIDE, MAX_GRID_SIDE])
    if (not isinstance(sizes, list) or len(sizes) != 2 or any(isinstance(x, bool) or not isinstance(x, int)
                                                              for x in sizes)):
        raise doc.error(s.sub("sizes"), f"expected [smallest, largest] side, got {sizes!r}")
    if not MIN_SIDE <= sizes[0] <= sizes[1] <= MAX_GRID_SIDE:
        raise doc.error(s.sub("sizes"), f"{sizes} is not within {MIN_SIDE}..{MAX_GRID_SIDE} (the firmware's "
                                        "limit), smallest first")
    tpath = s.str("template")
    try:
        template = load_scenario(base / tpath)
    except ScenarioError as e:
        raise doc.error(s.sub("template"), f"{tpath}: {e}") from None
    if any(m.path for m in template.world.moving):
        raise doc.error(s.sub("template"), f"{tpath}: has moving obstacles (a generated maze replaces the world)")
    origin = f"{generator} mazes, seed {seed}, of {Path(sweep_file).name}"
    firmware = os.path.relpath(template.robot.firmware, base)  # the template's image, relative to the sweep
    out = []
    for maze in generate(generator, count, seed, (sizes[0], sizes[1])):
        text = scenario_text(maze, template.text, firmware, origin)
        try:
            out.append(parse_scenario(text, f"{sweep_file}#mazes/{maze.name}.yaml", base))
        except ScenarioError as e:  # the template's run or expect do not fit this maze
            raise doc.error(s.path, f"{maze.name}: {str(e).split(': ', 1)[-1]}") from None
    return out


# ---- python -m rig.world.mazes: the mazes as scenario files ------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    from rig.world.scenario import ScenarioError, load_scenario

    ap = argparse.ArgumentParser(prog="python -m rig.world.mazes", description="write generated mazes as scenario files")
    ap.add_argument("--generator", default=MIXED, choices=GENERATORS)
    ap.add_argument("--count", type=int, default=len(FAMILIES))
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--sizes", type=int, nargs=2, default=(MIN_SIDE, MAX_GRID_SIDE), metavar=("SMALLEST", "LARGEST"))
    ap.add_argument("--template", required=True, help="the scenario whose robot, learning, run and expect they take")
    ap.add_argument("--out", required=True, help="directory for the scenario files")
    a = ap.parse_args(argv)
    if not 1 <= a.count <= MAX_COUNT or not 0 <= a.seed <= SEED_LIMIT or \
            not MIN_SIDE <= a.sizes[0] <= a.sizes[1] <= MAX_GRID_SIDE:
        print(f"rig.world.mazes: --count 1..{MAX_COUNT}, --seed 0..{SEED_LIMIT}, --sizes within "
              f"{MIN_SIDE}..{MAX_GRID_SIDE}, smallest first", file=sys.stderr)
        return 2
    try:
        template = load_scenario(a.template)
    except ScenarioError as e:
        print(e, file=sys.stderr)
        return 2
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    firmware = os.path.relpath(template.robot.firmware.resolve(), out.resolve())
    origin = f"python -m rig.world.mazes --generator {a.generator} --seed {a.seed} --sizes {a.sizes[0]} {a.sizes[1]}"
    for maze in generate(a.generator, a.count, a.seed, tuple(a.sizes)):
        (out / f"{maze.name}.yaml").write_text(scenario_text(maze, template.text, firmware, origin))
        print(f"{out / maze.name}.yaml: {maze.family} {maze.width}x{maze.height}, shortest {maze.shortest} moves")
    return 0


if __name__ == "__main__":
    sys.exit(main())
