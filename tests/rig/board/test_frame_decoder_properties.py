"""Property tests of the host's frame decoder (rig/board/protocol.py FrameDecoder) on a line the way it
can look: valid frames mixed with garbage, frames cut short and frames with flipped bits, the bytes arriving
in any chunking. Every valid frame comes out, in order, and none is invented.

Frames are built here from docs/protocol.md (SOF 0x7E, LEN, TYPE, SEQ, payload, CRC-16/CCITT-FALSE over
LEN..payload, little-endian), with the test's own CRC, not the module's encoder.

Why a damaged frame can (almost) never be accepted: CRC-16/CCITT's generator 0x11021 = (x + 1) * p(x), p
primitive of degree 15, so every codeword shorter than 2^15 bits is at Hamming distance >= 4 from every
other: 1, 2 or 3 flipped bits after the LEN byte are always detected (the frame keeps its length, so the
same bytes are checked). A flip in LEN (or a cut, or garbage before a SOF) makes the decoder check another
span of bytes, whose CRC field matches by chance with probability 2^-16: that is the only way a frame not
sent can come out, and the tests then require that frame to be on the line with a CRC that really matches
(a collision, not an invention).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rig.board.protocol import FrameDecoder

SOF = 0x7E
MAX_PAYLOAD = 51  # docs/protocol.md: LEN 0..51
OVERHEAD = 6  # SOF LEN TYPE SEQ .. CRClo CRChi
# Enough non-SOF bytes at the end for any frame the decoder is still waiting on to be complete.
FLUSH = bytes(OVERHEAD + MAX_PAYLOAD)


def crc(data: bytes) -> int:
    """CRC-16/CCITT-FALSE from its definition (poly 0x1021, init 0xFFFF, no reflection, no final xor)."""
    value = 0xFFFF
    for byte in data:
        value ^= byte << 8
        for _ in range(8):
            value = ((value << 1) ^ 0x1021) & 0xFFFF if value & 0x8000 else (value << 1) & 0xFFFF
    return value


def frame_bytes(ftype: int, seq: int, payload: bytes) -> bytes:
    body = bytes((len(payload), ftype, seq)) + payload
    c = crc(body)
    return bytes((SOF,)) + body + bytes((c & 0xFF, c >> 8))


def as_tuple(frame) -> tuple[int, int, bytes]:
    return frame.type, frame.seq, bytes(frame.payload)


frames = st.tuples(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=MAX_PAYLOAD))
garbage_no_sof = st.binary(min_size=1, max_size=40).map(lambda b: bytes(x for x in b if x != SOF) or b"\x00")
garbage_any = st.binary(min_size=1, max_size=40)


@st.composite
def damaged(draw):
    """A frame cut short, or with 1..3 bits flipped after its LEN byte, or with a flip in LEN."""
    ftype, seq, payload = draw(frames)
    raw = bytearray(frame_bytes(ftype, seq, payload))
    kind = draw(st.sampled_from(["cut", "flip", "flip_len"]))
    if kind == "cut":
        return "cut", bytes(raw[:draw(st.integers(1, len(raw) - 1))])
    if kind == "flip_len":
        raw[1] ^= 1 << draw(st.integers(0, 7))
        return "flip_len", bytes(raw)
    bits = draw(st.sets(st.integers(16, 8 * len(raw) - 1), min_size=1, max_size=3))
    for bit in bits:
        raw[bit // 8] ^= 0x80 >> (bit % 8)
    return "flip", bytes(raw)


def line(draw, garbage, with_damaged: bool = True) -> tuple[bytes, list[tuple[int, int, bytes]]]:
    """(the bytes on the line, the valid frames in it in order)."""
    kinds = [frames.map(lambda f: ("frame", f)), garbage.map(lambda g: ("garbage", g))]
    if with_damaged:
        kinds.append(damaged().map(lambda d: ("damaged", d[1])))
    stream, sent = bytearray(), []
    for kind, seg in draw(st.lists(st.one_of(*kinds), max_size=12)):
        if kind == "frame":
            stream += frame_bytes(*seg)
            sent.append(seg)
        else:
            stream += seg
    return bytes(stream) + FLUSH, sent


def chunked(draw, data: bytes) -> list[bytes]:
    cuts = sorted(draw(st.sets(st.integers(1, max(1, len(data) - 1)), max_size=20)))
    return [data[a:b] for a, b in zip([0, *cuts], [*cuts, len(data)], strict=True) if a < b]


def decode(chunks: list[bytes]) -> tuple[list[tuple[int, int, bytes]], list[str], FrameDecoder]:
    dec = FrameDecoder()
    out, errors = [], []
    for chunk in chunks:
        got, errs = dec.feed(chunk)
        out += [as_tuple(f) for f in got]
        errors += errs
    return out, errors, dec


def on_the_line(frame: tuple[int, int, bytes], stream: bytes) -> bool:
    """The frame's bytes, with the CRC computed here, are somewhere in the stream."""
    return frame_bytes(*frame) in stream


