"""Host side of the protocol (rig/board/link.py) against scripted answers: SEQ numbering, resends, stale
answers, BOOT resync, timeouts, corrupt streams. The answers are hand-written bytes for each case, not a
model of the firmware; the real firmware is exercised in tests/rig/run/test_rig_e2e.py."""

import struct

import pytest

from rig.board import protocol as P
from rig.board.link import (
    EE_ACCESS_MAX_LEN,
    MAX_ATTEMPTS,
    MAX_STREAM_ERRORS,
    CorruptStream,
    LinkError,
    LinkTimeout,
    NakError,
    RobotLink,
    RobotReset,
)


class Clock:
    """The board clock the link reads (rig/board/capabilities.py BoardClock): machine cycles."""
    cycles = 0
    clock_hz = 11_059_200

    @property
    def time_s(self) -> float:
        return self.cycles * 12 / self.clock_hz


class ScriptedPort:
    """Bytes in, scripted bytes out. ``answer(frame)`` returns the bytes the 'board' sends back."""

    def __init__(self, answer):
        self.answer = answer
        self.rx = bytearray()
        self.sent: list[P.Frame] = []
        self.timeout = 1.0
        self.probe = Clock()  # gives the link a clock that a timed-out read advances (no real waiting)
        self._dec = P.FrameDecoder()

    def write(self, data):
        frames, _ = self._dec.feed(data)
        for f in frames:
            self.sent.append(f)
            self.rx += self.answer(f)
        return len(data)

    def read(self, n):
        if not self.rx:
            self.probe.cycles += round(self.timeout * self.probe.clock_hz / 12)
            return b""
        out = bytes(self.rx[:n])
        del self.rx[:n]
        return out

    def reset_input_buffer(self):
        self.rx.clear()

    def close(self):
        pass


def ack(f, result=b""):
    return P.encode_frame(P.T_ACK, f.seq, bytes([f.type]) + result)


def nak(f, reason):
    return P.encode_frame(P.T_NAK, f.seq, bytes([f.type, reason]))


def test_seq_numbers_wrap_and_skip_zero():
    port = ScriptedPort(lambda f: ack(f))
    link = RobotLink(port)
    for _ in range(300):
        link.start()
    seqs = [f.seq for f in port.sent]
    assert seqs[:3] == [1, 2, 3] and 0 not in seqs and seqs[254:257] == [255, 1, 2]


def test_nak_for_a_damaged_frame_resends_the_same_seq():
    calls = []

    def answer(f):
        calls.append(f)
        return nak(f, P.NAK_BAD_CRC) if len(calls) == 1 else ack(f)

    port = ScriptedPort(answer)
    link = RobotLink(port)
    link.stop()
    c = link.counters
    assert (c.retried_commands, c.resends, c.line_naks) == (1, 1, 1)
    assert len(calls) == 2 and calls[0] == calls[1], "the resend must be the same frame, same SEQ"
    port2 = ScriptedPort(lambda f: nak(f, P.NAK_TRUNCATED))
    with pytest.raises(LinkError, match=r"no valid answer to STOP \(seq 1\) after 24 attempts \(NAK TRUNCATED"):
        RobotLink(port2).stop()
    assert len(port2.sent) == MAX_ATTEMPTS


def test_nak_bad_crc_with_a_garbled_seq_still_resends():
    """The robot's NAK for a frame whose SEQ byte was damaged carries that damaged SEQ (and maybe type)."""
    calls = []

    def answer(f):
        calls.append(f)
        if len(calls) == 1:
            return P.encode_frame(P.T_NAK, f.seq ^ 0x10, bytes([f.type ^ 0x40, P.NAK_BAD_CRC]))
        return ack(f, bytes([1, 0, P.RESET_POWER_ON, 0, 0]))

    link = RobotLink(ScriptedPort(answer))
    assert link.hello().version_major == 1
    assert len(calls) == 2 and link.counters.resends == 1


def test_answer_echoing_another_type_resends():
    calls = []

    def answer(f):
        calls.append(f)
        if len(calls) == 1:
            return P.encode_frame(P.T_ACK, f.seq, bytes([0x41]))
        return ack(f)

    link = RobotLink(ScriptedPort(answer))
    link.start()
    assert len(calls) == 2 and link.counters.mismatched_frames == 1 and link.counters.retried_commands == 1


