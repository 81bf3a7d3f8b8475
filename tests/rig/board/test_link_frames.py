"""The link's one-go frame read on the emulated board (Ability.FRAMES, Board.advance_to_frame): for every
shape of reply (whole frames, a short NAK, junk, a bad CRC, a bad length, a frame cut short, a header
alone, a gap that outlasts the deadline) it gives what the link's two reads give (the header, then the
rest), at the same board cycles, with fewer exits from the compiled loop.

The "robot" is an echo program: what the host writes comes back byte for byte, paced at the baud rate, so
a test writes the reply it wants to read."""

from __future__ import annotations

from pathlib import Path

import pytest
import serial

import emulator.urlhandler  # noqa: F401  (registers emu://)
from emulator.board import Board
from rig.board import protocol as P
from rig.board.capabilities import Ability
from rig.board.link import LinkError, RobotLink
from tests.support.board_sdcc import SDCC, build, needs_sdcc

ROOT = Path(__file__).resolve().parents[3]
FIRMWARE = ROOT / "firmware" / "robot.ihx"
BAUD = 57600
BOOT = P.encode_frame(P.T_BOOT, 0, bytes((P.FIRMWARE_VERSION_MAJOR, P.FIRMWARE_VERSION_MINOR, P.RESET_POWER_ON)))
NAK = P.encode_frame(P.T_NAK, 7, bytes((P.T_SENSOR, P.NAK_BAD_STATE)))
ACK = P.encode_frame(P.T_ACK, 7, bytes((P.T_SENSOR, 3, 1, 0, 0x10, 0x0A)))
BAD_CRC = ACK[:-1] + bytes((ACK[-1] ^ 0xFF,))
TOO_LONG = bytes((P.SOF, P.MAX_PAYLOAD + 1, P.T_ACK, 7, 0, 0))

# (what the echo sends back, in pieces written one wait apart; wait_boot's timeout in s)
REPLIES = {
    "boot": ([BOOT], 0.5),
    "empty payload": ([P.encode_frame(P.T_ACK, 1, b""), BOOT], 0.5),
    "short nak then boot": ([NAK + BOOT], 0.5),
    "ack then boot": ([ACK + BOOT], 0.5),
    "junk then boot": ([b"\x00\x13" + BOOT], 0.5),
    "bad crc then boot": ([BAD_CRC + BOOT], 0.5),
    "bad length then boot": ([TOO_LONG + BOOT], 0.5),
    "cut short": ([ACK[:8]], 0.5),                     # the rest stops coming: truncated
    "header alone": ([ACK[:P.FRAME_OVERHEAD]], 0.5),   # not one byte of the rest
    "header alone near the deadline": ([ACK[:P.FRAME_OVERHEAD]], 0.02),   # the gap outlasts the deadline
    "cut short then boot": ([ACK[:8], BOOT], 0.5),
    "nothing": ([], 0.05),
}


@pytest.fixture(scope="module")
def echo(tmp_path_factory):
    if SDCC is None:
        pytest.skip("SDCC is not installed")
    return build("board_echo", tmp_path_factory.mktemp("frame_programs"))


def _exchange(image, pieces, timeout_s: float, one_go: bool) -> dict:
    port = serial.serial_for_url(f"emu://?image={image}&seed=3", baudrate=BAUD, timeout=0.5)
    port.read(1)                 # the echo program starts listening (nothing comes: the timeout passes)
    if not one_go:
        port.frames = None       # the link binds its abilities when it opens: this one reads in two reads
    rx: list[tuple[int, bytes]] = []
    link = RobotLink(port, on_rx=lambda t, b: rx.append((t, b)))
    assert link.caps.has(Ability.FRAMES) == one_go
    exits = Board.loop_exits.count
    results = []
    for piece in pieces:
        link.port.write(piece)
        try:
            got = link.wait_boot(timeout_s, lost_ok=True)
            results.append(got)
        except LinkError as e:
            results.append(str(e))
    if not pieces:
        try:
            results.append(link.wait_boot(timeout_s, lost_ok=True))
        except LinkError as e:
            results.append(str(e))
    out = {"results": results, "counters": link.counters.as_dict(), "rx": rx, "cycles": port.probe.cycles,
           "pending": link.decoder.pending, "waiting": port.in_waiting}
    link.close()
    return out | {"exits": Board.loop_exits.count - exits}


@needs_sdcc
@pytest.mark.sdcc
@pytest.mark.parametrize("name", sorted(REPLIES))
def test_one_go_frame_read_gives_what_two_reads_give(echo, name):
    pieces, timeout_s = REPLIES[name]
    two = _exchange(echo, pieces, timeout_s, one_go=False)
    one = _exchange(echo, pieces, timeout_s, one_go=True)
    exits_two, exits_one = two.pop("exits"), one.pop("exits")
    assert one == two
    assert exits_one <= exits_two


@needs_sdcc
@pytest.mark.sdcc
def test_one_go_read_takes_one_exit_per_frame(echo):
    two = _exchange(echo, [ACK + BOOT], 0.5, one_go=False)
    one = _exchange(echo, [ACK + BOOT], 0.5, one_go=True)
    assert one["counters"]["frames_received"] == two["counters"]["frames_received"] == 2
    assert two["exits"] - one["exits"] == 2      # one exit saved per frame (the header's)


def test_no_one_go_read_on_a_noisy_line():
    """Line noise changes the bytes between the board and the reader: the port offers no one-go read then."""
    port = serial.serial_for_url(f"emu://?image={FIRMWARE}&noise=0.01", baudrate=BAUD, timeout=0.5)
    try:
        caps = RobotLink(port).caps
        assert caps.has(Ability.LINE_FAULTS) and not caps.has(Ability.FRAMES)
    finally:
        port.close()


