"""Host-side framing: encode/decode round trips, corruption is detected, never silently accepted."""

from hypothesis import given
from hypothesis import strategies as st

import rig.board.protocol as p


def test_known_frame_bytes():
    # HELLO, seq 1, no payload: CRC-16/CCITT-FALSE over 00 01 01.
    frame = p.encode_frame(p.T_HELLO, 1)
    assert frame[:4] == bytes([0x7E, 0x00, 0x01, 0x01])
    assert int.from_bytes(frame[4:], "little") == p.crc16(b"\x00\x01\x01")
    assert p.crc16(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value


@given(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=p.MAX_PAYLOAD))
def test_round_trip(ftype, seq, payload):
    assert p.decode_frame(p.encode_frame(ftype, seq, payload)) == p.Frame(ftype, seq, payload)


@given(st.binary(min_size=0, max_size=p.MAX_PAYLOAD), st.data())
def test_any_single_byte_corruption_is_rejected(payload, data):
    frame = bytearray(p.encode_frame(p.T_SENSOR, 7, payload))
    i = data.draw(st.integers(1, len(frame) - 1))
    frame[i] ^= data.draw(st.integers(1, 255))
    dec = p.FrameDecoder()
    frames, _ = dec.feed(bytes(frame))
    assert p.Frame(p.T_SENSOR, 7, payload) not in frames


def test_stream_resynchronises_after_garbage():
    dec = p.FrameDecoder()
    good = p.encode_frame(p.T_ACK, 3, b"\x01")
    frames, errors = dec.feed(b"\x00\x7e\xff" + good)
    assert frames == [p.Frame(p.T_ACK, 3, b"\x01")]
    assert errors


def test_motion_expectations():
    assert p.expected_motor_steps(0, 0) == (p.STEPS_PER_CELL, p.STEPS_PER_CELL)
    assert p.expected_motor_steps(0, 2) == (2 * 8 + 40, -2 * 8 + 40)
    assert p.expected_motor_steps(0, 7) == (-8 + 57, 8 + 57)
    assert p.shortest_turn(0, 4) == 4 and p.shortest_turn(2, 7) == -3
