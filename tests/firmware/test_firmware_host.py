"""The firmware's pure-logic C modules, compiled with gcc on the host (tests/host/harness.c), against the
Python reference of equations (1)-(3) (tests/support/qref.py) and the protocol test vectors (tests/vectors/).

- identical actions, rewards and tables, step by step, on many random configurations and sensor frames
  (Q tables preset with random and extreme values, random visit counts, blocked masks and clocks);
- learning on an 8x8 empty grid with the documented defaults makes the greedy policy a shortest path;
- frame parsing / building against frames.json.
"""

from __future__ import annotations

import json
import random
import subprocess
from pathlib import Path

import pytest

import rig.board.protocol as P
from rig.world.grid import World
from tests.support import qref
from tests.support.firmware_host import build_harness

ROOT = Path(__file__).resolve().parents[2]
VECTORS = ROOT / "tests" / "vectors" / "frames.json"

# Defaults documented in docs/firmware.md (raw fixed-point values).
IMPROVED_DEFAULTS = dict(features=qref.METHOD_IMPROVED, alpha=128, gamma=230, temperature=13, mu=5, nu=128,
                         shaping=26)
SIMPLIFIED_DEFAULTS = dict(features=qref.METHOD_SIMPLIFIED, alpha=205, gamma=230, temperature=115, mu=0, nu=0,
                           shaping=0)


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    return build_harness(tmp_path_factory.mktemp("host"))


class Harness:
    """One harness process, one command per line."""

    def __init__(self, exe: Path):
        self.p = subprocess.Popen([str(exe)], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                                  bufsize=1)

    def ask(self, line: str) -> str:
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()
        out = self.p.stdout.readline().strip()
        assert out and not out.startswith("bad"), f"harness refused {line!r}: {out!r}"
        return out

    def batch(self, lines: list[str]) -> list[str]:
        out, _ = self.p.communicate("\n".join(lines) + "\n", timeout=60)
        return out.splitlines()

    def close(self) -> None:
        if self.p.poll() is None:
            self.p.stdin.close()
            self.p.wait(timeout=10)


def config_line(cfg: qref.Config) -> str:
    return "C " + cfg.payload().hex()


def dump_of(agent: qref.Agent) -> str:
    parts = [str(agent.clock), str(agent.prng)] + [str(v) for v in agent.q] + [str(v) for v in agent.n] + \
        [str(v) for v in agent.blocked]
    return " ".join(parts)


def test_exp_table_header_matches_generator():
    text = (ROOT / "firmware" / "include" / "exp_table.h").read_text()
    body = text.split("EXP_TABLE_INIT {", 1)[1].split("}", 1)[0]
    values = [int(v) for v in body.replace("\\", " ").replace(",", " ").split()]
    assert values == qref.EXP_TABLE
    assert values[0] == 255 and values[-1] == 0


def random_config(rng: random.Random) -> qref.Config:
    w, h = rng.randint(1, 16), rng.randint(1, 16)
    return qref.Config(
        features=rng.randrange(qref.FEATURES_ALL + 1), alpha=rng.randrange(256), gamma=rng.randrange(256),
        temperature=rng.choice((1, 2, 13, 77, 256, 4000, 65535, rng.randrange(1, 65536))),
        mu=rng.choice((0, 13, 256, 65535, rng.randrange(65536))), nu=rng.choice((0, 1, 128, 255, rng.randrange(256))),
        seed=rng.randrange(65536), width=w, height=h, goal=rng.randrange(w * h), shaping=rng.randrange(256),
        q_range=rng.choice((0, 26, 255, rng.randrange(256))))


def random_value(rng: random.Random) -> int:
    return rng.choice((qref.Q_MIN, qref.Q_MAX, 0, -1, 1, rng.randrange(-32768, 32768),
                       rng.randrange(-8192, 8192)))


def test_config_refuses_unknown_feature_bits(harness):
    h = Harness(harness)
    try:
        cfg = qref.Config(features=0x20 | qref.METHOD_IMPROVED, **{k: v for k, v in IMPROVED_DEFAULTS.items()
                                                                     if k != "features"},
                          seed=1, width=4, height=4, goal=15)
        assert h.ask(config_line(cfg)) == f"nak {P.NAK_BAD_ARG}"
        cfg.features = qref.FEATURES_ALL
        assert h.ask(config_line(cfg)) == "ok"
    finally:
        h.close()