# A SENSOR's answers (what the echo sends back before the SENSOR frame itself, which it echoes too: a
# stale frame for the link), for the link's short way of a learning step (RobotLink.sensor with Ability.FRAMES)
SENSOR_SEQ = 1   # a new link's first command
SENSOR_ACK = P.encode_frame(P.T_ACK, SENSOR_SEQ, bytes((P.T_SENSOR, 2, 1, 0xFF, 0xD2, 0x09)))
SENSOR_ANSWERS = {
    "ack": [SENSOR_ACK],
    "nak": [P.encode_frame(P.T_NAK, SENSOR_SEQ, bytes((P.T_SENSOR, P.NAK_BAD_STATE)))],
    "boot": [BOOT],
    "stale ack then ack": [P.encode_frame(P.T_ACK, 9, SENSOR_ACK[5:-2]) + SENSOR_ACK],
    "bad crc then ack": [SENSOR_ACK[:-1] + bytes((SENSOR_ACK[-1] ^ 0x5A,)) + SENSOR_ACK],
    "another type's echo": [P.encode_frame(P.T_ACK, SENSOR_SEQ, bytes((P.T_HELLO, 1, 0, 0, 0, 0)))],
    "junk then ack": [b"\x13\x00" + SENSOR_ACK],
    "ack of a short result": [P.encode_frame(P.T_ACK, SENSOR_SEQ, bytes((P.T_SENSOR, 2, 1)))],
    "cut short": [SENSOR_ACK[:8]],
    "nothing": [],
}


def _sensor(image, pieces, way: str) -> dict:
    """One SENSOR with the echo's answer written first: `way` = "short" (sensor, the port reading whole
    frames), "long" (command's attempts and checks, the same port) or "two reads" (sensor on a port that
    reads a frame in two reads)."""
    port = serial.serial_for_url(f"emu://?image={image}&seed=3", baudrate=BAUD, timeout=0.5)
    port.read(1)
    if way == "two reads":
        port.frames = None
    rx: list[tuple[int, bytes]] = []
    tx: list[tuple[int, bytes]] = []
    link = RobotLink(port, on_tx=lambda t, b: tx.append((t, b)), on_rx=lambda t, b: rx.append((t, b)))
    assert link.caps.has(Ability.FRAMES) == (way != "two reads")
    for piece in pieces:
        link.port.write(piece)
    try:
        if way == "long":   # sensor() as it was before its short way
            try:
                got = P.SensorReply.decode(link.command(P.T_SENSOR, P.encode_sensor(12, 3, P.FLAG_BUMP, 300)))
            except P.ProtocolError as e:
                raise LinkError(str(e)) from None
        else:
            got = link.sensor(12, 3, P.FLAG_BUMP, 300)
    except LinkError as e:
        got = f"{type(e).__name__}: {e}"
    out = {"got": got, "counters": link.counters.as_dict(), "rx": rx, "tx": tx, "cycles": port.probe.cycles,
           "pending": link.decoder.pending, "frames": list(link._frames), "boots": link.boots}
    link.close()
    return out


@needs_sdcc
@pytest.mark.sdcc
@pytest.mark.parametrize("name", sorted(SENSOR_ANSWERS))
def test_sensor_short_way_gives_what_the_long_way_gives(echo, name):
    """Whatever comes back (the ACK, a NAK, a BOOT, stale, damaged or cut-short frames, nothing), the short
    way's result or error, counters, serial log, board cycles and what is left unread are the long way's."""
    short = _sensor(echo, SENSOR_ANSWERS[name], "short")
    assert short == _sensor(echo, SENSOR_ANSWERS[name], "long")
    assert short == _sensor(echo, SENSOR_ANSWERS[name], "two reads")
    if name == "ack":
        assert short["got"] == P.SensorReply(2, 1, -1, 0x09D2)


def test_sensor_frame_and_ack_helpers_agree_with_the_general_coding():
    """P.encode_sensor_frame is encode_frame of encode_sensor; P.sensor_ack is what the decoder and
    SensorReply.decode make of exactly one valid ACK of that SEQ, and None for any other bytes."""
    import random
    rnd = random.Random(24)
    for _ in range(3000):
        seq, cell, prox, flags, energy = (rnd.randrange(256), rnd.randrange(256), rnd.randrange(256),
                                          rnd.randrange(256), rnd.randrange(-100, 70_000))
        assert P.encode_sensor_frame(seq, cell, prox, flags, energy) == \
            P.encode_frame(P.T_SENSOR, seq, P.encode_sensor(cell, prox, flags, energy))
        result = bytes((rnd.randrange(256), rnd.randrange(256), rnd.randrange(256), rnd.randrange(256),
                        rnd.randrange(256)))
        ack = P.encode_frame(P.T_ACK, seq, bytes((P.T_SENSOR,)) + result)
        assert P.sensor_ack(ack, seq) == P.SensorReply.decode(result)
        assert P.sensor_ack(ack, (seq + 1) % 256) is None
        damaged = bytearray(ack)
        damaged[rnd.randrange(len(damaged))] ^= 1 << rnd.randrange(8)
        assert P.sensor_ack(bytes(damaged), seq) is None
        assert P.sensor_ack(ack + ack[:1], seq) is None
        assert P.sensor_ack(P.encode_frame(P.T_NAK, seq, bytes((P.T_SENSOR, 0, 0, 0, 0, 0))), seq) is None
