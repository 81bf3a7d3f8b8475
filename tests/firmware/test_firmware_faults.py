"""Four faults a reviewer found by reading the firmware, each pinned by a test that failed on the image (and
the sources) before the fix (issue 26):

- a refused CONFIG changes nothing: table size, layout, parameters (host build), the cells a SENSOR may
  name, the heading (released image);
- a statistics record the EEPROM cannot deliver at boot is not "erased": its EEPROM copy is kept;
- a LOAD whose newer slot fails its CRC and whose older header then cannot be read leaves the table as it was;
- the 1 ms tick keeps its period (922 machine cycles) on average while the UART interrupt delays it.

The EEPROM faults are the emulated 24C256's injected NACK (`probe.eeprom_refuse`, docs/emulator.md); the
tick is timed with the board's cycle clock, its counter found in the map of a rebuild of the image.
Expected values come from docs/protocol.md, docs/eeprom-layout.md and docs/firmware.md.
"""

from __future__ import annotations

import re
import shutil
import struct
import subprocess
from pathlib import Path

import pytest

import rig.board.protocol as P
from rig.board import link as L
from rig.world.grid import World
from tests.support import qref
from tests.support.episodes import learning_episodes
from tests.support.firmware_host import build_harness

ROOT = Path(__file__).resolve().parents[2]

IMAGE = ROOT / "firmware" / "robot.ihx"
# docs/eeprom-layout.md
STATS_ADDR, STATS_LEN, ST_OFF_EPISODES = 0x0040, 48, 0
SLOT_A_ADDR, SLOT_B_ADDR, SLOT_HEADER_LEN, SLOT_BYTES_PER_CELL = 0x0100, 0x2100, 16, 25
# docs/firmware.md, "The executive": timer 0 ticks every 922 machine cycles
TICK_CYCLES = 922
ENERGY = 30000


def config(side: int, goal: int, features: int = P.METHOD_IMPROVED, seed: int = 5) -> P.Config:
    return P.Config(features, alpha=0.5, gamma=0.9, temperature=0.05, mu=0.05, nu=0.5, seed=seed, width=side,
                    height=side, goal=goal, shaping=0.3)


# ----- a refused CONFIG changes nothing -----

@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    return build_harness(tmp_path_factory.mktemp("host"))


def dump_of(agent: qref.Agent) -> str:
    """The harness's D line for the reference agent: clock, PRNG, then Q, n and blocked of every cell."""
    return " ".join(str(v) for v in [agent.clock, agent.prng, *agent.q, *agent.n, *agent.blocked])