def is_subsequence(small: list, big: list) -> bool:
    it = iter(big)
    return all(any(x == y for y in it) for x in small)


# fewer examples under mutation testing (bench/mutation_score.py sets it: hundreds of mutants run these)
EXAMPLES = int(os.environ.get("QROBOT_PROPERTY_EXAMPLES", "300"))
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.data())
def test_frames_among_sof_free_garbage_come_out_exactly_in_any_chunking(data):
    """Garbage without a SOF cannot start a false frame: exactly the frames sent come out, in order."""
    stream, sent = line(data.draw, garbage_no_sof, with_damaged=False)
    out, _, dec = decode(chunked(data.draw, stream))
    assert out == sent
    assert dec.pending == 0


@SETTINGS
@given(st.data())
def test_any_garbage_every_frame_out_in_order_none_invented(data):
    stream, sent = line(data.draw, garbage_any)
    out, _, dec = decode(chunked(data.draw, stream))
    extra = [f for f in out if f not in sent]
    # never invented: whatever comes out is on the line with a matching CRC (a chance collision at worst)
    assert all(on_the_line(f, stream) for f in extra), extra
    if not extra:  # no collision: exactly the frames sent, in order
        assert out == sent
    else:
        assert is_subsequence([f for f in out if f in sent], sent)
    assert dec.pending == 0


