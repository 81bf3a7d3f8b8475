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