def test_random_q_start_is_seeded_and_within_range(harness):
    """FEATURE_RANDOM_Q: the Q table starts as the reference draws it, within [-q_range, q_range], and a new
    seed gives another table (the zero start stays all zeros)."""
    h = Harness(harness)
    try:
        tables = []
        for seed, features in ((5, qref.METHOD_IMPROVED | qref.FEATURE_RANDOM_Q), (6, qref.FEATURE_RANDOM_Q),
                               (5, qref.METHOD_IMPROVED)):
            cfg = qref.Config(features=features, alpha=128, gamma=230, temperature=13, mu=13, nu=128, seed=seed,
                              width=16, height=16, goal=255, shaping=77, q_range=26)
            assert h.ask(config_line(cfg)) == "ok"
            ref = qref.Agent(cfg)
            assert h.ask("D") == dump_of(ref)
            tables.append(ref.q)
        bound = 26 * qref.Q_ONE // 256
        assert all(-bound <= v <= bound for v in tables[0]) and len(set(tables[0])) > 100
        assert tables[0] != tables[1] and tables[2] == [0] * len(tables[2])
    finally:
        h.close()


@pytest.mark.parametrize("seed", range(12))
def test_random_steps_match_reference(harness, seed):
    """Many random states: every action, reward and the final tables agree with the reference."""
    rng = random.Random(seed)
    h = Harness(harness)
    lines: list[str] = []
    expected: list[str] = []
    for _ in range(4):
        cfg = random_config(rng)
        ref = qref.Agent(cfg)
        cells = cfg.width * cfg.height
        lines.append(config_line(cfg))
        expected.append("ok")
        for _ in range(rng.randrange(0, 40)):  # preset tables: random and extreme values
            c, a = rng.randrange(cells), rng.randrange(8)
            v = random_value(rng)
            ref.q[c * 8 + a] = v
            lines.append(f"Q {c} {a} {v}")
            n = rng.choice((0, 1, 2, 254, 255, rng.randrange(256)))
            ref.n[c * 8 + a] = n
            lines.append(f"N {c} {a} {n}")
            expected += ["ok", "ok"]
            if rng.random() < 0.3:
                m = rng.randrange(256)
                ref.blocked[c] = m
                lines.append(f"B {c} {m}")
                expected.append("ok")
        clock = rng.randrange(65536)
        ref.clock = clock
        lines.append(f"K {clock}")
        expected.append("ok")
        for _ in range(rng.randrange(50, 300)):
            if rng.random() < 0.05:
                mode = rng.choice((qref.MODE_LEARNING, qref.MODE_BEHAVING))
                ref.set_mode(mode)
                lines.append(f"M {mode}")
                expected.append("ok")
            if ref.mode == qref.MODE_IDLE:
                ref.set_mode(qref.MODE_LEARNING)
                lines.append(f"M {qref.MODE_LEARNING}")
                expected.append("ok")
            cell = rng.randrange(cells)
            prox = rng.choice((0, 0, rng.randrange(256), 0xFF))
            flags = rng.choice((0, 0, 0, qref.FLAG_BUMP, qref.FLAG_EPISODE_START, qref.FLAG_AT_GOAL,
                                qref.FLAG_EPISODE_END, rng.randrange(16)))
            energy = rng.choice((rng.randrange(65536), 1000, 997, 1003, 0, 65535))
            action = ref.step(cell, prox, flags, energy)
            lines.append(f"S {cell} {prox} {flags} {energy}")
            expected.append(f"{action} {ref.reward} {int(ref.rewarded)}")
        lines.append("D")
        expected.append(dump_of(ref))
    got = h.batch(lines)
    assert len(got) == len(expected), f"harness answered {len(got)} lines for {len(expected)}"
    for i, (g, e) in enumerate(zip(got, expected, strict=True)):
        assert g == e, f"line {i} ({lines[i][:60]}): C says {g[:120]!r}, reference {e[:120]!r}"