def test_damaged_or_cut_answer_then_quiet_resends():
    for damage in ("crc", "cut"):
        calls = []

        def answer(f, damage=damage, calls=calls):
            calls.append(f)
            good = bytearray(ack(f))
            if len(calls) > 1:
                return bytes(good)
            if damage == "crc":
                good[3] ^= 0x01   # the SEQ byte
                return bytes(good)
            return bytes(good[:4])

        link = RobotLink(ScriptedPort(answer))
        link.start()
        c = link.counters
        assert len(calls) == 2 and c.resends == 1
        assert (c.corrupt_frames, c.truncated_frames) == ((1, 0) if damage == "crc" else (0, 1))


def test_lost_command_is_sent_again_after_the_timeout():
    calls = []

    def answer(f):
        calls.append(f)
        return b"" if len(calls) < 3 else ack(f)

    port = ScriptedPort(answer)
    link = RobotLink(port)
    link.start()
    assert len(calls) == 3 and link.counters.timeouts == 2 and port.probe.time_s >= 2 * 1.0


def test_other_naks_are_not_retried():
    port = ScriptedPort(lambda f: nak(f, P.NAK_BAD_STATE))
    with pytest.raises(NakError, match="SENSOR: NAK BAD_STATE") as e:
        RobotLink(port).sensor(0, 0, P.FLAG_EPISODE_START, 100)
    assert e.value.reason == P.NAK_BAD_STATE and len(port.sent) == 1


def test_stale_answers_are_dropped():
    def answer(f):
        stale = P.encode_frame(P.T_ACK, (f.seq + 100) % 255 + 1, bytes([f.type]))
        return stale + ack(f, struct.pack("<BBbH", 3, P.MODE_LEARNING, -1, 1234))

    link = RobotLink(ScriptedPort(answer))
    r = link.sensor(5, 0, 0, 90)
    assert r == P.SensorReply(3, P.MODE_LEARNING, -1, 1234)
    assert link.counters.stale_frames == 1


def test_boot_during_a_command_raises_robot_reset():
    port = ScriptedPort(lambda f: P.encode_frame(P.T_BOOT, 0, bytes([1, 0, P.RESET_POWER_ON])))
    link = RobotLink(port)
    with pytest.raises(RobotReset, match="during HELLO"):
        link.hello()
    assert link.boots and link.boots[0].payload[2] == P.RESET_POWER_ON


def test_timeout_names_the_command():
    link = RobotLink(ScriptedPort(lambda f: b""))
    with pytest.raises(LinkTimeout, match="no answer to SAVE within 10 s, 4 attempts"):
        link.save()


def test_half_a_frame_then_silence_is_reported():
    link = RobotLink(ScriptedPort(lambda f: ack(f)[:5]))
    with pytest.raises(LinkError, match="after 24 attempts .truncated frame"):
        link.start()
    assert link.counters.truncated_frames == MAX_ATTEMPTS


def test_corrupt_stream():
    def answer(f):
        good = bytearray(ack(f))
        good[-1] ^= 0xFF
        return bytes(good) * MAX_STREAM_ERRORS

    with pytest.raises(CorruptStream, match="corrupt frame stream .* during START"):
        RobotLink(ScriptedPort(answer)).start()


def test_block_reads_are_split_to_the_protocol_limit():
    def answer(f):
        addr, n = struct.unpack("<HB", f.payload)
        assert 1 <= n <= EE_ACCESS_MAX_LEN
        return ack(f, struct.pack("<H", addr) + bytes((addr + i) & 0xFF for i in range(n)))

    port = ScriptedPort(answer)
    data = RobotLink(port).q_read(0, 200)
    assert data == bytes(i & 0xFF for i in range(200))
    assert [f.payload[2] for f in port.sent] == [48, 48, 48, 48, 8]


def test_decoder_needed():
    d = P.FrameDecoder()
    assert d.needed() == P.FRAME_OVERHEAD
    frame = P.encode_frame(P.T_ACK, 1, b"abc")
    d.feed(frame[:2])
    assert d.needed() == len(frame) - 2
    d.feed(frame[2:5])
    assert d.needed() == len(frame) - 5


def test_abilities_are_bound_from_the_protocols_the_driver_implements():
    from rig.board.capabilities import Ability, bind

    clock_only = bind(ScriptedPort(lambda f: b""))  # its probe keeps time and nothing else
    assert clock_only.has(Ability.CLOCK) and not clock_only.has(Ability.MEMORY) and not clock_only.has(Ability.COILS)
    assert clock_only.board == "emulated"
    plain = bind(object())  # a plain serial port: no driver object at all
    assert not any(plain.has(a) for a in Ability) and plain.board == "real"
    with pytest.raises(LookupError, match="coils"):
        plain.get(Ability.COILS)
