"""The released image on the project's emulator (emu:// link, docs/emulator.md), driven like the rig drives it:

- a learning run on an 8x8 empty grid with the documented defaults ends with a greedy (STOP) policy that is a
  shortest path; every SENSOR ACK's step_cycles stays within the 3 ms budget (2764 machine cycles); the
  stepper coils only ever see legal half-step sequences and the deepest stack keeps 16 bytes spare;
- SAVE, more learning, a power cut in the middle of the next SAVE, power on, CONFIG, LOAD: the earlier
  policy comes back byte for byte (Q table read with Q_READ before and after).
"""

from __future__ import annotations

import pytest

import rig.board.protocol as P
from rig.board import link as L
from rig.board.mcu import STEP_BUDGET_CYCLES
from rig.world.grid import World

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
IMAGE = ROOT / "firmware" / "robot.ihx"
SIDE = 8
IRAM_TOP = 0xFF
MIN_STACK_HEADROOM = 16
STEP_LIMIT = 200
ENERGY_FULL = 30000
DEFAULTS = P.Config(P.METHOD_IMPROVED, alpha=0.5, gamma=0.9, temperature=0.05, mu=0.02, nu=0.5, seed=7,
                    width=SIDE, height=SIDE, goal=SIDE * SIDE - 1, shaping=0.1)


def open_board(tmp_path, name="ee.bin"):
    port = L.open_port(L.emu_url(IMAGE, tmp_path / name, seed=1), 57600)
    link = L.RobotLink(port)
    assert link.port.probe is not None, "emu:// link without a probe"
    boot = link.wait_boot()
    return link, boot


def run_episode(link: L.RobotLink, world: World, check=None) -> int:
    """One learning episode driven as the rig drives it; check(cell, proximity, flags, energy, reply, steps)
    sees every SENSOR exchange. Returns the worst step_cycles seen."""
    world.begin_episode()
    flags, steps, worst = P.FLAG_EPISODE_START, 0, 0
    while True:
        if world.at_goal:
            flags |= P.FLAG_AT_GOAL
        elif steps >= STEP_LIMIT:
            flags |= P.FLAG_EPISODE_END
        cell, prox, energy = world.index(world.pos), world.proximity(), world.energy
        reply = link.sensor(cell, prox, flags, energy)
        worst = max(worst, reply.step_cycles)
        if check is not None:
            check(cell, prox, flags, energy, reply, steps)
        if reply.action == P.ACTION_NONE:
            return worst
        result = world.step(reply.action)
        steps += 1
        flags = P.FLAG_BUMP if result.bump else 0
        if world.energy < ENERGY_FULL // 2:
            world.energy = ENERGY_FULL  # the rig's battery swap: not part of these tests


def episodes(link: L.RobotLink, world: World, n: int) -> int:
    """n learning episodes; returns the worst step_cycles seen."""

    def learning(cell, prox, flags, energy, reply, steps):
        if reply.action != P.ACTION_NONE:
            assert reply.mode == P.MODE_LEARNING

    return max(run_episode(link, world, learning) for _ in range(n))


def greedy_path(link: L.RobotLink, world: World) -> list[int]:
    link.stop()
    world.begin_episode()
    path, flags = [world.index(world.pos)], P.FLAG_EPISODE_START
    for _ in range(4 * SIDE):
        if world.at_goal:
            break
        reply = link.sensor(world.index(world.pos), world.proximity(), flags, world.energy)
        assert reply.mode == P.MODE_BEHAVING
        world.step(reply.action)
        flags = 0
        path.append(world.index(world.pos))
    return path


def q_image(link: L.RobotLink) -> bytes:
    return link.q_read(0, SIDE * SIDE * P.N_ACTIONS * 2)