def learn_on_empty_grid(h: Harness, params: dict, episodes: int, seed: int = 1, side: int = 8):
    """The rig's episode loop against the host build; returns (greedy path cells, reference agent)."""
    world = World(side, side, (0, 0), (side - 1, side - 1))
    cfg = qref.Config(seed=seed, width=side, height=side, goal=side * side - 1, **params)
    assert h.ask(config_line(cfg)) == "ok"
    assert h.ask(f"M {qref.MODE_LEARNING}") == "ok"
    world.energy = 30000
    for _ in range(episodes):
        world.begin_episode()
        flags, steps = qref.FLAG_EPISODE_START, 0
        while True:
            if world.at_goal:
                flags |= qref.FLAG_AT_GOAL
            elif steps >= 200:
                flags |= qref.FLAG_EPISODE_END
            action = int(h.ask(f"S {world.index(world.pos)} {world.proximity()} {flags} {world.energy}").split()[0])
            if action == qref.ACTION_NONE:
                break
            result = world.step(action)
            steps += 1
            flags = qref.FLAG_BUMP if result.bump else 0
    # greedy (BEHAVING) run, as the rig evaluates it
    assert h.ask(f"M {qref.MODE_BEHAVING}") == "ok"
    world.begin_episode()
    path = [world.index(world.pos)]
    flags = qref.FLAG_EPISODE_START
    for _ in range(4 * side):
        if world.at_goal:
            break
        action = int(h.ask(f"S {world.index(world.pos)} {world.proximity()} {flags} {world.energy}").split()[0])
        world.step(action)
        flags = 0
        path.append(world.index(world.pos))
    return path, world


# Phi(s) = shaping * (dmax - dist(s, goal)), F = gamma Phi(s') - Phi(s) (docs/firmware.md "Sparse reward"):
# Chebyshev dist with dmax = max(w, h) - 1, or Manhattan with dmax = w + h - 2 (FEATURE_MANHATTAN).
def documented_shaping(manhattan: bool, w: int, h: int, goal: tuple, s: tuple, s2: tuple, shaping: float,
                       gamma: float) -> float:
    def dist(a):
        dr, dc = abs(a[0] - goal[0]), abs(a[1] - goal[1])
        return dr + dc if manhattan else max(dr, dc)
    dmax = w + h - 2 if manhattan else max(w, h) - 1
    return gamma * shaping * (dmax - dist(s2)) - shaping * (dmax - dist(s))


# 10x10, goal at (0, 7), the start (7, 0) on its diagonal: in the world's 8 moves only north-east is on a
# shortest path; north and east leave the Chebyshev distance at 7 (a "sideways" move) but lower the
# Manhattan one from 14 to 13.
DIAGONAL_MOVES = {"north-east": (6, 1), "north": (6, 0), "east": (7, 1), "south": (8, 0)}


@pytest.mark.parametrize("manhattan", [False, True], ids=["chebyshev", "manhattan"])
def test_shaping_on_a_diagonal_goal_has_the_documented_sign_and_size(harness, manhattan):
    """One learning move from the start to each neighbour, Q at zero, no base reward: the move's new
    Q(s, a) = alpha * F (there is no future value yet), F the documented shaping term."""
    w = h_ = 10
    goal, start = (0, 7), (7, 0)
    got = {}
    for name, nxt in DIAGONAL_MOVES.items():
        h = Harness(harness)
        try:
            features = qref.METHOD_IMPROVED | (qref.FEATURE_MANHATTAN if manhattan else 0)
            cfg = qref.Config(**{**IMPROVED_DEFAULTS, "features": features}, seed=3, width=w, height=h_,
                              goal=goal[0] * w + goal[1])
            assert h.ask(config_line(cfg)) == "ok"
            assert h.ask(f"M {qref.MODE_LEARNING}") == "ok"
            a = int(h.ask(f"S {start[0] * w} 0 {qref.FLAG_EPISODE_START} 1000").split()[0])
            assert h.ask(f"S {nxt[0] * w + nxt[1]} 0 0 999") .split()[1:] == ["0", "1"]  # R = 0, delivered
            q = [int(v) for v in h.ask("D").split()[2:]][start[0] * w * 8 + a]
        finally:
            h.close()
        f = documented_shaping(manhattan, w, h_, goal, start, nxt, IMPROVED_DEFAULTS["shaping"] / 256,
                               IMPROVED_DEFAULTS["gamma"] / 256)
        expected = IMPROVED_DEFAULTS["alpha"] / 256 * f * qref.Q_ONE
        assert abs(q - expected) <= 4, (name, q, expected)  # fixed point: each product rounded toward zero
        got[name] = q
    assert got["north-east"] > 0 and got["south"] < 0
    if manhattan:  # north and east count as progress, less than the diagonal
        assert 0 < got["north"] == got["east"] < got["north-east"]
    else:  # north and east are sideways: penalised, as every move off the shortest path
        assert got["north"] == got["east"] < 0


