"""The rig's EEPROM decoders (rig/board/eeprom_layout.py) on records built here byte by byte from
docs/eeprom-layout.md: the statistics record, its ring, the policy slot and its validity rules, the wrapped
counts, the generation compare. The CRC is computed here (CRC-16/CCITT-FALSE from its definition)."""

from __future__ import annotations

import struct

import pytest

from rig.board.eeprom_layout import PolicySlot, Stats, as_recorded, newer_generation


def crc(data: bytes) -> int:
    value = 0xFFFF
    for byte in data:
        value ^= byte << 8
        for _ in range(8):
            value = ((value << 1) ^ 0x1021) & 0xFFFF if value & 0x8000 else (value << 1) & 0xFFFF
    return value


# ---- the statistics record: 48 bytes, counts at 0..13, ring[16] u16 at 14, CRC over 0..45 at 46 --------

def stats_record(episodes=4, steps=70000, collisions=3, goals=2, reward_sum=-1, head=3, count=3,
                 ring=(9, 8, 7), good_crc=True) -> bytes:
    raw = bytearray(48)
    raw[0:2] = episodes.to_bytes(2, "little")
    raw[2:6] = steps.to_bytes(4, "little")
    raw[6:8] = collisions.to_bytes(2, "little")
    raw[8:10] = goals.to_bytes(2, "little")
    raw[10:12] = reward_sum.to_bytes(2, "little", signed=True)
    raw[12], raw[13] = head, count
    for i, v in enumerate(ring):
        raw[14 + 2 * i:16 + 2 * i] = v.to_bytes(2, "little")
    c = crc(bytes(raw[:46]))
    raw[46:48] = (c if good_crc else c ^ 0x0100).to_bytes(2, "little")
    return bytes(raw)


def test_a_statistics_record_decodes_field_by_field():
    s = Stats.decode(stats_record())
    assert (s.episodes, s.steps, s.collisions, s.goals, s.reward_sum) == (4, 70000, 3, 2, -1)
    assert (s.ring_head, s.ring_count) == (3, 3)
    assert s.ring == (9, 8, 7) + (0,) * 13
    assert s.crc_ok


def test_a_bad_crc_is_reported_not_hidden():
    assert not Stats.decode(stats_record(good_crc=False)).crc_ok
    raw = bytearray(stats_record())
    raw[45] ^= 0x01  # the last byte the CRC covers
    assert not Stats.decode(bytes(raw)).crc_ok


@pytest.mark.parametrize("size", [0, 47, 49])
def test_a_record_of_the_wrong_size_is_refused(size):
    with pytest.raises(ValueError, match=f"statistics record of {size} bytes, expected 48"):
        Stats.decode(bytes(size))


def test_the_ring_is_read_oldest_first_and_wraps():
    ring = tuple(range(100, 116))
    full = Stats.decode(stats_record(head=5, count=16, ring=ring))
    assert full.recent_episode_steps() == [*range(105, 116), *range(100, 105)]
    part = Stats.decode(stats_record(head=2, count=4, ring=ring))
    assert part.recent_episode_steps() == [114, 115, 100, 101]
    none = Stats.decode(stats_record(head=0, count=0, ring=ring))
    assert none.recent_episode_steps() == []
    # a count above 16 (a corrupt record) reads at most the 16 entries
    over = Stats.decode(stats_record(head=0, count=200, ring=ring))
    assert over.recent_episode_steps() == list(ring)


# ---- wrapped counts: episodes u16, steps u32, collisions u16, goals u16, reward_sum i16 -----------------

def test_counts_wrap_at_their_field_width():
    assert as_recorded(65536, 2**32, 65537, 65535, 32768) == (0, 0, 1, 65535, -32768)
    assert as_recorded(5, 70000, 3, 2, -1) == (5, 70000, 3, 2, -1)
    assert as_recorded(0, 0, 0, 0, -32769) == (0, 0, 0, 0, 32767)
    assert as_recorded(0, 0, 0, 0, 32767) == (0, 0, 0, 0, 32767)
    with pytest.raises(ValueError):
        as_recorded(1, 2, 3, 4)  # the five counts, no fewer


# ---- the policy slot: header 16 bytes (generation, length, width, height, method, 0, crc, 6 x 0), data ---

def slot(generation=3, width=2, height=1, method=7, q=(1, -2, 3, -4, 5, -6, 7, -8, 100, 0, 0, 0, 0, 0, 0, -100),
         n=tuple(range(16)), blocked=(0x81, 0x02), length=None, crc_delta=0) -> bytes:
    cells = width * height
    data = struct.pack(f"<{cells * 8}h", *q[:cells * 8]) + bytes(n[:cells * 8]) + bytes(blocked[:cells])
    head = struct.pack("<HHBBBB", generation, cells * 25 if length is None else length, width, height, method, 0)
    return head + struct.pack("<H", crc(head + data) ^ crc_delta) + bytes(6) + data + b"\xff" * 64