@SETTINGS
@given(frames, st.data())
def test_a_frame_with_up_to_three_flipped_bits_after_len_is_never_accepted(frame, data):
    raw = bytearray(frame_bytes(*frame))
    bits = data.draw(st.sets(st.integers(16, 8 * len(raw) - 1), min_size=1, max_size=3))
    for bit in bits:
        raw[bit // 8] ^= 0x80 >> (bit % 8)
    good = frame_bytes(*data.draw(frames))
    stream = bytes(raw) + good + FLUSH
    out, errors, _ = decode(chunked(data.draw, stream))
    # the damaged frame is checked over its own length: the CRC's distance 4 rejects it, whatever it says
    assert out == [as_tuple_of(good)]
    assert errors and errors[0].startswith("CRC mismatch in frame type")


def as_tuple_of(raw: bytes) -> tuple[int, int, bytes]:
    return raw[2], raw[3], raw[4:-2]


@SETTINGS
@given(st.lists(frames, min_size=1, max_size=8), st.data())
def test_clean_frames_in_any_chunking_all_come_out_in_order_without_errors(sent, data):
    stream = b"".join(frame_bytes(*f) for f in sent)
    out, errors, dec = decode(chunked(data.draw, stream))
    assert out == sent and errors == [] and dec.pending == 0 and dec.skipped == 0


@SETTINGS
@given(st.lists(frames, min_size=1, max_size=8), st.data())
def test_reading_what_needed_asks_for_never_reads_past_a_frame(sent, data):
    """The link reads needed() bytes at a time: on a clean line that never asks for a byte of the next
    frame (it would block on bytes that may never come)."""
    raws = [frame_bytes(*f) for f in sent]
    ends, total = [], 0
    for r in raws:
        total += len(r)
        ends.append(total)
    stream = b"".join(raws)
    dec = FrameDecoder()
    pos, out = 0, []
    while pos < len(stream):
        want = dec.needed()
        assert want >= 1
        boundary = next(e for e in ends if e > pos)
        assert pos + want <= boundary, (pos, want, boundary)
        got, errors = dec.feed(stream[pos:pos + want])
        assert errors == []
        out += [as_tuple(f) for f in got]
        pos += want
        assert (pos in ends) == bool(got)
    assert out == sent


@SETTINGS
@given(garbage_any, st.data())
def test_skipped_counts_the_bytes_before_a_sof(junk, data):
    clean = bytes(b for b in junk if b != SOF) or b"\x00"
    good = frame_bytes(0x81, 3, b"\x01")
    out, errors, dec = decode(chunked(data.draw, clean + good))
    assert out == [(0x81, 3, b"\x01")] and errors == [] and dec.skipped == len(clean)


def test_a_length_over_the_maximum_is_an_error_and_decoding_resumes():
    good = frame_bytes(0x81, 9, b"")
    dec = FrameDecoder()
    got, errors = dec.feed(bytes((SOF, MAX_PAYLOAD + 1)) + good)
    assert [as_tuple(f) for f in got] == [(0x81, 9, b"")]
    assert errors == [f"frame length {MAX_PAYLOAD + 1} exceeds {MAX_PAYLOAD}"]
    assert dec.skipped == 1  # the length byte, after its SOF was dropped


def test_a_frame_of_the_largest_payload_is_accepted():
    payload = bytes(range(MAX_PAYLOAD))
    dec = FrameDecoder()
    got, errors = dec.feed(frame_bytes(0x81, 1, payload))
    assert [as_tuple(f) for f in got] == [(0x81, 1, payload)] and errors == []


def test_a_frame_cut_short_waits_then_drop_pending_forgets_it():
    raw = frame_bytes(0x81, 2, b"abc")
    dec = FrameDecoder()
    assert dec.feed(raw[:5]) == ([], [])
    assert dec.pending == 5 and dec.needed() == len(raw) - 5
    dec.drop_pending()
    assert dec.pending == 0 and dec.needed() == OVERHEAD
    got, _ = dec.feed(raw)
    assert [as_tuple(f) for f in got] == [(0x81, 2, b"abc")]


def test_needed_before_the_length_byte_and_after_a_bad_one():
    dec = FrameDecoder()
    assert dec.needed() == OVERHEAD
    dec.feed(bytes((SOF,)))
    assert dec.needed() == OVERHEAD - 1
    dec.feed(bytes((3,)))
    assert dec.needed() == OVERHEAD + 3 - 2


# ---- the decoder's edges, one by one ------------------------------------------------------------------

def test_a_whole_frame_with_a_bad_crc_in_one_chunk_is_an_error_not_a_frame():
    raw = bytearray(frame_bytes(0x81, 4, b"\x10\x20"))
    raw[-1] ^= 0x01
    assert FrameDecoder().feed(bytes(raw)) == ([], ["CRC mismatch in frame type 0x81 seq 4"])


def test_a_frame_without_its_sof_is_skipped_even_as_one_whole_chunk():
    raw = frame_bytes(0x81, 4, b"\x10\x20")
    for first in (0x00, 0x7F, 0xFE):
        dec = FrameDecoder()
        assert dec.feed(bytes((first,)) + raw[1:]) == ([], [])
        assert dec.skipped == len(raw) and dec.pending == 0


def test_a_length_over_the_maximum_is_reported_as_soon_as_the_length_byte_is_in():
    dec = FrameDecoder()
    assert dec.feed(bytes((SOF, MAX_PAYLOAD + 1))) == ([], [f"frame length {MAX_PAYLOAD + 1} exceeds {MAX_PAYLOAD}"])
    assert dec.pending == 0


def test_a_valid_frame_inside_the_span_of_an_earlier_start_waits_for_that_start_to_be_resolved():
    good = frame_bytes(0x81, 7, b"\x01")  # 7 bytes
    dec = FrameDecoder()
    assert dec.feed(bytes((SOF, 5))) == ([], [])  # a start whose frame would be 11 bytes
    assert dec.feed(good) == ([], [])              # its span is not complete yet: nothing decided
    assert dec.pending == 2 + len(good)
    frames, errors = dec.feed(b"\x00\x00")         # complete: bad CRC, then the frame inside it
    assert [as_tuple(f) for f in frames] == [(0x81, 7, b"\x01")]
    assert errors == ["CRC mismatch in frame type 0x7E seq 1"]  # its TYPE, SEQ: the inner SOF and LEN
    assert dec.pending == 0


def test_needed_with_the_largest_length():
    dec = FrameDecoder()
    dec.feed(bytes((SOF, MAX_PAYLOAD, 0x81)))
    assert dec.needed() == OVERHEAD + MAX_PAYLOAD - 3


def test_frame_encode_is_the_frame_on_the_line():
    from rig.board.protocol import Frame, decode_frame, encode_frame
    assert Frame(0x81, 3, b"\x01\x02").encode() == frame_bytes(0x81, 3, b"\x01\x02")
    assert encode_frame(0x10, 255, bytes(5)) == frame_bytes(0x10, 255, bytes(5))
    assert as_tuple(decode_frame(frame_bytes(0x82, 9, b"\x05\x03"))) == (0x82, 9, b"\x05\x03")


def test_encode_refuses_a_payload_over_the_maximum():
    from rig.board.protocol import ProtocolError, encode_frame
    with pytest.raises(ProtocolError, match=f"^payload of {MAX_PAYLOAD + 1} bytes exceeds the maximum of {MAX_PAYLOAD}$"):
        encode_frame(0x81, 1, bytes(MAX_PAYLOAD + 1))


@pytest.mark.parametrize("data, message", [
    (b"\x00" + frame_bytes(0x81, 1, b""), "not exactly one complete frame"),      # a byte before it
    (frame_bytes(0x81, 1, b"") + bytes((SOF,)), "not exactly one complete frame"),  # a byte after it
    (frame_bytes(0x81, 1, b"") * 2, "not exactly one complete frame"),
    (frame_bytes(0x81, 1, b"")[:-1], "not exactly one complete frame"),
    (frame_bytes(0x81, 1, b"")[:-1] + b"\x00", None),                              # a bad CRC: its own message
])
def test_decode_frame_wants_exactly_one_frame_and_names_the_problem(data, message):
    from rig.board.protocol import ProtocolError, decode_frame
    with pytest.raises(ProtocolError) as e:
        decode_frame(data)
    if message is None:
        assert str(e.value).startswith("CRC mismatch in frame type 0x81 seq 1")
    else:
        assert str(e.value) == message


def test_a_stray_sof_right_before_a_frame_does_not_take_the_frames_own_sof_with_it():
    """SOF SOF LEN ...: the first start's length byte is the frame's SOF (0x7E > 51): that error drops only
    the stray byte, and the frame decodes."""
    good = frame_bytes(0x81, 2, b"\x33")
    dec = FrameDecoder()
    frames, errors = dec.feed(bytes((SOF,)) + good)
    assert [as_tuple(f) for f in frames] == [(0x81, 2, b"\x33")]
    assert errors == [f"frame length {SOF} exceeds {MAX_PAYLOAD}"]
