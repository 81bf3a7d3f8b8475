"""Generated mazes (rig/world/mazes.py): solvable with the shortest path a plain BFS finds, deterministic per seed,
every family what its name says, within the firmware's grid limit, reachable from a sweep's `mazes:` key
whose bad fields are one-line file:line errors."""

from __future__ import annotations

import csv
import dataclasses
from collections import deque
from pathlib import Path

import pytest

from rig.bench.sweep import load_sweep
from rig.cli import main
from rig.world import mazes as Z
from rig.world.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
TEMPLATE = ROOT / "scenarios" / "table1-8x8-empty.yaml"
MAX_SIDE = 16  # docs/protocol.md: CONFIG width and height 1..16
# the robot's moves (docs/protocol.md "Motion"): action d turns by 45 degrees d times from north
MOVES = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]


def bfs_moves(m: Z.Maze) -> int | None:
    """Moves of the shortest path, by a BFS written here from the world's rules (8 moves, obstacles and the
    grid's edge block), not the rig's."""
    dist = {m.start: 0}
    q = deque([m.start])
    while q:
        r, c = q.popleft()
        for dr, dc in MOVES:
            n = (r + dr, c + dc)
            if 0 <= n[0] < m.height and 0 <= n[1] < m.width and n not in m.obstacles and n not in dist:
                dist[n] = dist[(r, c)] + 1
                q.append(n)
    return dist.get(m.goal)


def chebyshev(a, b) -> int:
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def free_neighbours(m: Z.Maze, cell) -> list:
    r, c = cell
    return [(r + dr, c + dc) for dr, dc in MOVES
            if 0 <= r + dr < m.height and 0 <= c + dc < m.width and (r + dr, c + dc) not in m.obstacles]


MANY = [(g, seed, sizes) for g in Z.GENERATORS for seed in range(6) for sizes in ((5, 8), (9, 16), (16, 16))]


@pytest.mark.parametrize("generator, seed, sizes", MANY)
def test_every_maze_is_solvable_with_the_shortest_path_a_bfs_finds_and_fits_the_firmware(generator, seed, sizes):
    for m in Z.generate(generator, 8, seed, sizes):
        assert sizes[0] <= m.width <= sizes[1] <= MAX_SIDE and sizes[0] <= m.height <= sizes[1]
        assert m.start != m.goal and m.start not in m.obstacles and m.goal not in m.obstacles
        assert all(0 <= r < m.height and 0 <= c < m.width for r, c in m.obstacles)
        assert m.shortest == bfs_moves(m) and m.shortest >= 4
        assert m.world().shortest_path_length() == m.shortest


def test_the_same_seed_gives_the_same_mazes_and_another_seed_others():
    a, b = Z.generate("mixed", 16, 11, (6, 12)), Z.generate("mixed", 16, 11, (6, 12))
    assert a == b
    assert [m.ascii_map() for m in a] == [m.ascii_map() for m in b]
    c = Z.generate("mixed", 16, 12, (6, 12))
    assert sum(x.ascii_map() != y.ascii_map() for x, y in zip(a, c, strict=True)) >= 14
    # a maze does not depend on how many come after it
    assert Z.generate("mixed", 5, 11, (6, 12)) == a[:5]


def test_a_mixed_sweep_of_count_n_cycles_through_every_family():
    ms = Z.generate("mixed", 2 * len(Z.FAMILIES), 3, (6, 12))
    assert [m.family for m in ms] == list(Z.FAMILIES) * 2
    assert len({m.name for m in ms}) == len(ms)


def _walls(m: Z.Maze) -> list[tuple[str, int, int]]:
    """Full rows / columns of obstacles with at most two gaps: (axis, index, gaps)."""
    out = []
    for r in range(m.height):
        gaps = sum((r, c) not in m.obstacles for c in range(m.width))
        if gaps <= 2 and m.width >= 5:
            out.append(("row", r, gaps))
    for c in range(m.width):
        gaps = sum((r, c) not in m.obstacles for r in range(m.height))
        if gaps <= 2 and m.height >= 5:
            out.append(("col", c, gaps))
    return out


def _separates(wall, m: Z.Maze) -> bool:
    axis, i, _ = wall
    k = 0 if axis == "row" else 1
    return (m.start[k] - i) * (m.goal[k] - i) < 0


def _local_minimum_trap(m: Z.Maze) -> bool:
    """A free cell other than the goal from which no move gets nearer the goal (Chebyshev): greedy
    distance-to-goal moves end there."""
    return any(cell != m.goal and all(chebyshev(n, m.goal) >= chebyshev(cell, m.goal) for n in free_neighbours(m, cell))
               for cell in ((r, c) for r in range(m.height) for c in range(m.width)) if cell not in m.obstacles)


