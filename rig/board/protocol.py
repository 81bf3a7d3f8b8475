"""Host side of the host <-> robot serial protocol (docs/protocol.md is the contract).

The constants here and in firmware/include/protocol.h must agree; tests/firmware/test_contract.py checks them.
"""

from __future__ import annotations

import binascii
import math
import struct
from dataclasses import dataclass
from typing import NamedTuple

from rig.errors import RigError

# Protocol 2: the 16-byte CONFIG with the feature switches; repeated commands answered from the last ACK.
FIRMWARE_VERSION_MAJOR = 2  # HELLO and BOOT report it; the rig speaks this major version only
FIRMWARE_VERSION_MINOR = 1  # 1: FEATURE_MANHATTAN

SOF = 0x7E
MAX_PAYLOAD = 51  # the largest answer: ACK of EE_READ/Q_READ = type + addr u16 + 48 data bytes
INTERBYTE_TIMEOUT_MS = 20
FRAME_OVERHEAD = 6  # SOF LEN TYPE SEQ ... CRClo CRChi
LENGTH_AT = 1  # the LEN byte's index in a frame
_SOF_BYTE = bytes((SOF,))

# Host -> robot
T_HELLO = 0x01
T_CONFIG = 0x02
T_START = 0x03
T_STOP = 0x04
T_SAVE = 0x05
T_LOAD = 0x06
T_STATS = 0x07
T_EE_READ = 0x08
T_EE_WRITE = 0x09
T_Q_READ = 0x0A
T_STATS_CLEAR = 0x0B
T_SENSOR = 0x10
# Robot -> host
T_BOOT = 0x80
T_ACK = 0x81
T_NAK = 0x82

TYPE_NAMES = {
    T_HELLO: "HELLO", T_CONFIG: "CONFIG", T_START: "START", T_STOP: "STOP", T_SAVE: "SAVE",
    T_LOAD: "LOAD", T_STATS: "STATS", T_EE_READ: "EE_READ", T_EE_WRITE: "EE_WRITE",
    T_Q_READ: "Q_READ", T_STATS_CLEAR: "STATS_CLEAR", T_SENSOR: "SENSOR",
    T_BOOT: "BOOT", T_ACK: "ACK", T_NAK: "NAK",
}

RESET_POWER_ON = 1
RESET_PIN = 2

MODE_IDLE = 0
MODE_LEARNING = 1
MODE_BEHAVING = 2

# CONFIG features: one switch per part of the improved method (docs/protocol.md, CONFIG)
FEATURE_DIRECTED = 0x01  # equation 2: the directed exploration bonus in the Boltzmann choice
FEATURE_SHAPING = 0x02  # the sparse-reward shaping F = gamma Phi(s') - Phi(s)
FEATURE_MASK = 0x04  # the sparse state matrix: blocked actions never chosen, skipped in the max
FEATURE_RANDOM_Q = 0x08  # the Q table starts seeded random in [-q_range, q_range] (else zero)
FEATURE_MANHATTAN = 0x10  # the shaping potential's distance: Manhattan |dr| + |dc| (else Chebyshev)
FEATURES_ALL = 0x1F
# The two methods are presets of the switches: the simplified method is the improved one with all off.
METHOD_SIMPLIFIED = 0x00
METHOD_IMPROVED = FEATURE_DIRECTED | FEATURE_SHAPING | FEATURE_MASK
METHOD_NAMES = {"simplified": METHOD_SIMPLIFIED, "improved": METHOD_IMPROVED}
# learning.potential: the shaping potential's distance to the goal, and the feature bit that selects it
POTENTIALS = {"chebyshev": 0, "manhattan": FEATURE_MANHATTAN}

NAK_BAD_CRC = 1
NAK_BAD_LEN = 2
NAK_TRUNCATED = 3
NAK_UNKNOWN_TYPE = 4
NAK_BAD_ARG = 5
NAK_BAD_STATE = 6
NAK_EEPROM_FAIL = 7
NAK_NOT_CONFIGURED = 8
NAK_NAMES = {
    NAK_BAD_CRC: "BAD_CRC", NAK_BAD_LEN: "BAD_LEN", NAK_TRUNCATED: "TRUNCATED",
    NAK_UNKNOWN_TYPE: "UNKNOWN_TYPE", NAK_BAD_ARG: "BAD_ARG", NAK_BAD_STATE: "BAD_STATE",
    NAK_EEPROM_FAIL: "EEPROM_FAIL", NAK_NOT_CONFIGURED: "NOT_CONFIGURED",
}

