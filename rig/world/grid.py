"""The grid world the rig simulates around the robot: obstacles (static and moving), the goal, the battery,
the BFS shortest path, and the world's own count of what the robot's statistics record should say. Its
rules are docs/scenarios.md "The world"; the energy and reward rules are docs/protocol.md "Energy".
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import NamedTuple

from rig.board.eeprom_layout import as_recorded
from rig.board.protocol import (
    DIRECTIONS,
    ENERGY_COLLISION_DRAIN,
    ENERGY_COLLISION_THRESHOLD,
    ENERGY_GOAL_CHARGE,
    ENERGY_MOVE_COST,
    MAX_GRID_SIDE,
    N_ACTIONS,
)
from rig.errors import UsageError

Cell = tuple[int, int]  # (row, col), row 0 is north
ENERGY_MAX = 0xFFFF  # the SENSOR frame's u16
# The battery counts as spent when it cannot pay for one more colliding move: below this the robot could
# not even tell a collision from a plain move (the reward needs a drain of ENERGY_COLLISION_THRESHOLD).
BATTERY_RESERVE = ENERGY_MOVE_COST + ENERGY_COLLISION_DRAIN
RING_LEN = 16  # the statistics record's ring of recent episode lengths (docs/eeprom-layout.md)


class WorldError(UsageError, ValueError):
    """An impossible world (the message names the problem)."""


@dataclass(frozen=True)
class MovingObstacle:
    path: tuple[Cell, ...]
    period_steps: int = 1
    mode: str = "loop"  # loop: A B C A B C ...; bounce: A B C B A B ...

    def position(self, t: int) -> Cell:
        """Cell at world step t of the episode (t = 0 at EPISODE_START)."""
        k, n = t // self.period_steps, len(self.path)
        if n == 1:
            return self.path[0]
        if self.mode == "bounce":
            span = 2 * (n - 1)
            k %= span
            return self.path[k if k < n else span - k]
        return self.path[k % n]


class StepResult(NamedTuple):   # one per move: a named tuple is made cheaper than a frozen dataclass
    action: int
    moved_to: Cell
    bump: bool
    at_goal: bool
    energy_before: int
    energy: int

    @property
    def expected_reward(self) -> int:
        """The base reward the robot must compute from this move's change of energy (docs/protocol.md)."""
        return reward_from_energy(self.energy_before, self.energy)


def reward_from_energy(before: int, after: int) -> int:
    delta = after - before
    if delta > 0:
        return 1
    if delta <= -ENERGY_COLLISION_THRESHOLD:
        return -1
    return 0


@dataclass
class World:
    width: int
    height: int
    start: Cell
    goal: Cell
    obstacles: frozenset[Cell] = frozenset()
    moving: tuple[MovingObstacle, ...] = ()
    # live state
    pos: Cell = (0, 0)
    heading: int = 0
    energy: int = 0
    t: int = 0  # world steps since EPISODE_START

    def __post_init__(self) -> None:
        self.obstacles = frozenset(self.obstacles)
        self.moving = tuple(self.moving)
        if not (1 <= self.width <= MAX_GRID_SIDE and 1 <= self.height <= MAX_GRID_SIDE):
            raise WorldError(f"grid {self.width}x{self.height} outside 1..{MAX_GRID_SIDE} per side")
        for name, c in (("start", self.start), ("goal", self.goal)):
            if not self.inside(c):
                raise WorldError(f"{name} {list(c)} is outside the {self.width}x{self.height} grid")
            if c in self.obstacles:
                raise WorldError(f"{name} {list(c)} is on an obstacle")
        if self.start == self.goal:
            raise WorldError("start and goal are the same cell")
        for c in self.obstacles:
            if not self.inside(c):
                raise WorldError(f"obstacle {list(c)} is outside the {self.width}x{self.height} grid")
        for i, m in enumerate(self.moving):
            if m.period_steps < 1:
                raise WorldError(f"moving obstacle {i}: period_steps must be >= 1")
            if m.mode not in ("loop", "bounce"):
                raise WorldError(f"moving obstacle {i}: mode must be loop or bounce")
            if not m.path:
                raise WorldError(f"moving obstacle {i}: empty path")
            for c in m.path:
                if not self.inside(c):
                    raise WorldError(f"moving obstacle {i}: cell {list(c)} is outside the grid")
                if c in self.obstacles or c == self.goal or c == self.start:
                    raise WorldError(f"moving obstacle {i}: cell {list(c)} is on an obstacle, the start or the goal")
            for a, b in zip(m.path, m.path[1:] + (m.path[:1] if m.mode == "loop" else ()), strict=False):
                if max(abs(a[0] - b[0]), abs(a[1] - b[1])) > 1:
                    raise WorldError(f"moving obstacle {i}: {list(a)} -> {list(b)} is not a move to a neighbour")
        self.pos = self.start
        # per cell, the proximity bits of the walls and static obstacles (fixed for the world's life: moving
        # obstacles are added at each proximity() call)
        self._static_proximity = {
            (r, c): sum(1 << d for d, (dr, dc) in enumerate(DIRECTIONS)
                        if not self.inside((r + dr, c + dc)) or (r + dr, c + dc) in self.obstacles)
            for r in range(self.height) for c in range(self.width)}

    # ---- geometry ----------------------------------------------------------------------------------------
    @property
    def cells(self) -> int:
        return self.width * self.height

    def inside(self, c: Cell) -> bool:
        return 0 <= c[0] < self.height and 0 <= c[1] < self.width

    def index(self, c: Cell) -> int:
        return c[0] * self.width + c[1]

    def cell_of(self, index: int) -> Cell:
        return divmod(index, self.width)

    def moving_at(self, t: int) -> list[Cell]:
        return [m.position(t) for m in self.moving]

    def blocked(self, c: Cell, t: int | None = None) -> bool:
        """Wall, static obstacle, or a moving obstacle at world step t (default: now)."""
        return not self.inside(c) or c in self.obstacles or c in self.moving_at(self.t if t is None else t)

    def proximity(self) -> int:
        """Bit d set = the neighbour in direction d is blocked now."""
        bits = self._static_proximity[self.pos]
        if self.moving:
            r, c = self.pos
            for mr, mc in self.moving_at(self.t):
                dr, dc = mr - r, mc - c
                if (dr or dc) and -1 <= dr <= 1 and -1 <= dc <= 1:
                    bits |= 1 << DIRECTIONS.index((dr, dc))
        return bits

    def shortest_path(self) -> list[int]:
        """Cells of one shortest path start..goal by BFS over the static obstacles (moves in direction
        order N, NE, ... so the result is deterministic); [] when the goal is unreachable."""
        prev: dict[Cell, Cell | None] = {self.start: None}
        queue = deque([self.start])
        while queue:
            cur = queue.popleft()
            if cur == self.goal:
                path = []
                node: Cell | None = cur
                while node is not None:
                    path.append(self.index(node))
                    node = prev[node]
                return path[::-1]
            for dr, dc in DIRECTIONS:
                n = (cur[0] + dr, cur[1] + dc)
                if n not in prev and self.inside(n) and n not in self.obstacles:
                    prev[n] = cur
                    queue.append(n)
        return []

    def shortest_path_length(self) -> int | None:
        path = self.shortest_path()
        return len(path) - 1 if path else None

    # ---- dynamics ----------------------------------------------------------------------------------------
    def begin_episode(self) -> None:
        """Back to the start (the rig carries the robot there), heading north, the obstacles' clock at 0."""
        self.pos = self.start
        self.heading = 0
        self.t = 0

    @property
    def at_goal(self) -> bool:
        return self.pos == self.goal

    def step(self, action: int) -> StepResult:
        before = self.energy
        bump = self.move(action)
        return StepResult(action, self.pos, bump, self.at_goal, before, self.energy)

    def move(self, action: int) -> bool:
        """step without its record (the runner's loop, a move every learning step): whether it bumped."""
        if not 0 <= action < N_ACTIONS:
            raise WorldError(f"action {action} is not a move 0..7")
        before = self.energy
        pos = self.pos
        dr, dc = DIRECTIONS[action]
        target = (pos[0] + dr, pos[1] + dc)
        self.t += 1
        self.heading = action  # the move is driven in full even when it bumps (docs/protocol.md)
        energy = before - ENERGY_MOVE_COST
        # blocked(target, t): a wall or a static obstacle is the proximity bit of the direction (a table made
        # once), a moving obstacle is looked up
        bump = bool(self._static_proximity[pos] >> action & 1) or (
            bool(self.moving) and target in self.moving_at(self.t))
        if bump:
            energy -= ENERGY_COLLISION_DRAIN
        else:
            self.pos = target
            if target == self.goal:
                energy += ENERGY_GOAL_CHARGE
        self.energy = max(0, min(ENERGY_MAX, energy))
        return bump

    @property
    def battery_spent(self) -> bool:
        return self.energy < BATTERY_RESERVE