def _room_with_one_door(m: Z.Maze) -> bool:
    """An axis-aligned ring of obstacles around the goal, at least 4x4, with exactly one open cell (not a
    corner): the room's door."""
    for r0 in range(m.height):
        for c0 in range(m.width):
            for r1 in range(r0 + 3, m.height):
                for c1 in range(c0 + 3, m.width):
                    if not (r0 < m.goal[0] < r1 and c0 < m.goal[1] < c1):
                        continue
                    ring = {(r, c) for r in range(r0, r1 + 1) for c in range(c0, c1 + 1)
                            if r in (r0, r1) or c in (c0, c1)}
                    corners = {(r0, c0), (r0, c1), (r1, c0), (r1, c1)}
                    doors = ring - m.obstacles
                    if len(doors) == 1 and not doors & corners:
                        return True
    return False


@pytest.mark.parametrize("seed", range(8))
def test_each_family_has_its_shape(seed):
    for family in Z.FAMILIES:
        for m in Z.generate(family, 3, seed, (6, 16)):
            dr, dc = abs(m.start[0] - m.goal[0]), abs(m.start[1] - m.goal[1])
            line = chebyshev(m.start, m.goal)
            if family == "straight":  # goal straight ahead: same row or column
                assert dr == 0 or dc == 0, m.ascii_map()
            elif family == "diagonal":
                assert dr == dc, m.ascii_map()
            elif family == "wall-gaps":  # a wall between start and goal, passable only at its gaps
                assert any(_separates(w, m) for w in _walls(m)), m.ascii_map()
            elif family == "detour":  # a one-gap wall across the line; the path leaves it by a long way
                assert any(_separates(w, m) and w[2] == 1 for w in _walls(m)), m.ascii_map()
                assert m.shortest >= line + 4, m.ascii_map()
            elif family == "serpentine":  # two or more one-gap walls, gaps at alternating ends: the path
                walls = sorted(w for w in _walls(m) if w[2] == 1 and _separates(w, m))  # crosses each wall's length
                assert len(walls) >= 2 and len({w[0] for w in walls}) == 1, m.ascii_map()
                length = m.width if walls[0][0] == "row" else m.height
                assert m.shortest >= (len(walls) - 1) * (length - 1), m.ascii_map()
            elif family == "dead-ends":  # a cup where greedy moves toward the goal end
                assert _local_minimum_trap(m), m.ascii_map()
            elif family == "room":
                assert _room_with_one_door(m), m.ascii_map()
            elif family == "corridors":  # walls everywhere but the corridors, and dead ends in them
                assert len(m.obstacles) >= 0.3 * m.width * m.height, m.ascii_map()
                assert any(len(free_neighbours(m, (r, c))) == 1 for r in range(m.height) for c in range(m.width)
                           if (r, c) not in m.obstacles and (r, c) not in (m.start, m.goal)), m.ascii_map()


# ---- the sweep key -------------------------------------------------------------------------------------------

def write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text)
    return p


def test_a_relative_template_names_its_own_firmware(tmp_path, monkeypatch):
    (tmp_path / "sc").mkdir()
    write(tmp_path / "sc", "t.yaml", TEMPLATE.read_text().replace("../firmware/robot.ihx", "img/robot.ihx"))
    (tmp_path / "sc" / "img").mkdir()
    (tmp_path / "sc" / "img" / "robot.ihx").write_bytes((ROOT / "firmware" / "robot.ihx").read_bytes())
    (tmp_path / "b").mkdir()
    write(tmp_path / "b", "gen.yaml", "mazes: {generator: room, count: 1, seed: 1, template: ../sc/t.yaml}\n"
          "methods: [improved]\nseeds: [1]\n")
    monkeypatch.chdir(tmp_path)
    (sc,) = load_sweep("b/gen.yaml").loaded
    assert sc.robot.firmware.resolve() == (tmp_path / "sc" / "img" / "robot.ihx").resolve()


def test_the_sweep_key_gives_the_template_with_each_maze_as_its_world(tmp_path):
    sweep = load_sweep(write(tmp_path, "gen.yaml", f"""\
mazes: {{generator: mixed, count: 9, seed: 4, sizes: [6, 10], template: {TEMPLATE}}}
methods: [simplified, improved]
seeds: 1..2
"""))
    expected = Z.generate("mixed", 9, 4, (6, 10))
    assert list(sweep.scenario_names) == [m.name for m in expected]
    assert len(sweep.jobs()) == 9 * 2 * 2
    template = load_scenario(TEMPLATE)
    for sc, m in zip(sweep.loaded, expected, strict=True):
        w = sc.world
        assert (w.width, w.height, w.start, w.goal, frozenset(w.obstacles)) == \
            (m.width, m.height, m.start, m.goal, m.obstacles)
        assert sc.learning == template.learning and sc.expect == template.expect
        # the template leaves eval_step_limit to its default, twice the shortest path (docs/scenarios.md)
        assert sc.run == dataclasses.replace(template.run, eval_step_limit=2 * m.shortest)
        assert sc.robot.firmware.resolve() == template.robot.firmware.resolve()
    # files listed beside the key come first
    both = load_sweep(write(tmp_path, "both.yaml", f"""\
scenarios: [{TEMPLATE}]
mazes: {{generator: room, count: 2, seed: 4, template: {TEMPLATE}}}
methods: [improved]
seeds: [1]
"""))
    assert both.scenario_names == ("table1-8x8-empty", "gen-room-s4-00-room", "gen-room-s4-01-room")


