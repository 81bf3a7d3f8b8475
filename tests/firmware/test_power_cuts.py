"""Power cut at every I2C byte boundary of a full SAVE, and at a sample of cycles inside the EEPROM's write
cycles (tWR): after power-on, CONFIG and LOAD, the robot has either the previous policy or the new one,
intact (slot, generation and every Q byte), never a mix.

The board is deterministic: a dry run records the cycle at which each byte on the EEPROM's bus ended
(`probe.record_i2c_bytes`) and where the bus went quiet for a write cycle; each cut point then replays the
same commands from power-on and cuts the power `offset` cycles after that SAVE began (`probe.cut_power_at`).
The figures (cut points, outcomes) are printed: run with -s to see them. The released image with a 2x2
grid keeps the SAVE short (every boundary is replayed from power-on); the phases are those of any grid.
"""

from __future__ import annotations

from collections import Counter

import pytest

import rig.board.protocol as P
from rig.board import link as L
from rig.world.grid import World
from tests.support.episodes import learning_episodes

ROOT = __import__("pathlib").Path(__file__).resolve().parents[2]
IMAGE = ROOT / "firmware" / "robot.ihx"
SIDE = 2   # 4 cells: a 100-byte policy image: a data page, then the header page that commits it
CHUNKS = 6  # the cut points are spread over this many test cases (pytest -n runs them side by side)
CONFIG = P.Config(P.METHOD_IMPROVED, alpha=0.5, gamma=0.9, temperature=0.05, mu=0.05, nu=0.5, seed=11,
                  width=SIDE, height=SIDE, goal=SIDE * SIDE - 1, shaping=0.3)
ENERGY = 30000
STEP_LIMIT = 30
WRITE_CYCLE_GAP = 2000   # machine cycles without a bus byte: the chip is in its write cycle (tWR = 4608)
SAMPLES_PER_WRITE_CYCLE = 8
SAVE_TIMEOUT_S = 0.5     # the SAVE under test is cut: do not wait long for its answer




def q_table(link: L.RobotLink) -> bytes:
    return link.q_read(0, SIDE * SIDE * P.N_ACTIONS * 2)


def up_to_the_save(cut_offset: int | None = None):
    """Power-on, learn, SAVE (the previous policy), learn more; then the SAVE under test, cut
    cut_offset cycles after it starts (None: not cut). Returns (link, facts)."""
    link = L.RobotLink(L.open_port(L.emu_url(IMAGE, None, seed=2), 57600))
    link.wait_boot()
    link.configure(CONFIG)
    link.start()
    world = World(SIDE, SIDE, (0, 0), (SIDE - 1, SIDE - 1), energy=ENERGY)
    learning_episodes(link, world, 2, STEP_LIMIT, ENERGY)
    previous = link.save()
    q_previous = q_table(link)
    link.start()
    learning_episodes(link, world, 2, STEP_LIMIT, ENERGY)
    link.stop()
    q_new = q_table(link)
    start = link.port.probe.cycles
    facts = {"previous": previous, "q_previous": q_previous, "q_new": q_new, "start": start}
    if cut_offset is None:
        link.port.probe.record_i2c_bytes()
        facts["new"] = link.save()
        facts["end"] = link.port.probe.cycles
        facts["byte_ends"] = link.port.probe.i2c_byte_ends()
        link.port.probe.record_i2c_bytes(False)
    else:
        link.port.probe.cut_power_at(start + cut_offset)
        try:
            facts["answer"] = link.command(P.T_SAVE, timeout_s=SAVE_TIMEOUT_S)
        except L.LinkError:
            facts["answer"] = None
    return link, facts


def cut_points(dry: dict) -> tuple[list[int], list[int]]:
    """Offsets from the SAVE's start: every byte boundary, and samples inside each write cycle."""
    start, ends = dry["start"], [c for c in dry["byte_ends"] if c >= dry["start"]]
    boundaries = [c - start for c in ends]
    inside = []
    for a, b in zip([start, *ends], [*ends, dry["end"]], strict=True):
        if b - a > WRITE_CYCLE_GAP:
            inside += [a - start + (b - a) * (k + 1) // (SAMPLES_PER_WRITE_CYCLE + 1)
                       for k in range(SAMPLES_PER_WRITE_CYCLE)]
    return boundaries, inside


def after_power_on(link: L.RobotLink) -> tuple[L.SlotReply, bytes]:
    link.port.rts = False
    link.discard_input()
    link.port.rts = True
    boot = link.wait_boot()
    assert boot.payload[2] == P.RESET_POWER_ON
    link.configure(CONFIG)
    return link.load(), q_table(link)


@pytest.fixture(scope="module")
def dry():
    link, facts = up_to_the_save()
    try:
        new = facts["new"]
        assert new.slot != facts["previous"].slot and new.generation == facts["previous"].generation + 1
        assert facts["q_new"] != facts["q_previous"], "learning changed nothing: the test would prove nothing"
        loaded, q = after_power_on(link)   # the uncut SAVE: LOAD gives the new policy
        assert (loaded.slot, loaded.generation, q) == (new.slot, new.generation, facts["q_new"])
    finally:
        link.close()
    return facts


@pytest.mark.slow
@pytest.mark.parametrize("chunk", range(CHUNKS))
def test_power_cut_anywhere_in_a_save_keeps_the_previous_or_the_new_policy(dry, chunk):
    new = dry["new"]
    boundaries, inside = cut_points(dry)
    # statistics record (48 B) + data page (52 B) + header page (64 B), each with device and address bytes
    assert len(boundaries) > 48 + 52 + 64, f"only {len(boundaries)} bus bytes in a SAVE"
    assert len(inside) >= 3 * SAMPLES_PER_WRITE_CYCLE, "fewer write cycles than pages written"
    outcomes: Counter[str] = Counter()
    mixes = []
    for kind, offsets in (("byte boundary", boundaries[chunk::CHUNKS]), ("inside tWR", inside[chunk::CHUNKS])):
        for off in offsets:
            link, cut = up_to_the_save(off)
            try:
                assert cut["start"] == dry["start"], "the replay is not deterministic"
                loaded, q = after_power_on(link)
            finally:
                link.close()
            if (loaded.slot, loaded.generation, q) == (dry["previous"].slot, dry["previous"].generation,
                                                       dry["q_previous"]):
                outcome = "previous"
            elif (loaded.slot, loaded.generation, q) == (new.slot, new.generation, dry["q_new"]):
                outcome = "new"
            else:
                outcome = "mix"
                mixes.append((kind, off, loaded))
            outcomes[kind, outcome] += 1
    print(f"\npower cuts, part {chunk + 1}/{CHUNKS} of a SAVE of {dry['end'] - dry['start']} cycles "
          f"({len(boundaries)} byte boundaries, {len(inside)} points inside write cycles in all): "
          + ", ".join(f"{k[0]} -> {k[1]}: {n}" for k, n in sorted(outcomes.items())))
    assert not mixes, f"{len(mixes)} cut(s) left neither policy: {mixes[:5]}"
    assert outcomes["byte boundary", "previous"] and outcomes["byte boundary", "new"] + outcomes[
        "inside tWR", "new"], "every cut gave the same policy: the cut points missed the commit"