@pytest.fixture(scope="module")
def learning_run(tmp_path_factory):
    """One learning run (120 episodes, documented defaults) shared by the tests below."""
    link, boot = open_board(tmp_path_factory.mktemp("learning"))
    try:
        assert boot.payload[2] == P.RESET_POWER_ON
        link.configure(DEFAULTS)
        link.start()
        world = World(SIDE, SIDE, (0, 0), (SIDE - 1, SIDE - 1), energy=ENERGY_FULL)
        worst = episodes(link, world, 120)
        path = greedy_path(link, world)
        facts = {
            "worst": worst, "path": path, "at_goal": world.at_goal, "shortest": world.shortest_path_length(),
            "faults": link.port.probe.motor_faults(), "max_sp": link.port.probe.max_sp(),
            "probe_q": link.port.probe.read_xram(0, SIDE * SIDE * P.N_ACTIONS * 2), "q_read": q_image(link),
        }
        print(f"worst step_cycles {worst}, deepest SP 0x{facts['max_sp']:02X}")
        return facts
    finally:
        link.close()


@pytest.mark.slow
def test_learning_run_finds_a_shortest_path(learning_run):
    run = learning_run
    assert run["at_goal"] and len(run["path"]) - 1 == run["shortest"], f"greedy path {run['path']}"
    assert run["faults"] == [], run["faults"][:3]
    assert IRAM_TOP - run["max_sp"] >= MIN_STACK_HEADROOM, f"stack reached 0x{run['max_sp']:02X}"
    # the Q table the rig reads through the probe is the one Q_READ returns
    assert run["probe_q"] == run["q_read"]


@pytest.mark.slow
def test_every_learning_step_within_the_3ms_budget(learning_run):
    assert learning_run["worst"] <= STEP_BUDGET_CYCLES, f"a learning step took {learning_run['worst']} machine cycles"