@pytest.mark.parametrize("body, line, field, problem", [
    ("mazes: {generator: spiral, count: 2, seed: 1, template: T}\n", 1, "mazes.generator", "'spiral' is not one of"),
    ("mazes:\n  generator: mixed\n  count: 0\n  seed: 1\n  template: T\n", 3, "mazes.count", "0 is outside 1..200"),
    ("mazes:\n  generator: mixed\n  count: 2\n  seed: -1\n  template: T\n", 4, "mazes.seed", "outside"),
    ("mazes:\n  generator: mixed\n  count: 2\n  seed: 1\n  sizes: [4, 8]\n  template: T\n", 5, "mazes.sizes",
     "not within 5..16"),
    ("mazes:\n  generator: mixed\n  count: 2\n  seed: 1\n  sizes: [8, 17]\n  template: T\n", 5, "mazes.sizes",
     "not within 5..16"),
    ("mazes:\n  generator: mixed\n  count: 2\n  seed: 1\n  sizes: 8\n  template: T\n", 5, "mazes.sizes",
     "expected [smallest, largest]"),
    ("mazes:\n  generator: mixed\n  count: 2\n  seed: 1\n  template: nowhere.yaml\n", 5, "mazes.template",
     "no such scenario file"),
    ("mazes:\n  generator: mixed\n  count: 2\n  seed: 1\n  walls: 3\n  template: T\n", 5, "mazes.walls",
     "unknown field"),
    ("mazes:\n  generator: mixed\n  seed: 1\n  template: T\n", 1, "mazes", "missing field 'count'"),
    ("mazes: [mixed, 20]\n", 1, "mazes", "expected a mapping"),
])
def test_a_bad_mazes_key_is_one_line_with_file_line_field_and_exit_2(tmp_path, capsys, body, line, field, problem):
    sweep = write(tmp_path, "gen.yaml", body.replace(" T\n", f" {TEMPLATE}\n") + "methods: [improved]\nseeds: [1]\n")
    assert main(["bench", str(sweep), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"{sweep}:{line}: {field}: "), err
    assert problem in err
    assert not (tmp_path / "out").exists()


def test_a_template_whose_run_does_not_fit_a_maze_names_the_maze(tmp_path, capsys):
    # eval_step_limit 3 is below twice the shortest path of every generated maze: fine for the scenario
    # parser, but converged_within beyond the episodes is not: the template's own error comes through
    bad = write(tmp_path, "t.yaml", TEMPLATE.read_text().replace("../firmware", str(ROOT / "firmware"))
                .replace("  episodes: 200\n", "  episodes: 200\n  eval_step_limit: 0\n"))
    sweep = write(tmp_path, "gen.yaml", f"mazes: {{generator: mixed, count: 2, seed: 1, template: {bad}}}\n"
                  "methods: [improved]\nseeds: [1]\n")
    assert main(["bench", str(sweep), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"{sweep}:1: mazes.template: "), err
    assert "eval_step_limit" in err


@pytest.mark.skipif(not (ROOT / "firmware" / "robot.ihx").exists(), reason="firmware/robot.ihx not built yet")
def test_rig_bench_runs_a_generated_maze_and_reports_its_shortest_path(tmp_path):
    sweep = write(tmp_path, "gen.yaml", f"""\
mazes: {{generator: straight, count: 1, seed: 2, sizes: [5, 5], template: {TEMPLATE}}}
methods: [improved]
seeds: [1]
""")
    maze = Z.generate("straight", 1, 2, (5, 5))[0]
    assert main(["bench", str(sweep), "--out", str(tmp_path / "out"), "--workers", "1"]) == 0
    with open(tmp_path / "out" / "results.csv", newline="") as f:
        (row,) = list(csv.DictReader(f))
    assert (row["scenario"], row["error"], row["converged"]) == (maze.name, "", "true")
    assert int(row["shortest"]) == maze.shortest == int(row["eval_path"])


def test_python_m_rig_mazes_writes_scenario_files_that_load_as_the_same_worlds(tmp_path, capsys):
    assert Z.main(["--generator", "mixed", "--count", "8", "--seed", "5", "--sizes", "6", "9",
                   "--template", str(TEMPLATE), "--out", str(tmp_path / "m")]) == 0
    for m in Z.generate("mixed", 8, 5, (6, 9)):
        sc = load_scenario(tmp_path / "m" / f"{m.name}.yaml")
        assert (sc.world.start, sc.world.goal, frozenset(sc.world.obstacles)) == (m.start, m.goal, m.obstacles)
        assert sc.robot.firmware.resolve() == (ROOT / "firmware" / "robot.ihx").resolve()
    assert Z.main(["--count", "0", "--template", str(TEMPLATE), "--out", str(tmp_path / "x")]) == 2