def test_a_refused_config_keeps_table_size_layout_and_parameters(harness):
    """CONFIG 4x4, a few learning steps, then CONFIG 8x8 with goal 200 (outside the 64 cells): NAK BAD_ARG and
    the agent is the 4x4 one it was, its 16 cells laid out as before; the next steps agree with the reference
    that never saw the refused CONFIG."""
    small = qref.Config(qref.METHOD_IMPROVED, 128, 230, 13, 13, 128, 9, 4, 4, 15, 77)
    refused = qref.Config(qref.METHOD_IMPROVED | qref.FEATURE_RANDOM_Q, 200, 100, 40, 13, 128, 3, 8, 8, 200, 77,
                          q_range=40)
    ref = qref.Agent(small)
    ref.set_mode(qref.MODE_LEARNING)
    world = World(4, 4, (0, 0), (3, 3), energy=ENERGY)
    lines = ["C " + small.payload().hex(), f"M {qref.MODE_LEARNING}"]
    expected = ["ok", "ok"]

    flags = [P.FLAG_EPISODE_START]

    def steps(n: int) -> None:
        for _ in range(n):
            cell, prox = world.index(world.pos), world.proximity()
            if world.at_goal:
                flags[0] |= P.FLAG_AT_GOAL
            action = ref.step(cell, prox, flags[0], world.energy)
            lines.append(f"S {cell} {prox} {flags[0]} {world.energy}")
            expected.append(f"{action} {ref.reward} {int(ref.rewarded)}")
            if action == P.ACTION_NONE:
                world.begin_episode()
                flags[0] = P.FLAG_EPISODE_START
            else:
                flags[0] = P.FLAG_BUMP if world.step(action).bump else 0

    world.begin_episode()
    steps(12)
    lines.append("D")
    expected.append(dump_of(ref))
    lines.append("C " + refused.payload().hex())
    expected.append(f"nak {P.NAK_BAD_ARG}")
    lines.append("D")                        # the same 16 cells, the same tables, clock and PRNG
    expected.append(dump_of(ref))
    steps(12)                                # the episode goes on with the 4x4 layout and parameters
    lines.append("D")
    expected.append(dump_of(ref))
    out, _ = subprocess.Popen([str(harness)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True).communicate("\n".join(lines) + "\n", timeout=60)
    got = out.splitlines()
    assert len(got) == len(expected)
    for i, (line, g, e) in enumerate(zip(lines, got, expected, strict=True)):
        assert g == e, f"answer {i} to {line[:40]!r}: {g[:120]!r}, expected {e[:120]!r}"


def open_board(tmp_path=None, seed=1):
    port = L.open_port(L.emu_url(IMAGE, None if tmp_path is None else tmp_path / "ee.bin", seed=seed), 57600)
    link = L.RobotLink(port)
    link.wait_boot()
    return link


def nak_reason(call) -> int:
    with pytest.raises(L.NakError) as e:
        call()
    return e.value.reason


def test_a_refused_config_keeps_the_cells_and_the_heading_on_the_board():
    """On the image: after CONFIG 4x4 and a move east, a refused CONFIG 8x8 (goal 200) leaves SENSOR frames
    for cells 16..63 refused (BAD_ARG), Q_READ limited to the 16 cells, and the heading east: the next move,
    south, turns by two 45-degree increments (left +16, right -16 half-steps, then 40 forward each:
    docs/protocol.md, Motion), not by four from north."""
    link = open_board()
    try:
        link.configure(config(4, 15, features=P.METHOD_IMPROVED))
        link.stop()                          # BEHAVING: greedy among the allowed actions, nothing learnt
        only = lambda action: 0xFF & ~(1 << action)  # noqa: E731  proximity: every other neighbour blocked
        assert link.sensor(0, only(2), P.FLAG_EPISODE_START, ENERGY).action == 2   # east, heading east
        assert nak_reason(lambda: link.configure(config(8, 200))) == P.NAK_BAD_ARG
        for cell in (16, 40, 63):
            assert nak_reason(lambda c=cell: link.sensor(c, 0, 0, ENERGY)) == P.NAK_BAD_ARG, f"cell {cell}"
        assert nak_reason(lambda: link.q_read(16 * P.N_ACTIONS * 2, 16)) == P.NAK_BAD_ARG
        before = link.port.probe.motor_steps()
        assert link.sensor(1, only(4), 0, ENERGY).action == 4                      # south
        after = link.port.probe.motor_steps()
        assert (after[0] - before[0], after[1] - before[1]) == (2 * 8 + 40, -2 * 8 + 40)
    finally:
        link.close()


# ----- the boot's statistics read fails: the EEPROM copy is kept -----



def test_a_failed_statistics_read_at_boot_keeps_the_eeprom_copy(tmp_path):
    """Three episodes are in the EEPROM's statistics record; the board resets while the EEPROM does not
    acknowledge the record's addresses; once it answers again, an episode ends (a flush): the record in the
    EEPROM is still the one of the three episodes (it was not taken for erased and zeroed), and STATS says so."""
    link = open_board(tmp_path)
    try:
        probe = link.port.probe
        link.configure(config(4, 15))
        link.start()
        world = World(4, 4, (0, 0), (3, 3), energy=ENERGY)
        learning_episodes(link, world, 3, 25, ENERGY)
        saved = probe.eeprom_image()[STATS_ADDR:STATS_ADDR + STATS_LEN]
        assert struct.unpack_from("<H", saved, ST_OFF_EPISODES)[0] == 3
        probe.eeprom_refuse(STATS_ADDR, STATS_ADDR + STATS_LEN)
        link.port.dtr = True                 # reset: the boot reads the record and gets a NACK
        link.port.dtr = False
        link.wait_boot()
        assert probe.eeprom_refusals() >= 1, "the boot did not read the statistics: the test proves nothing"
        probe.eeprom_refuse(0, 0)            # the EEPROM answers again
        link.configure(config(4, 15))
        link.start()
        learning_episodes(link, world, 1, 25, ENERGY)    # its end flushes the statistics
        assert probe.eeprom_image()[STATS_ADDR:STATS_ADDR + STATS_LEN] == saved
        assert link.stats() == saved
        learning_episodes(link, world, 1, 25, ENERGY)    # from now on the episodes count on top of the kept record
        assert struct.unpack_from("<H", link.stats(), ST_OFF_EPISODES)[0] == 4
        assert probe.eeprom_image()[STATS_ADDR:STATS_ADDR + STATS_LEN] == link.stats()
    finally:
        link.close()


# ----- LOAD: a corrupt newer slot, then the older header unreadable -----

def test_a_failed_load_leaves_the_table_as_it_was():
    """SAVE (slot A, generation 1), learn, SAVE (slot B, 2), learn more; a byte of slot B's data is flipped
    (EE_WRITE) and the EEPROM refuses the second read of slot A's header: LOAD answers EEPROM_FAIL and the
    policy image (Q, visit counts, blocked masks) is the one before the LOAD, byte for byte. Once the EEPROM
    answers, LOAD falls back to slot A and brings its table back."""
    side = 4
    image_len = side * side * SLOT_BYTES_PER_CELL
    link = open_board()
    try:
        probe = link.port.probe
        link.configure(config(side, side * side - 1))
        link.start()
        world = World(side, side, (0, 0), (side - 1, side - 1), energy=ENERGY)
        learning_episodes(link, world, 2, 25, ENERGY)
        assert link.save() == L.SlotReply(0, 1)
        table_a = probe.read_xram(0, image_len)
        link.start()
        learning_episodes(link, world, 2, 25, ENERGY)
        assert link.save() == L.SlotReply(1, 2)
        link.start()
        learning_episodes(link, world, 2, 25, ENERGY)
        link.stop()
        live = probe.read_xram(0, image_len)
        assert live != table_a
        data_b = SLOT_B_ADDR + SLOT_HEADER_LEN + 100
        link.ee_write(data_b, bytes([link.ee_read(data_b, 1)[0] ^ 0x01]))
        # LOAD reads both generations first (slot A's header: 1st selection), then slot B (CRC fails), then
        # slot A's header again (2nd selection): that one is refused
        probe.eeprom_refuse(SLOT_A_ADDR, SLOT_A_ADDR + SLOT_HEADER_LEN, after=1, times=1)
        assert nak_reason(link.load) == P.NAK_EEPROM_FAIL
        assert probe.eeprom_refusals() == 1
        assert probe.read_xram(0, image_len) == live, "the refused LOAD changed the table"
        assert link.load() == L.SlotReply(0, 1)
        assert probe.read_xram(0, image_len) == table_a
    finally:
        link.close()


# ----- the tick under UART load -----

@pytest.fixture(scope="module")
def image_symbols(tmp_path_factory):
    """Addresses of the image's symbols: the map of a rebuild that is byte-identical to the image."""
    if shutil.which("sdcc") is None:
        pytest.skip("SDCC not installed")
    build = tmp_path_factory.mktemp("fw") / "build"
    r = subprocess.run(["make", "-C", str(ROOT / "firmware"), f"BUILD={build}"], capture_output=True, text=True)
    assert r.returncode == 0, f"firmware build failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    assert (build / "robot.ihx").read_bytes() == IMAGE.read_bytes(), "firmware/robot.ihx is not its sources' build"
    return {m.group(2): int(m.group(1), 16)
            for m in re.finditer(r"^\s+([0-9A-F]{8})\s+(_\w+)\s", (build / "robot.map").read_text(), re.M)}


def next_tick_edge(board, tick_addr: int) -> tuple[int, int]:
    """Run the board until tick_ms changes; (the board cycle then, the new tick_ms)."""
    iram = board.core.iram
    value = lambda: int(iram[tick_addr]) | int(iram[tick_addr + 1]) << 8  # noqa: E731
    start = value()
    for _ in range(4 * TICK_CYCLES):
        board.advance_to(board.cycles + 1)
        if value() != start:
            return board.cycles, value()
    raise AssertionError("tick_ms did not change within four tick periods")


@pytest.mark.sdcc
@pytest.mark.parametrize("load", ["idle", "uart"])
def test_the_tick_keeps_its_period_under_uart_load(image_symbols, load):
    """Timer 0's 1 ms tick averages 922 machine cycles over 2000 ticks (docs/firmware.md), idle and while
    57600-baud traffic (a byte every 160 machine cycles) keeps the serial interrupt, of the same priority, busy:
    a tick the serial interrupt delays must not lose that delay. The edges are timed with the board's cycle
    clock; an edge's jitter (the interrupt latency, tens of cycles) is a few hundredths of a cycle per tick."""
    from emulator.board import Board

    ticks = 2000
    tick_addr = image_symbols["_tick_ms"]
    board = Board(str(IMAGE), seed=3)
    board.run_for(0.2)                       # boot done, BOOT sent
    board.received()
    t0, n0 = next_tick_edge(board, tick_addr)
    if load == "uart":
        # bytes back to back at 57600 baud (one every 160 machine cycles: some 5.8 serial interrupts per tick);
        # zeros, which the frame parser skips without an answer
        byte_cycles = 10 * board.clock_hz // 12 // 57600
        board.send(bytes((ticks - 20) * TICK_CYCLES // byte_cycles))
    board.advance_to(t0 + (ticks - 1) * TICK_CYCLES)
    t1, n1 = next_tick_edge(board, tick_addr)
    assert board.received() == b"" and board.core.rx_lost == 0
    period = (t1 - t0) / ((n1 - n0) & 0xFFFF)
    print(f"{load}: {(n1 - n0) & 0xFFFF} ticks, {period:.3f} machine cycles each")
    assert abs(period - TICK_CYCLES) < 0.1, f"tick period {period:.3f} machine cycles, expected {TICK_CYCLES}"