@pytest.mark.slow
def test_power_cut_during_save_keeps_the_previous_policy(tmp_path):
    link, _ = open_board(tmp_path)
    try:
        link.configure(DEFAULTS)
        link.start()
        world = World(SIDE, SIDE, (0, 0), (SIDE - 1, SIDE - 1), energy=ENERGY_FULL)
        episodes(link, world, 10)
        first = link.save()
        link.start()
        episodes(link, world, 5)
        t0 = link.port.probe.cycles
        second = link.save()                  # the policy that must survive
        save_cycles = link.port.probe.cycles - t0
        assert second.slot != first.slot and second.generation == first.generation + 1
        kept_q = q_image(link)
        link.start()
        episodes(link, world, 5)
        assert q_image(link) != kept_q, "the policy did not change: the test would prove nothing"
        # the next SAVE (into the first slot) loses its power half way
        link.port.probe.cut_power_at(link.port.probe.cycles + save_cycles // 2)
        with pytest.raises(L.LinkError):
            link.save()
        link.port.rts = False                 # power off, then on: a cold start
        link.port.rts = True
        boot = link.wait_boot()
        assert boot.payload[2] == P.RESET_POWER_ON
        link.configure(DEFAULTS)              # CONFIG clears the tables ...
        assert q_image(link) == bytes(len(kept_q))
        loaded = link.load()                  # ... and LOAD brings the second SAVE back
        assert (loaded.slot, loaded.generation) == (second.slot, second.generation)
        assert q_image(link) == kept_q
    finally:
        link.close()


# feature sets checked step by step: the method presets, each switch alone and the paper's random start
SWITCHES = {
    "improved": (P.METHOD_IMPROVED, 6),
    "simplified": (P.METHOD_SIMPLIFIED, 2),
    "improved-random-q": (P.METHOD_IMPROVED | P.FEATURE_RANDOM_Q, 3),
    "directed-only": (P.FEATURE_DIRECTED, 2),
    "shaping-mask": (P.FEATURE_SHAPING | P.FEATURE_MASK | P.FEATURE_RANDOM_Q, 2),
    "improved-manhattan": (P.METHOD_IMPROVED | P.FEATURE_MANHATTAN, 3),
}


@pytest.mark.parametrize("name", list(SWITCHES))
def test_image_matches_the_reference_step_by_step(tmp_path, name):
    """The image's learning step (assembly on the target) against tests/support/qref.py: same actions, rewards and,
    at the end, the same Q table, over the first episodes of a learning run, for each feature set."""
    import dataclasses

    from tests.support import qref

    features, n_episodes = SWITCHES[name]
    config = dataclasses.replace(DEFAULTS, features=features, q_range=0.1)
    link, _ = open_board(tmp_path)
    try:
        link.configure(config)
        link.start()
        cfg = qref.Config(features, 128, 230, 13, 5, 128, DEFAULTS.seed, SIDE, SIDE, SIDE * SIDE - 1,
                          P.q08(DEFAULTS.shaping), q_range=26)
        assert cfg.payload() == config.encode()
        ref = qref.Agent(cfg)
        ref.set_mode(qref.MODE_LEARNING)
        world = World(SIDE, SIDE, (0, 0), (SIDE - 1, SIDE - 1), energy=ENERGY_FULL)
        def same_as_reference(cell, prox, flags, energy, reply, steps):
            expected = ref.step(cell, prox, flags, energy)
            assert (reply.action, reply.reward) == (expected, ref.reward), f"step {steps} of an episode"

        for _ in range(n_episodes):
            run_episode(link, world, same_as_reference)
        q = q_image(link)
        got = [int.from_bytes(q[i:i + 2], "little", signed=True) for i in range(0, len(q), 2)]
        assert got == ref.q
    finally:
        link.close()


def exchange(port, raw: bytes) -> bytes:
    """Write one frame, return the bytes of the one frame that answers it (emulated time)."""
    port.write(raw)
    port.timeout = 1.0
    dec, got = P.FrameDecoder(), b""
    while True:
        data = port.read(dec.needed())
        assert data, "no answer within 1 s"
        got += data
        frames, errors = dec.feed(data)
        assert not errors, errors
        if frames:
            assert dec.pending == 0
            return got


def test_a_repeated_command_is_answered_again_not_executed_again(tmp_path):
    """docs/protocol.md "Retries": a frame with the TYPE, SEQ and CRC of the last acknowledged command gets
    the same ACK byte for byte; the SENSOR is not stepped twice, the SAVE not written twice; a corrupt frame
    in between changes nothing; the next SEQ is a new command."""
    link, _ = open_board(tmp_path)
    try:
        link.configure(DEFAULTS)
        link.start()
        port = link.port
        cells = SIDE * SIDE
        counts = lambda: sum(link.port.probe.read_xram(cells * P.N_ACTIONS * 2, cells * P.N_ACTIONS))  # noqa: E731
        sensor = P.encode_frame(P.T_SENSOR, 200, P.encode_sensor(9, 0, P.FLAG_EPISODE_START, 1000))
        first = exchange(port, sensor)
        assert P.decode_frame(first).type == P.T_ACK and counts() == 1
        again = exchange(port, sensor)
        assert again == first and counts() == 1, "the repeated SENSOR was stepped again"
        # a corrupt copy is refused (NAK BAD_CRC) and does not spoil the remembered answer
        bad = bytearray(sensor)
        bad[-1] ^= 0x40
        assert P.decode_frame(exchange(port, bytes(bad))).payload == bytes([P.T_SENSOR, P.NAK_BAD_CRC])
        assert exchange(port, sensor) == first and counts() == 1
        # the same payload under the next SEQ is a new step
        nxt = P.decode_frame(exchange(port, P.encode_frame(P.T_SENSOR, 201, P.encode_sensor(9, 0, 0, 999))))
        assert nxt.type == P.T_ACK and counts() == 2
        # SAVE: the repeat names the same slot and generation; the next SAVE writes the other slot
        save = P.encode_frame(P.T_SAVE, 202)
        s1 = exchange(port, save)
        assert exchange(port, save) == s1
        s2 = P.decode_frame(exchange(port, P.encode_frame(P.T_SAVE, 203)))
        gen1 = int.from_bytes(P.decode_frame(s1).payload[2:4], "little")
        assert int.from_bytes(s2.payload[2:4], "little") == gen1 + 1
        # a refused command is not remembered: its repeat is judged again (and refused again)
        bad_arg = P.encode_frame(P.T_Q_READ, 204, bytes([0, 0, 0]))
        r1 = exchange(port, bad_arg)
        assert P.decode_frame(r1).payload == bytes([P.T_Q_READ, P.NAK_BAD_ARG]) and exchange(port, bad_arg) == r1
        # after a reset nothing is remembered: the same SENSOR frame is a first step again
        port.dtr = True
        port.dtr = False
        link.wait_boot()
        link.configure(DEFAULTS)
        link.start()
        assert P.decode_frame(exchange(port, sensor)).type == P.T_ACK and counts() == 1
    finally:
        link.close()