@dataclass
class Tally:
    """What the robot's statistics record must say (docs/eeprom-layout.md), counted the way the robot counts
    (docs/scenarios.md: a move's reward counts when the next SENSOR frame delivers it)."""

    episodes: int = 0
    steps: int = 0
    collisions: int = 0
    goals: int = 0
    reward_sum: int = 0
    ring: list[int] = field(default_factory=list)  # most recent episode lengths, oldest first

    def move(self) -> None:
        self.steps += 1

    def reward(self, r: int) -> None:
        self.reward_sum += r
        if r < 0:
            self.collisions += 1

    def episode_end(self, steps: int, reached_goal: bool) -> None:
        self.episodes += 1
        if reached_goal:
            self.goals += 1
        self.ring.append(steps)
        del self.ring[:-RING_LEN]

    def as_dict(self) -> dict:
        """The counts as the robot's statistics record must hold them (each wrapped at its field's width: a run
        of more than 65,535 episodes wraps the record's episode count)."""
        episodes, steps, collisions, goals, reward_sum = as_recorded(self.episodes, self.steps, self.collisions,
                                                                     self.goals, self.reward_sum)
        return {"episodes": episodes, "steps": steps, "collisions": collisions, "goals": goals,
                "reward_sum": reward_sum, "recent_episode_steps": list(self.ring)}


def parse_ascii_map(text: str) -> tuple[int, int, Cell | None, Cell | None, list[Cell]]:
    """An ASCII map: one line per row (north first), '.' free, '#' obstacle, 'S' start, 'G' goal.
    Returns (width, height, start, goal, obstacles); raises WorldError naming the row and column."""
    rows = [r for r in (line.strip() for line in text.splitlines()) if r]
    if not rows:
        raise WorldError("empty map")
    width = len(rows[0])
    ends: dict[str, Cell | None] = {"S": None, "G": None}  # start, goal
    obstacles: list[Cell] = []
    for r, line in enumerate(rows):
        if len(line) != width:
            raise WorldError(f"map row {r} has {len(line)} columns, row 0 has {width}")
        for c, ch in enumerate(line):
            if ch == "#":
                obstacles.append((r, c))
            elif ch in ends:
                if ends[ch] is not None:
                    raise WorldError(f"map row {r} col {c}: a second {'start' if ch == 'S' else 'goal'} {ch!r}")
                ends[ch] = (r, c)
            elif ch != ".":
                raise WorldError(f"map row {r} col {c}: unknown character {ch!r} (use . # S G)")
    return width, len(rows), ends["S"], ends["G"], obstacles