# SENSOR flags
FLAG_BUMP = 0x01
FLAG_AT_GOAL = 0x02
FLAG_EPISODE_START = 0x04
FLAG_EPISODE_END = 0x08

ACTION_NONE = 0xFF
N_ACTIONS = 8
# Directions / actions: 0 N, 1 NE, 2 E, 3 SE, 4 S, 5 SW, 6 W, 7 NW as (drow, dcol); row 0 is north.
DIRECTIONS = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
DIRECTION_NAMES = ("N", "NE", "E", "SE", "S", "SW", "W", "NW")

ENERGY_COLLISION_THRESHOLD = 3
ENERGY_MOVE_COST = 1
ENERGY_COLLISION_DRAIN = 5
ENERGY_GOAL_CHARGE = 10

STEPS_PER_45_TURN = 8
STEPS_PER_CELL = 40
STEPS_PER_DIAGONAL = 57
STEP_PERIOD_MS = 2

CONFIG_LEN = 16
SENSOR_LEN = 5
STATS_LEN = 48
MAX_GRID_SIDE = 16


class ProtocolError(RigError):
    """A frame that cannot be decoded (the message names the problem)."""


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


class Frame(NamedTuple):   # one per frame on the line: a named tuple is made cheaper than a frozen dataclass
    type: int
    seq: int
    payload: bytes = b""

    @property
    def name(self) -> str:
        return TYPE_NAMES.get(self.type, f"0x{self.type:02X}")

    def encode(self) -> bytes:
        return encode_frame(self.type, self.seq, self.payload)


def encode_frame(ftype: int, seq: int, payload: bytes = b"") -> bytes:
    if len(payload) > MAX_PAYLOAD:
        raise ProtocolError(f"payload of {len(payload)} bytes exceeds the maximum of {MAX_PAYLOAD}")
    body = bytes((len(payload), ftype & 0xFF, seq & 0xFF)) + bytes(payload)
    crc = crc16(body)
    return _SOF_BYTE + body + bytes((crc & 0xFF, crc >> 8))


def _checked_frame(data, length: int) -> Frame | None:
    """The frame of payload `length` at the start of `data` (SOF there, all its bytes in), or None when its
    CRC does not match."""
    body = bytes(data[1 : 4 + length])
    if data[4 + length] | data[5 + length] << 8 != crc16(body):
        return None
    return Frame(body[1], body[2], body[3:])