def test_manhattan_potential_changes_only_the_shaping(harness):
    """The bit means nothing without FEATURE_SHAPING: the same steps and tables with and without it."""
    dumps = []
    for features in (qref.FEATURE_DIRECTED | qref.FEATURE_MASK,
                     qref.FEATURE_DIRECTED | qref.FEATURE_MASK | qref.FEATURE_MANHATTAN):
        h = Harness(harness)
        try:
            path, _ = learn_on_empty_grid(h, {**IMPROVED_DEFAULTS, "features": features}, episodes=20)
            dumps.append((path, h.ask("D")))
        finally:
            h.close()
    assert dumps[0] == dumps[1]


MANHATTAN_DEFAULTS = {**IMPROVED_DEFAULTS, "features": qref.METHOD_IMPROVED | qref.FEATURE_MANHATTAN}


@pytest.mark.parametrize("params", [IMPROVED_DEFAULTS, SIMPLIFIED_DEFAULTS, MANHATTAN_DEFAULTS],
                         ids=["improved", "simplified", "improved-manhattan"])
def test_learning_finds_a_shortest_path_on_an_empty_grid(harness, params):
    h = Harness(harness)
    try:
        path, world = learn_on_empty_grid(h, params, episodes=300)
    finally:
        h.close()
    assert world.at_goal, f"greedy policy does not reach the goal: {path}"
    assert len(path) - 1 == world.shortest_path_length(), f"greedy path {path} is not a shortest path"


def load_vectors() -> list[dict]:
    return json.loads(VECTORS.read_text())["vectors"]


def test_vectors_are_current(tmp_path):
    out = tmp_path / "frames.json"
    subprocess.run(["python3", str(ROOT / "tests" / "vectors" / "gen_frames.py"), str(out)], check=True)
    assert json.loads(out.read_text()) == json.loads(VECTORS.read_text()), \
        "tests/vectors/frames.json is stale: run tests/vectors/gen_frames.py"


def test_vectors_parse_and_build(harness):
    vectors = load_vectors()
    assert sum(v["kind"] == "valid" for v in vectors) >= 20 and sum(v["kind"] == "corrupt" for v in vectors) >= 15
    h = Harness(harness)
    try:
        for v in vectors:
            # each vector from a clean parser state: a timeout drops whatever an earlier vector left
            h.p.stdin.write("T\n")
            h.p.stdin.flush()
            h.p.stdout.readline()
            h.p.stdin.write(f"F {v['bytes']}\n")
            h.p.stdin.flush()
            events = []
            while (line := h.p.stdout.readline().strip()) != "end":
                events.append(line)
            if v["kind"] == "valid":
                assert events == [f"frame {v['type']} {v['seq']} {v['payload']}".strip()], v["name"]
                built = h.ask(f"P {v['type']} {v['seq']} {v['payload']}")
                assert built == v["bytes"], f"{v['name']}: built {built}, expected {v['bytes']}"
                # and the Python side agrees on the decoding
                assert P.decode_frame(bytes.fromhex(v["bytes"])) == P.Frame(v["type"], v["seq"],
                                                                            bytes.fromhex(v["payload"]))
            else:
                assert not any(e.startswith("frame") for e in events), f"{v['name']} was accepted: {events}"
                reason = getattr(P, f"NAK_{v['reason']}")
                if reason == P.NAK_TRUNCATED:
                    assert events == [], f"{v['name']}: {events}"
                    assert h.ask("T").split()[:2] == ["error", str(P.NAK_TRUNCATED)], v["name"]
                else:
                    assert events and events[0].split()[:2] == ["error", str(reason)], f"{v['name']}: {events}"
    finally:
        h.close()


def test_stream_resynchronises_after_garbage(harness):
    h = Harness(harness)
    try:
        good = P.encode_frame(P.T_HELLO, 3)
        out = [line.strip() for line in h.batch([f"F {(bytes([0x00, 0x13]) + good + bytes([0x7E, 0x7E]) + good).hex()}"])]
    finally:
        h.close()
    # garbage skipped; then SOF, LEN = 0x7E (too long, but itself a SOF) twice -> BAD_LEN twice, exactly as
    # rig.board.protocol.FrameDecoder reports it, and the frame after them is still found
    assert out == ["frame 1 3", f"error {P.NAK_BAD_LEN} 0 0", f"error {P.NAK_BAD_LEN} 0 0", "frame 1 3", "end"]
