"""The grid world: BFS, collisions, moving obstacles, energy, the world's own statistics count."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rig.board import protocol as p
from rig.world.grid import (
    BATTERY_RESERVE,
    MovingObstacle,
    Tally,
    World,
    WorldError,
    parse_ascii_map,
    reward_from_energy,
)

N, NE, E, SE, S, SW, W, NW = range(8)


def test_bfs_on_an_empty_grid_is_the_chebyshev_distance():
    w = World(8, 8, (7, 0), (0, 7))
    assert w.shortest_path_length() == 7
    path = w.shortest_path()
    assert path[0] == w.index((7, 0)) and path[-1] == w.index((0, 7))


def test_bfs_goes_around_a_wall_and_reports_unreachable():
    wall = frozenset((r, 2) for r in range(4))  # column 2 blocked except row 4
    w = World(5, 5, (0, 0), (0, 4), wall)
    assert w.shortest_path_length() == 8  # down to row 4 and back up: (0,0)..(4,2)..(0,4)
    for a, b in zip(w.shortest_path(), w.shortest_path()[1:], strict=False):
        ra, ca = w.cell_of(a)
        rb, cb = w.cell_of(b)
        assert max(abs(ra - rb), abs(ca - cb)) == 1 and (rb, cb) not in wall
    closed = frozenset((r, 2) for r in range(5))
    assert World(5, 5, (0, 0), (0, 4), closed).shortest_path_length() is None


@given(st.integers(1, 10), st.integers(1, 10), st.data())
def test_bfs_matches_chebyshev_without_obstacles(wd, ht, data):
    s = (data.draw(st.integers(0, ht - 1)), data.draw(st.integers(0, wd - 1)))
    g = (data.draw(st.integers(0, ht - 1)), data.draw(st.integers(0, wd - 1)))
    if s == g:
        return
    w = World(wd, ht, s, g)
    assert w.shortest_path_length() == max(abs(s[0] - g[0]), abs(s[1] - g[1]))


def test_moves_energy_and_goal_charge():
    w = World(3, 3, (2, 0), (0, 2))
    w.energy = 100
    r = w.step(NE)
    assert r.moved_to == (1, 1) and not r.bump and w.energy == 100 - p.ENERGY_MOVE_COST
    assert r.expected_reward == 0
    r = w.step(NE)
    assert r.at_goal and w.energy == 99 - p.ENERGY_MOVE_COST + p.ENERGY_GOAL_CHARGE
    assert r.expected_reward == 1
    assert w.heading == NE


def test_wall_and_obstacle_collisions_keep_the_robot_and_drain():
    w = World(3, 3, (2, 0), (0, 2), frozenset({(1, 0)}))
    w.energy = 50
    r = w.step(W)  # off the grid
    assert r.bump and w.pos == (2, 0) and w.energy == 50 - p.ENERGY_MOVE_COST - p.ENERGY_COLLISION_DRAIN
    assert r.expected_reward == -1
    r = w.step(N)  # into the obstacle
    assert r.bump and w.pos == (2, 0) and w.heading == N
    assert w.proximity() == (1 << N) | (1 << SW) | (1 << S) | (1 << SE) | (1 << W) | (1 << NW)


def test_moving_obstacle_loop_and_bounce():
    loop = MovingObstacle(((1, 1), (1, 2), (1, 3)), period_steps=2, mode="loop")
    assert [loop.position(t) for t in range(8)] == [(1, 1), (1, 1), (1, 2), (1, 2), (1, 3), (1, 3), (1, 1), (1, 1)]
    bounce = MovingObstacle(((1, 1), (1, 2), (1, 3)), period_steps=1, mode="bounce")
    assert [bounce.position(t) for t in range(6)] == [(1, 1), (1, 2), (1, 3), (1, 2), (1, 1), (1, 2)]


def test_moving_obstacle_collision_uses_its_position_after_the_step():
    m = MovingObstacle(((1, 2), (1, 1)), period_steps=1, mode="loop")
    w = World(4, 3, (2, 1), (0, 3), moving=(m,))
    w.energy = 40
    w.begin_episode()
    assert not w.proximity() & (1 << N)  # at t=0 the obstacle is at (1, 2): north (1, 1) looks free
    r = w.step(N)  # ... but it arrives there at t=1
    assert r.bump and w.pos == (2, 1)
    w.begin_episode()
    assert w.t == 0 and w.heading == 0


def test_invalid_worlds_name_the_problem():
    with pytest.raises(WorldError, match="start .* outside"):
        World(3, 3, (3, 0), (0, 0))
    with pytest.raises(WorldError, match="goal .* on an obstacle"):
        World(3, 3, (2, 0), (0, 0), frozenset({(0, 0)}))
    with pytest.raises(WorldError, match="not a move to a neighbour"):
        World(5, 5, (4, 0), (0, 4), moving=(MovingObstacle(((2, 0), (2, 3))),))
    with pytest.raises(WorldError, match="outside 1..16"):
        World(17, 3, (0, 0), (0, 1))


def test_ascii_map():
    w, h, s, g, obs = parse_ascii_map("S..\n.#.\n..G\n")
    assert (w, h, s, g, obs) == (3, 3, (0, 0), (2, 2), [(1, 1)])
    with pytest.raises(WorldError, match="row 1 has 2 columns"):
        parse_ascii_map("S..\n.#\n")
    with pytest.raises(WorldError, match="unknown character 'x'"):
        parse_ascii_map("S.x\n")


def test_battery_reserve_and_rewards():
    w = World(3, 3, (2, 0), (0, 2))
    w.energy = BATTERY_RESERVE
    assert not w.battery_spent
    w.step(N)
    assert w.battery_spent
    assert reward_from_energy(10, 10 - p.ENERGY_MOVE_COST) == 0
    assert reward_from_energy(10, 10 - p.ENERGY_COLLISION_THRESHOLD) == -1


def test_tally_counts_like_the_robot():
    t = Tally()
    for _ in range(3):
        t.move()
    t.reward(-1)
    t.reward(0)
    t.reward(1)
    t.episode_end(3, reached_goal=True)
    for i in range(20):
        t.episode_end(i, reached_goal=False)
    d = t.as_dict()
    assert d["steps"] == 3 and d["collisions"] == 1 and d["reward_sum"] == 0 and d["goals"] == 1
    assert d["episodes"] == 21 and d["recent_episode_steps"] == list(range(4, 20))


@given(st.data())
def test_a_move_bumps_exactly_when_its_target_is_blocked(data):
    """World.step's collision (from the proximity table and the moving obstacles) is blocked(target) after the
    step, for every cell, action and obstacle layout."""
    wd, ht = data.draw(st.integers(2, 6)), data.draw(st.integers(2, 6))
    cells = [(r, c) for r in range(ht) for c in range(wd)]
    start, goal = data.draw(st.sampled_from(cells)), data.draw(st.sampled_from(cells))
    if start == goal:
        return
    free = [c for c in cells if c not in (start, goal)]
    obstacles = data.draw(st.sets(st.sampled_from(free), max_size=len(free))) if free else set()
    path = [c for c in free if c not in obstacles][:1]
    w = World(wd, ht, start, goal, frozenset(obstacles), (MovingObstacle(tuple(path)),) if path else ())
    for _ in range(data.draw(st.integers(1, 12))):
        w.pos = data.draw(st.sampled_from([c for c in cells if c not in obstacles]))
        action = data.draw(st.integers(0, 7))
        target = (w.pos[0] + p.DIRECTIONS[action][0], w.pos[1] + p.DIRECTIONS[action][1])
        before = w.pos
        res = w.step(action)
        assert res.bump == w.blocked(target, w.t)
        assert w.pos == (before if res.bump else target)