class FrameDecoder:
    """Incremental decoder for a byte stream: feed bytes, collect frames and errors.

    Bytes before a SOF are skipped (counted in ``skipped``); a bad length or CRC is reported as an error
    string and decoding resumes at the next SOF.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.skipped = 0

    def feed(self, data: bytes) -> tuple[list[Frame], list[str]]:
        buf = self._buf
        if not buf and len(data) >= FRAME_OVERHEAD and data[0] == SOF:
            # the usual case, one whole valid frame and nothing else (the link reads answers frame by frame):
            # what the loop below gives, without going through the buffer
            length = data[LENGTH_AT]
            if len(data) == FRAME_OVERHEAD + length and length <= MAX_PAYLOAD:
                frame = _checked_frame(data, length)
                if frame is not None:
                    return [frame], []
        buf.extend(data)
        frames: list[Frame] = []
        errors: list[str] = []
        while buf:
            if buf[0] != SOF:
                idx = buf.find(SOF)
                cut = len(buf) if idx < 0 else idx
                self.skipped += cut
                del buf[:cut]
                continue
            if len(buf) < 2:
                break
            length = buf[LENGTH_AT]
            if length > MAX_PAYLOAD:
                errors.append(f"frame length {length} exceeds {MAX_PAYLOAD}")
                del buf[:1]
                continue
            total = FRAME_OVERHEAD + length
            if len(buf) < total:
                break
            frame = _checked_frame(buf, length)
            if frame is None:
                errors.append(f"CRC mismatch in frame type 0x{buf[2]:02X} seq {buf[3]}")
                del buf[:1]
                continue
            frames.append(frame)
            del buf[:total]
        return frames, errors

    @property
    def pending(self) -> int:
        return len(self._buf)

    def drop_pending(self) -> None:
        """Forget the unfinished frame (its bytes stopped coming: it was truncated on the line)."""
        self._buf.clear()

    def needed(self) -> int:
        """Bytes still missing from the frame in progress (at least 1), so a reader can ask for exactly
        that many and not block on bytes that may never come."""
        buf = self._buf
        if not buf or buf[0] != SOF:
            return FRAME_OVERHEAD
        if len(buf) <= LENGTH_AT or buf[LENGTH_AT] > MAX_PAYLOAD:
            return max(1, FRAME_OVERHEAD - len(buf))
        return max(1, FRAME_OVERHEAD + buf[LENGTH_AT] - len(buf))


def decode_frame(data: bytes) -> Frame:
    """Decode exactly one frame (raises ProtocolError naming the problem)."""
    dec = FrameDecoder()
    frames, errors = dec.feed(data)
    if errors:
        raise ProtocolError(errors[0])
    if len(frames) != 1 or dec.pending or dec.skipped:
        raise ProtocolError("not exactly one complete frame")
    return frames[0]


# ---- payload helpers -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FixedFormat:
    """An unsigned fixed-point format of a CONFIG field: value = raw / 2**frac_bits, raw 0..raw_max."""
    name: str
    frac_bits: int
    raw_max: int

    @property
    def step(self) -> float:
        return 1 / (1 << self.frac_bits)

    @property
    def max_value(self) -> float:
        return self.raw_max * self.step

    def raw(self, x: float) -> int:
        """The raw value the robot gets for x (nearest); ValueError when x does not fit."""
        if not math.isfinite(x):
            raise ValueError(f"{x} is not a finite number")
        v = round(x * (1 << self.frac_bits))
        if not 0 <= v <= self.raw_max:
            raise ValueError(f"{x} does not fit {self.name} [0, {self.max_value:g}]")
        return v


Q0_8 = FixedFormat("Q0.8", 8, 0xFF)
Q8_8 = FixedFormat("Q8.8", 8, 0xFFFF)
# The line's baud rates: the firmware's timer-1 reload values (docs/protocol.md "Link"); the default is the
# one a scenario gets without robot.baud, and the one of `rig send`, `rig ports`, `rig eeprom` and rig_board.
SUPPORTED_BAUDS = (9600, 57600)
DEFAULT_BAUD = 57600
SEED_MAX = 0xFFFF  # CONFIG seed is a u16 (0 is replaced by 1 on the robot)


def seed_in_range(seed: int) -> bool:
    """A seed the robot can take (every check of a seed: CONFIG, `rig run --seed`, the runner, sweeps)."""
    return 0 <= seed <= SEED_MAX


def seed_problem(seed: int) -> str | None:
    """Why a seed given to `rig run --seed` (or RunOptions.seed) cannot be used, or None."""
    return None if seed_in_range(seed) else f"{seed} is outside 0..{SEED_MAX} (the robot's seed is 16 bits)"


def q08(x: float) -> int:
    """Encode a value in [0, 1) as Q0.8."""
    return Q0_8.raw(x)


def q88(x: float) -> int:
    return Q8_8.raw(x)


def mu_over_nu(mu_raw: int, nu_raw: int) -> int:
    """Equation 2's scale for untried actions, mu / nu in Q8.8 (the paper replaces n(s,a) = 0 by nu):
    floor(mu * 256 / nu) from the raw Q8.8 mu and Q0.8 nu, saturated at 0xFFFF (0 when mu = 0, and 0xFFFF
    for nu = 0: an untried action's bonus is then Q_MAX once it has waited a step). The host divides so that the
    firmware need not."""
    if mu_raw == 0:
        return 0
    return 0xFFFF if nu_raw == 0 else min(0xFFFF, (mu_raw << 8) // nu_raw)


@dataclass(frozen=True)
class Config:
    features: int  # FEATURE_* bits; METHOD_SIMPLIFIED / METHOD_IMPROVED are presets
    alpha: float
    gamma: float
    temperature: float
    mu: float
    nu: float
    seed: int
    width: int
    height: int
    goal: int
    shaping: float
    q_range: float = 0.0  # half-width of the random Q start (FEATURE_RANDOM_Q)

    def encode(self) -> bytes:
        if not seed_in_range(self.seed):
            raise ValueError(f"seed {self.seed} does not fit the robot's u16 (0..{SEED_MAX})")
        mu = q88(self.mu)
        return struct.pack(
            "<BBBHHHHBBBBB", self.features, q08(self.alpha), q08(self.gamma), q88(self.temperature), mu,
            mu_over_nu(mu, q08(self.nu)), self.seed, self.width, self.height, self.goal,
            q08(self.shaping), q08(self.q_range),
        )


def encode_sensor(cell: int, proximity: int, flags: int, energy: int) -> bytes:
    return struct.pack("<BBBH", cell, proximity, flags, max(0, min(0xFFFF, energy)))


class SensorReply(NamedTuple):   # one per learning step
    action: int
    mode: int
    reward: int
    step_cycles: int

    @classmethod
    def decode(cls, result: bytes) -> SensorReply:
        if len(result) != 5:
            raise ProtocolError(f"SENSOR ACK result of {len(result)} bytes, expected 5")
        return cls._make(_SENSOR_REPLY.unpack(result))


_SENSOR_REPLY = struct.Struct("<BBbH")
_new_tuple = tuple.__new__
# A SENSOR frame's SOF LEN TYPE SEQ and then its payload (encode_sensor's fields), packed at once
_SENSOR_FRAME_HEAD = struct.Struct("<BBBBBBBH")
# A SENSOR's ACK: the echoed type and the 5-byte result (SensorReply)
SENSOR_ACK_LEN = FRAME_OVERHEAD + 1 + _SENSOR_REPLY.size
# Its first five bytes for each SEQ: SOF, LEN, ACK, SEQ, the echoed SENSOR type
_SENSOR_ACK_HEADS = tuple(bytes((SOF, 1 + _SENSOR_REPLY.size, T_ACK, seq, T_SENSOR)) for seq in range(256))


def encode_sensor_frame(seq: int, cell: int, proximity: int, flags: int, energy: int) -> bytes:
    """encode_frame(T_SENSOR, seq, encode_sensor(cell, proximity, flags, energy)), in one pack: the frame of
    every learning step."""
    frame = _SENSOR_FRAME_HEAD.pack(SOF, SENSOR_LEN, T_SENSOR, seq & 0xFF, cell, proximity, flags,
                                    energy if 0 <= energy <= 0xFFFF else max(0, min(0xFFFF, energy)))
    crc = crc16(frame[1:])
    return frame + bytes((crc & 0xFF, crc >> 8))


def sensor_ack(data: bytes, seq: int) -> SensorReply | None:
    """The reply when `data` is exactly one valid frame, the ACK of SENSOR number `seq` (what FrameDecoder,
    the link's checks of an answer and SensorReply.decode make of it); None for anything else, which the
    link then reads the long way (a NAK, a BOOT, a stale or damaged frame, a part of one, more than one)."""
    if (len(data) != SENSOR_ACK_LEN or data[:5] != _SENSOR_ACK_HEADS[seq]
            or data[-2] | data[-1] << 8 != crc16(data[1:-2])):
        return None
    return _new_tuple(SensorReply, _SENSOR_REPLY.unpack_from(data, 5))   # SensorReply._make without its frame


def shortest_turn(heading: int, direction: int) -> int:
    """Signed shortest number of 45-degree increments from heading to direction (-3..4, + = clockwise)."""
    k = (direction - heading) % 8
    return k - 8 if k > 4 else k


def _motor_steps(heading: int, direction: int) -> tuple[int, int]:
    k = shortest_turn(heading, direction)
    fwd = STEPS_PER_DIAGONAL if direction % 2 else STEPS_PER_CELL
    return k * STEPS_PER_45_TURN + fwd, -k * STEPS_PER_45_TURN + fwd


# every (heading, direction) of the 8 x 8: the motion of every learning step, twice (the runner, the judge)
_MOTOR_STEPS = {(h, d): _motor_steps(h, d) for h in range(8) for d in range(8)}


def expected_motor_steps(heading: int, direction: int) -> tuple[int, int]:
    """(left, right) signed half-steps the firmware must drive for a move (docs/protocol.md, Motion)."""
    steps = _MOTOR_STEPS.get((heading, direction))
    return steps if steps is not None else _motor_steps(heading, direction)
