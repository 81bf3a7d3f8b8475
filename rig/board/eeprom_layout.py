"""EEPROM layout (docs/eeprom-layout.md is the contract): addresses and decoders used by the rig.

The constants must agree with firmware/include/eeprom_layout.h; tests/firmware/test_contract.py checks them.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from rig.board.protocol import N_ACTIONS, crc16

EEPROM_SIZE = 0x8000
PAGE_SIZE = 64
I2C_ADDRESS = 0x50

HEADER_ADDR = 0x0000
MAGIC = b"QLRB"
LAYOUT_VERSION = 1
STATS_ADDR = 0x0040
STATS_LEN = 48
STATS_RING_LEN = 16
# The record's counts: episodes u16, steps u32, collisions u16, goals u16, reward_sum i16 (docs/eeprom-layout.md);
# the firmware adds to them modulo their width (stats.c add_u16, increment_u32)
STATS_COUNTS_FORMAT = "<HIHHh"
_COUNT_WIDTHS = {"H": (16, False), "I": (32, False), "h": (16, True)}


def as_recorded(*counts: int) -> tuple[int, ...]:
    """Exact counts (episodes, steps, collisions, goals, reward_sum) as the statistics record holds them:
    each wrapped at its field's width, as the firmware's additions wrap."""
    out = []
    for code, v in zip(STATS_COUNTS_FORMAT[1:], counts, strict=True):
        bits, signed = _COUNT_WIDTHS[code]
        v &= (1 << bits) - 1
        out.append(v - (1 << bits) if signed and v >> (bits - 1) else v)
    return tuple(out)
SLOT_A_ADDR = 0x0100
SLOT_B_ADDR = 0x2100
SLOT_SIZE = 0x2000
SLOT_HEADER_LEN = 16
SLOT_BYTES_PER_CELL = 25  # 8 x i16 Q (16) + 8 x u8 n (8) + 1 blocked mask
SLOT_ADDRS = (SLOT_A_ADDR, SLOT_B_ADDR)

XRAM_Q_ADDR = 0x0000
Q_FRAC_BITS = 12  # Q3.12


@dataclass(frozen=True)
class Stats:
    episodes: int
    steps: int
    collisions: int
    goals: int
    reward_sum: int
    ring_head: int
    ring_count: int
    ring: tuple[int, ...]
    crc_ok: bool

    @classmethod
    def decode(cls, raw: bytes) -> Stats:
        if len(raw) != STATS_LEN:
            raise ValueError(f"statistics record of {len(raw)} bytes, expected {STATS_LEN}")
        counts = struct.unpack_from(STATS_COUNTS_FORMAT + "BB", raw, 0)  # episodes .. reward_sum, ring head, ring count
        (crc,) = struct.unpack_from("<H", raw, 46)
        return cls(*counts, struct.unpack_from(f"<{STATS_RING_LEN}H", raw, 14), crc == crc16(raw[:46]))

    def recent_episode_steps(self) -> list[int]:
        """Ring entries oldest first."""
        n = min(self.ring_count, STATS_RING_LEN)
        start = (self.ring_head - n) % STATS_RING_LEN
        return [self.ring[(start + i) % STATS_RING_LEN] for i in range(n)]


@dataclass(frozen=True)
class PolicySlot:
    index: int
    generation: int
    width: int
    height: int
    method: int
    valid: bool
    reason: str
    q: list[list[int]] = field(default_factory=list)  # raw Q3.12, [cell][action]
    n: list[list[int]] = field(default_factory=list)
    blocked: list[int] = field(default_factory=list)

    @classmethod
    def decode(cls, index: int, raw: bytes) -> PolicySlot:
        gen, length, width, height, method, _res, crc = struct.unpack_from("<HHBBBBH", raw, 0)
        cells = width * height
        if gen in (0, 0xFFFF):
            return cls(index, gen, width, height, method, False, "empty")
        if length != cells * SLOT_BYTES_PER_CELL or length > SLOT_SIZE - SLOT_HEADER_LEN or cells == 0:
            return cls(index, gen, width, height, method, False, f"bad length {length} for {width}x{height}")
        data = raw[SLOT_HEADER_LEN : SLOT_HEADER_LEN + length]
        if crc16(raw[:8] + data) != crc:
            return cls(index, gen, width, height, method, False, "CRC mismatch")
        qflat = struct.unpack_from(f"<{cells * N_ACTIONS}h", data, 0)
        nflat = data[cells * 16 : cells * 24]
        blocked = list(data[cells * 24 : cells * 25])
        q = [list(qflat[c * 8 : c * 8 + 8]) for c in range(cells)]
        n = [list(nflat[c * 8 : c * 8 + 8]) for c in range(cells)]
        return cls(index, gen, width, height, method, True, "ok", q, n, blocked)


def newer_generation(a: int, b: int) -> bool:
    """True when generation a is newer than b (16-bit wrapping compare)."""
    return a != b and ((a - b) & 0xFFFF) < 0x8000