def test_a_valid_slot_decodes_its_table_counts_and_mask():
    s = PolicySlot.decode(1, slot())
    assert s.valid and s.reason == "ok"
    assert (s.index, s.generation, s.width, s.height, s.method) == (1, 3, 2, 1, 7)
    assert s.q == [[1, -2, 3, -4, 5, -6, 7, -8], [100, 0, 0, 0, 0, 0, 0, -100]]
    assert s.n == [list(range(8)), list(range(8, 16))]
    assert s.blocked == [0x81, 0x02]


@pytest.mark.parametrize("generation", [0, 0xFFFF])
def test_generation_0_and_ffff_mean_empty(generation):
    s = PolicySlot.decode(0, slot(generation=generation))
    assert not s.valid and s.reason == "empty" and s.q == []


def test_a_length_that_is_not_25_bytes_per_cell_is_invalid():
    s = PolicySlot.decode(0, slot(length=49))
    assert not s.valid and s.reason == "bad length 49 for 2x1"
    s = PolicySlot.decode(0, slot(length=51))
    assert not s.valid and s.reason == "bad length 51 for 2x1"


def test_a_slot_with_no_cells_or_too_long_for_the_slot_is_invalid():
    s = PolicySlot.decode(0, slot(width=0, height=5, length=0))
    assert not s.valid and s.reason == "bad length 0 for 0x5"
    # 16x16 cells = 6400 bytes fit in 0x2000 - 16 = 8176; a 20x20 header (10000 bytes) claims more than
    # a slot holds, even with the length that matches its cells
    raw = struct.pack("<HHBBBB", 1, 20 * 20 * 25, 20, 20, 7, 0) + bytes(8)
    s = PolicySlot.decode(0, raw + bytes(64))
    assert not s.valid and s.reason == "bad length 10000 for 20x20"


def test_the_largest_grid_fits_a_slot():
    width = height = 16
    cells = width * height
    s = PolicySlot.decode(0, slot(width=width, height=height, q=tuple(range(cells * 8)), n=bytes(cells * 8),
                                  blocked=bytes(cells)))
    assert s.valid and len(s.q) == cells and s.q[-1] == list(range(cells * 8 - 8, cells * 8))


def test_a_crc_mismatch_is_invalid():
    s = PolicySlot.decode(0, slot(crc_delta=0x0001))
    assert not s.valid and s.reason == "CRC mismatch"
    raw = bytearray(slot())
    raw[6] ^= 0x01  # the method byte is covered by the CRC too
    assert PolicySlot.decode(0, bytes(raw)).reason == "CRC mismatch"


# ---- generations: 16-bit wrapping compare ------------------------------------------------------------

@pytest.mark.parametrize("a, b, newer", [
    (2, 1, True), (1, 2, False), (5, 5, False),
    (0, 0xFFFF, True),        # wrapped past 0xFFFF
    (1, 0xFFFE, True),
    (0x8000, 0, False),       # exactly half the circle away: not newer
    (0x7FFF, 0, True),
    (0, 0x8001, True), (0, 0x7FFF, False),
])
def test_newer_generation_wraps_at_16_bits(a, b, newer):
    assert newer_generation(a, b) is newer


def test_a_record_whose_crc_has_its_top_bit_set_is_good():
    records = [stats_record(episodes=e) for e in range(16)]
    assert any(r[47] & 0x80 for r in records)  # CRC >= 0x8000 among them (an unsigned u16 field)
    assert all(Stats.decode(r).crc_ok for r in records)


@pytest.mark.parametrize("raw, reason", [
    (slot(generation=0), "empty"),
    (slot(length=49), "bad length 49 for 2x1"),
    (slot(crc_delta=0x8000), "CRC mismatch"),
])
def test_an_invalid_slot_still_reports_its_header(raw, reason):
    s = PolicySlot.decode(1, raw)
    assert (s.index, s.width, s.height, s.method, s.reason) == (1, 2, 1, 7, reason)
    assert s.generation == struct.unpack_from("<H", raw)[0]
    assert s.valid is False and s.q == [] and s.n == [] and s.blocked == []


def test_a_length_that_matches_its_cells_but_not_the_slot_is_invalid():
    # 41 x 8 = 328 cells: 8200 bytes, more than the 8176 a slot holds after its header
    raw = struct.pack("<HHBBBB", 1, 8200, 41, 8, 7, 0) + bytes(8)
    s = PolicySlot.decode(0, raw + bytes(8300))
    assert not s.valid and s.reason == "bad length 8200 for 41x8"


def test_every_cell_has_eight_values_and_one_mask():
    cells = 3
    q = tuple(range(-12, 12))
    n = tuple(range(100, 124))
    s = PolicySlot.decode(0, slot(width=3, height=1, q=q, n=n, blocked=(1, 2, 4)))
    assert s.valid
    assert s.q == [list(q[0:8]), list(q[8:16]), list(q[16:24])]
    assert s.n == [list(n[0:8]), list(n[8:16]), list(n[16:24])]
    assert s.blocked == [1, 2, 4] and len(s.q) == len(s.n) == cells
