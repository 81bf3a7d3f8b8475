"""The protocol client (rig/board/link.py) against a board on a line in emulated time: each command's timeout,
the resend after a damaged answer once the line is quiet, the silent-board limit, the BOOT wait, the typed
commands' payloads and answers, the link's clock and the port it opens.

The expected values come from docs/protocol.md ("Frame types", "Host retries": 1 s, SENSOR 2 s, CONFIG and the
EEPROM commands 10 s; a resend once the line has been quiet for 50 ms = 2.5 x PROTO_INTERBYTE_TIMEOUT_MS; at
most 24 sends, at most 4 in a row that hear nothing) and the clock: 11.0592 MHz, 12 clocks per machine cycle
= 921 600 machine cycles per second; a byte at 57600 baud (8N1, 10 bits) = 160 machine cycles. The board's
answers are hand-written bytes; the port models pyserial's read(n, timeout) in the board's machine cycles (no
wall-clock waiting), in both of the link's read paths: two reads per frame, or the emulated port's one-go
frame read (Ability.FRAMES)."""

from __future__ import annotations

import struct

import pytest
import serial

from rig.board import protocol as P
from rig.board.link import (
    BOOT_TIMEOUT_S,
    CorruptStream,
    LinkClock,
    LinkError,
    LinkTimeout,
    NakError,
    RobotLink,
    RobotReset,
    emu_url,
    open_port,
    reach_board,
)

CYCLES_PER_S = 921_600          # 11 059 200 Hz / 12
BYTE = 160                      # machine cycles per byte at 57600 baud, 10 bits a byte
QUIET = 46_080                  # 50 ms of quiet line before a resend (docs/protocol.md, "Host retries")


def cycles(seconds: float) -> int:
    return round(seconds * CYCLES_PER_S)


class BoardClock:
    """The emulated board's clock as the link reads it (rig/board/capabilities.py BoardClock)."""
    clock_hz = 11_059_200

    def __init__(self):
        self.cycles = 0


class TimedPort:
    """A pyserial port in the board's machine cycles. A frame written is handed to ``board(frame, n)`` (n =
    1 for the first frame written), which returns the reply as pieces ``(delay_s, bytes)``: each piece starts
    `delay_s` after the write (or after the previous piece's last byte, whichever is later) and its bytes
    arrive BYTE cycles apart. ``read(n)`` returns once n bytes have arrived or `timeout` has passed, as
    pyserial does; the clock moves on to that moment."""

    def __init__(self, board, one_go: bool = False):
        self.board = board
        self.probe = BoardClock()
        self.timeout = 1.0
        self.incoming: list[tuple[int, int]] = []      # (arrival cycle, byte), in order
        self.writes: list[tuple[int, P.Frame]] = []    # (cycle, frame) of every frame written
        self._dec = P.FrameDecoder()
        self.reads = 0                                 # read() calls
        if one_go:
            self.frames = OneGoReads(self)

    @property
    def now(self) -> int:
        return self.probe.cycles

    def write(self, data: bytes) -> int:
        frames, errors = self._dec.feed(data)
        assert not errors and not self._dec.pending, "the link wrote a malformed frame"
        for f in frames:
            self.writes.append((self.now, f))
            at = max([self.now] + [a for a, _ in self.incoming[-1:]])
            for delay, piece in self.board(f, len(self.writes)) or ():
                at = max(at, self.now + cycles(delay))
                for b in piece:
                    at += BYTE
                    self.incoming.append((at, b))
        return len(data)

    def take(self, n: int, limit: int) -> bytes:
        """Up to n bytes that arrive by cycle `limit`: the clock moves to the n-th one's arrival, else to limit."""
        got = [(a, b) for a, b in self.incoming[:n] if a <= limit]
        self.probe.cycles = max(self.now, got[-1][0]) if len(got) == n else max(self.now, limit)
        del self.incoming[:len(got)]
        return bytes(b for _, b in got)

    def read(self, n: int) -> bytes:
        self.reads += 1
        return self.take(n, self.now + cycles(self.timeout))

    def reset_input_buffer(self) -> None:
        self.incoming = [(a, b) for a, b in self.incoming if a > self.now]

    def close(self) -> None:
        pass


class OneGoReads:
    """The emulated port's one-go frame read (emulator/urlhandler FrameReader.read_frame): the first
    `overhead` bytes by `deadline`, and when they start a longer frame, its rest within `rest` cycles after
    them (and by the deadline)."""

    def __init__(self, port: TimedPort):
        self.port = port
        self.calls = 0

    def read_frame(self, rule, deadline: int, rest: int) -> tuple[bytes, bool]:
        self.calls += 1
        overhead, sof, length_at, largest = rule
        head = self.port.take(overhead, deadline)
        if len(head) < overhead or head[0] != sof or not 0 < head[length_at] <= largest:
            return head, False
        return head + self.port.take(head[length_at], min(deadline, self.port.now + rest)), True


def ack(f: P.Frame, result: bytes = b"") -> bytes:
    return P.encode_frame(P.T_ACK, f.seq, bytes([f.type]) + result)


def nak(f: P.Frame, reason: int) -> bytes:
    return P.encode_frame(P.T_NAK, f.seq, bytes([f.type, reason]))


def boot(cause: int = P.RESET_POWER_ON) -> bytes:
    return P.encode_frame(P.T_BOOT, 0, bytes([2, 1, cause]))


STATS_RECORD = bytes(range(48))


def good_answer(f: P.Frame) -> bytes:
    """The ACK of docs/protocol.md "Frame types" for any command."""
    if f.type == P.T_HELLO:
        return ack(f, bytes([2, 1, P.RESET_POWER_ON, P.MODE_IDLE, 0x07]))
    if f.type in (P.T_SAVE, P.T_LOAD):
        return ack(f, bytes([1, 0x34, 0x12]))
    if f.type == P.T_STATS:
        return ack(f, STATS_RECORD)
    if f.type in (P.T_EE_READ, P.T_Q_READ):
        addr, n = struct.unpack("<HB", f.payload)
        return ack(f, f.payload[:2] + bytes((addr + i) & 0xFF for i in range(n)))
    if f.type == P.T_EE_WRITE:
        return ack(f, f.payload[:2] + bytes([len(f.payload) - 2]))
    if f.type == P.T_SENSOR:
        return ack(f, bytes([3, P.MODE_LEARNING, 0xFF, 0x10, 0x0A]))
    return ack(f)


def prompt(answer):
    """A board that answers every frame 1 ms after it, with answer(frame)."""
    return lambda f, n: [(0.001, answer(f))]


@pytest.fixture(params=[False, True], ids=["two-reads", "one-go"])
def one_go(request):
    return request.param


def make_link(board, one_go=False, **kw):
    port = TimedPort(board, one_go)
    return port, RobotLink(port, **kw)


CONFIG = P.Config(P.METHOD_IMPROVED, 0.5, 0.9, 0.125, 0.25, 0.5, 7, 4, 3, 3, 0.25, 0.1)
# (command, the call, its timeout in s: docs/protocol.md "Host retries")
COMMANDS = [
    ("HELLO", lambda link: link.hello(), 1.0),
    ("START", lambda link: link.start(), 1.0),
    ("STOP", lambda link: link.stop(), 1.0),
    ("Q_READ", lambda link: link.q_read(0, 16), 1.0),
    ("SENSOR", lambda link: link.sensor(5, 0x11, P.FLAG_EPISODE_START, 100), 2.0),
    ("CONFIG", lambda link: link.configure(CONFIG), 10.0),
    ("SAVE", lambda link: link.save(), 10.0),
    ("LOAD", lambda link: link.load(), 10.0),
    ("STATS", lambda link: link.stats(), 10.0),
    ("STATS_CLEAR", lambda link: link.stats_clear(), 10.0),
    ("EE_READ", lambda link: link.ee_read(0x100, 16), 10.0),
    ("EE_WRITE", lambda link: link.ee_write(0x100, b"abc"), 10.0),
]


@pytest.mark.parametrize("name,call,timeout_s", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_an_answer_within_the_commands_timeout_is_taken(name, call, timeout_s, one_go):
    answer_ends = timeout_s - 0.002            # its last byte 2 ms before the deadline
    port, link = make_link(lambda f, n: [(answer_ends - len(good_answer(f)) * BYTE / CYCLES_PER_S, good_answer(f))],
                           one_go)
    call(link)
    assert len(port.writes) == 1 and P.TYPE_NAMES[port.writes[0][1].type] == name
    assert link.counters.timeouts == 0 and link.counters.resends == 0


@pytest.mark.parametrize("name,call,timeout_s", COMMANDS, ids=[c[0] for c in COMMANDS])
def test_a_late_answer_sends_the_command_again_at_the_deadline(name, call, timeout_s, one_go):
    """No answer by the timeout: the same frame again, exactly when the timeout ends; the late answer (same
    SEQ) then counts for it."""
    port, link = make_link(lambda f, n: [(timeout_s + 0.002, good_answer(f))] if n == 1 else [], one_go)
    call(link)
    (t0, first), (t1, second) = port.writes
    assert t1 - t0 == cycles(timeout_s) and second == first
    c = link.counters
    assert (c.commands, c.timeouts, c.resends, c.retried_commands, c.failed_commands) == (1, 1, 1, 1, 0)


def test_a_silent_board_gets_four_sends_one_timeout_apart(one_go):
    port, link = make_link(lambda f, n: [], one_go)
    with pytest.raises(LinkTimeout) as e:
        link.start()
    assert str(e.value) == "no answer to START within 1 s, 4 attempts (timeout, timeout, timeout, timeout)"
    assert [t for t, _ in port.writes] == [0, cycles(1), cycles(2), cycles(3)]
    assert port.now == cycles(4)
    c = link.counters
    assert (c.timeouts, c.resends, c.failed_commands, c.retried_commands) == (4, 3, 1, 0)


def test_a_damaged_answer_restarts_the_count_of_silent_attempts(one_go):
    """Three silent attempts, a NAK BAD_CRC, then silence: four more silent attempts before the link gives
    up (8 sends), with a LinkError (not a timeout) naming every attempt's reason."""
    port, link = make_link(lambda f, n: [(0.001, nak(f, P.NAK_BAD_CRC))] if n == 4 else [], one_go)
    with pytest.raises(LinkError) as e:
        link.start()
    assert type(e.value) is LinkError
    assert str(e.value) == ("no valid answer to START (seq 1) after 8 attempts (timeout, timeout, timeout, "
                            "NAK BAD_CRC, timeout, timeout, timeout, timeout)")
    assert len(port.writes) == 8 and link.counters.timeouts == 7 and link.counters.line_naks == 1


def test_twenty_four_sends_at_most(one_go):
    port, link = make_link(lambda f, n: [(0.001, nak(f, P.NAK_BAD_LEN))], one_go)
    with pytest.raises(LinkError, match=r"^no valid answer to STOP \(seq 1\) after 24 attempts \(NAK BAD_LEN, "):
        link.stop()
    assert len(port.writes) == 24 and link.counters.resends == 23 and link.counters.line_naks == 24
    assert link.counters.failed_commands == 1


def _cut(frame: bytes, n: int) -> bytes:
    return frame[:n]


def _bad_crc(frame: bytes) -> bytes:
    return frame[:-1] + bytes([frame[-1] ^ 0xFF])


# damage to the first answer -> (the reason of the resend, how long after its last byte the resend goes,
# counters that must say what happened)
DAMAGE = {
    "NAK BAD_CRC": (lambda f: nak(f, P.NAK_BAD_CRC), "NAK BAD_CRC", QUIET, {"line_naks": 1}),
    "NAK BAD_LEN": (lambda f: nak(f, P.NAK_BAD_LEN), "NAK BAD_LEN", QUIET, {"line_naks": 1}),
    "NAK TRUNCATED": (lambda f: nak(f, P.NAK_TRUNCATED), "NAK TRUNCATED", QUIET, {"line_naks": 1}),
    # the NAK of a frame whose SEQ and type were damaged on the way carries them as received
    "NAK BAD_CRC, other seq and type": (
        lambda f: P.encode_frame(P.T_NAK, f.seq ^ 0x10, bytes([f.type ^ 0x40, P.NAK_BAD_CRC])),
        "NAK BAD_CRC", QUIET, {"line_naks": 1}),
    "bad CRC": (lambda f: _bad_crc(ack(f)), "malformed frame", QUIET, {"corrupt_frames": 1}),
    "bad length": (lambda f: bytes([P.SOF, P.MAX_PAYLOAD + 1, P.T_ACK, f.seq, 0, 0]), "malformed frame", QUIET,
                   {"corrupt_frames": 1}),
    "six bytes of garbage": (lambda f: bytes([0x00, 0x13, 0x55, 0xAA, 0x01, 0x02]), "malformed frame", QUIET,
                             {"skipped_bytes": 6}),
    # the header alone: 50 ms with no byte makes it truncated, then 50 ms of quiet line
    "header alone": (lambda f: _cut(ack(f, b"\x01\x02"), 6), "truncated frame", 2 * QUIET, {"truncated_frames": 1}),
    "answer echoing another type": (lambda f: P.encode_frame(P.T_ACK, f.seq, bytes([0x41])),
                                    "answer echoes type 65", QUIET, {"mismatched_frames": 1}),
    "answer echoing nothing": (lambda f: P.encode_frame(P.T_ACK, f.seq, b""), "answer echoes type nothing", QUIET,
                               {"mismatched_frames": 1}),
}


@pytest.mark.parametrize("damage", list(DAMAGE), ids=[d.replace(" ", "-").replace(",", "") for d in DAMAGE])
def test_a_damaged_answer_is_resent_once_the_line_is_quiet(damage, one_go):
    bad, reason, after, counts = DAMAGE[damage]
    retries = []
    port, link = make_link(lambda f, n: [(0.001, bad(f) if n == 1 else ack(f))], one_go)
    link.on_retry = lambda t_ns, what: retries.append((t_ns, what))
    link.start()
    first_answer_end = cycles(0.001) + len(bad(port.writes[0][1])) * BYTE
    (_, first), (t1, second) = port.writes
    assert second == first, "a resend is the same frame, same SEQ"
    assert t1 == first_answer_end + after
    c = link.counters.as_dict()
    assert {k: c[k] for k in counts} == counts
    assert (c["resends"], c["retried_commands"], c["timeouts"]) == (1, 1, 0)
    (t_ns, what), = retries
    assert what == {"command": "START", "seq": 1, "attempts": 2, "reasons": [reason], "counters": c}
    assert t_ns == round((t1 + cycles(0.001) + 7 * BYTE) * 12 / 11_059_200 * 1e9)


def test_the_first_reason_of_an_attempt_is_the_one_given(one_go):
    port, link = make_link(lambda f, n: [(0.001, nak(f, P.NAK_TRUNCATED) + _bad_crc(ack(f)))] if n == 1
                           else [(0.001, ack(f))], one_go)
    retries = []
    link.on_retry = lambda t, what: retries.append(what["reasons"])
    link.start()
    assert retries == [["NAK TRUNCATED"]] and link.counters.corrupt_frames == 1


def test_a_frame_cut_short_is_dropped_and_the_command_sent_again(one_go):
    port, link = make_link(lambda f, n: [(0.001, _cut(good_answer(f), 8) if n == 1 else good_answer(f))], one_go)
    retries = []
    link.on_retry = lambda t, what: retries.append(what["reasons"])
    assert link.hello().mode == P.MODE_IDLE
    assert retries == [["truncated frame"]] and link.counters.truncated_frames == 1 and len(port.writes) == 2
    assert link.decoder.pending == 0


def test_garbage_shorter_than_a_header_waits_for_the_deadline(one_go):
    """Three bytes outside any frame, then nothing: the read of a frame's first six bytes waits for the
    deadline; the attempt ends as malformed, not silent."""
    port, link = make_link(lambda f, n: [(0.001, b"\x00\x13\x55")] if n == 1 else [(0.001, ack(f))], one_go)
    retries = []
    link.on_retry = lambda t, what: retries.append(what["reasons"])
    link.start()
    assert port.writes[1][0] == cycles(1.0) and retries == [["malformed frame"]]
    assert link.counters.skipped_bytes == 3 and link.counters.timeouts == 1


def test_garbage_before_a_good_answer_costs_no_resend(one_go):
    port, link = make_link(lambda f, n: [(0.001, b"\x00\x13\x55\xAA\x01\x02\x03" + ack(f))], one_go)
    link.start()
    c = link.counters
    assert len(port.writes) == 1 and c.skipped_bytes == 7 and c.resends == 0 and c.frames_received == 1


def test_fifteen_malformed_frames_are_noise_sixteen_a_corrupt_stream(one_go):
    port, link = make_link(lambda f, n: [(0.001, _bad_crc(ack(f)) * 15 + ack(f))], one_go)
    link.start()
    assert link.counters.corrupt_frames == 15 and len(port.writes) == 1
    link.stop()   # the count starts again with every command
    assert link.counters.corrupt_frames == 30
    port, link = make_link(lambda f, n: [(0.001, _bad_crc(ack(f)) * 16 + ack(f))], one_go)
    with pytest.raises(CorruptStream) as e:
        link.start()
    assert str(e.value) == ("corrupt frame stream from the board during START: "
                            "CRC mismatch in frame type 0x81 seq 1")


def test_a_valid_frame_restarts_the_count_of_malformed_ones(one_go):
    def board(f, n):
        stale = P.encode_frame(P.T_ACK, 200, bytes([f.type]))
        return [(0.001, _bad_crc(ack(f)) * 15 + stale + _bad_crc(ack(f)) * 15 + ack(f))]

    port, link = make_link(board, one_go)
    link.start()
    assert link.counters.corrupt_frames == 30 and link.counters.stale_frames == 1


def test_malformed_frames_count_over_all_attempts_of_one_command(one_go):
    port, link = make_link(lambda f, n: [(0.001, _bad_crc(ack(f)) * 10)], one_go)
    with pytest.raises(CorruptStream):
        link.start()
    assert len(port.writes) == 2 and link.counters.corrupt_frames == 16


def test_frames_answering_nothing_outstanding_are_dropped(one_go):
    def board(f, n):
        other_seq = P.encode_frame(P.T_ACK, f.seq + 1, bytes([f.type]))
        not_an_answer = P.encode_frame(P.T_START, f.seq, b"")       # our SEQ, but a command's type
        return [(0.001, other_seq + not_an_answer + ack(f))]

    port, link = make_link(board, one_go)
    link.start()
    c = link.counters
    assert (c.stale_frames, c.frames_received, c.resends) == (2, 3, 0)


NAKS = [
    (lambda link: link.start(), lambda f: nak(f, P.NAK_NOT_CONFIGURED), "robot refused START: NAK NOT_CONFIGURED",
     P.NAK_NOT_CONFIGURED),
    (lambda link: link.save(), lambda f: nak(f, P.NAK_EEPROM_FAIL), "robot refused SAVE: NAK EEPROM_FAIL",
     P.NAK_EEPROM_FAIL),
    (lambda link: link.configure(CONFIG), lambda f: nak(f, P.NAK_BAD_ARG), "robot refused CONFIG: NAK BAD_ARG",
     P.NAK_BAD_ARG),
    (lambda link: link.stop(), lambda f: nak(f, 99), "robot refused STOP: NAK 99", 99),
    (lambda link: link.stop(), lambda f: P.encode_frame(P.T_NAK, f.seq, bytes([f.type])), "robot refused STOP: NAK 0",
     0),
    (lambda link: link.command(0x55), lambda f: nak(f, P.NAK_UNKNOWN_TYPE), "robot refused 0x55: NAK UNKNOWN_TYPE",
     P.NAK_UNKNOWN_TYPE),
]


@pytest.mark.parametrize("call,answer,message,reason", NAKS,
                         ids=[n[2].removeprefix("robot refused ").replace(": NAK ", "-") for n in NAKS])
def test_a_refusal_is_final_and_says_what_was_refused(call, answer, message, reason, one_go):
    port, link = make_link(prompt(answer), one_go)
    with pytest.raises(NakError) as e:
        call(link)
    assert str(e.value) == message and e.value.reason == reason and len(port.writes) == 1
    assert e.value.command == port.writes[0][1].type


def test_a_boot_during_a_command_is_a_reset(one_go):
    port, link = make_link(lambda f, n: [(0.001, boot(P.RESET_PIN))], one_go)
    with pytest.raises(RobotReset) as e:
        link.save()
    assert str(e.value) == "robot reset (BOOT, cause 2) during SAVE"
    assert [b.payload for b in link.boots] == [bytes([2, 1, P.RESET_PIN])] and e.value.boot == link.boots[0]
    port, link = make_link(lambda f, n: [(0.001, P.encode_frame(P.T_BOOT, 0, b"\x02\x01"))], one_go)
    with pytest.raises(RobotReset, match=r"^robot reset \(BOOT, cause \?\) during HELLO$"):
        link.hello()


# ---- the BOOT wait ----

def _silent_then(pieces):
    """A board that sends `pieces` (delay_s, bytes) on its own, before any command (as after power-on)."""
    port = None

    def start(one_go):
        nonlocal port
        port = TimedPort(lambda f, n: [], one_go)
        at = 0
        for delay, piece in pieces:
            at = max(at, cycles(delay))
            for b in piece:
                at += BYTE
                port.incoming.append((at, b))
        return port
    return start


def test_wait_boot_returns_the_boot_and_drops_what_comes_before(one_go):
    stale = P.encode_frame(P.T_ACK, 9, bytes([P.T_STOP]))
    port = _silent_then([(0.2, stale), (0.5, boot())])(one_go)
    link = RobotLink(port)
    got = link.wait_boot()
    assert got.type == P.T_BOOT and got.payload == bytes([2, 1, P.RESET_POWER_ON]) and link.boots == [got]
    assert link.counters.stale_frames == 1 and port.now == cycles(0.5) + len(boot()) * BYTE


def test_wait_boot_times_out_after_three_seconds(one_go):
    assert BOOT_TIMEOUT_S == 3.0
    port = _silent_then([])(one_go)
    link = RobotLink(port)
    with pytest.raises(LinkTimeout) as e:
        link.wait_boot()
    assert str(e.value) == "no answer to BOOT within 3 s" and port.now == cycles(3)
    port = _silent_then([])(one_go)
    with pytest.raises(LinkTimeout, match=r"^no answer to BOOT within 0\.5 s$"):
        RobotLink(port).wait_boot(0.5, lost_ok=True)    # nothing at all came: not a BOOT lost on the line
    assert port.now == cycles(0.5)


def test_a_boot_lost_on_the_line(one_go):
    """Only damaged bytes came: with lost_ok the BOOT counts as lost (None), else it is a timeout."""
    for lost_ok in (True, False):
        port = _silent_then([(0.1, _bad_crc(boot()))])(one_go)
        link = RobotLink(port)
        if lost_ok:
            assert link.wait_boot(lost_ok=True) is None
            assert link.counters.lost_boots == 1 and link.counters.corrupt_frames == 1
        else:
            with pytest.raises(LinkTimeout, match=r"^no answer to BOOT within 3 s$"):
                link.wait_boot()
            assert link.counters.lost_boots == 0
        assert port.now == cycles(3)


def test_wait_boot_names_an_unfinished_frame_at_the_deadline(one_go):
    port = _silent_then([(1.0 - 6 * BYTE / CYCLES_PER_S - 0.01, boot()[:6])])(one_go)
    with pytest.raises(LinkTimeout) as e:
        RobotLink(port).wait_boot(1.0)
    assert str(e.value) == "no answer to BOOT within 1 s (6 byte(s) of an unfinished frame)"


def test_discard_input_forgets_what_came(one_go):
    """After a power cut: half a frame read, a whole frame not yet taken and bytes waiting are all dropped."""
    port = _silent_then([(0.0, boot()[:5] + P.encode_frame(P.T_ACK, 3, b"\x03"))])(one_go)
    link = RobotLink(port)
    link.decoder.feed(port.read(5))
    link._frames.extend(link.decoder.feed(boot())[0])
    port.probe.cycles = 5000      # the ACK's bytes have arrived meanwhile
    link.discard_input()
    assert link.decoder.pending == 0 and not link._frames and not port.incoming
    port.incoming = [(port.now + 1000 + i * BYTE, b) for i, b in enumerate(boot(P.RESET_PIN))]
    assert link.wait_boot().payload[2] == P.RESET_PIN and link.counters.stale_frames == 0


# ---- the typed commands (docs/protocol.md "Frame types") ----

def test_hello_gives_the_five_fields_in_order(one_go):
    port, link = make_link(prompt(lambda f: ack(f, bytes([2, 1, P.RESET_PIN, P.MODE_BEHAVING, 0x13]))), one_go)
    h = link.hello()
    assert (h.version_major, h.version_minor, h.reset_cause, h.mode, h.method) == (2, 1, 2, 2, 0x13)
    assert port.writes[0][1] == P.Frame(P.T_HELLO, 1, b"")


@pytest.mark.parametrize("call,result,message", [
    (lambda link: link.hello(), b"\x02\x01\x01\x00", "HELLO answer of 4 bytes, expected 5"),
    (lambda link: link.hello(), b"\x02\x01\x01\x00\x00\x00", "HELLO answer of 6 bytes, expected 5"),
    (lambda link: link.save(), b"\x01\x00", "SAVE answer of 2 bytes, expected 3"),
    (lambda link: link.load(), b"\x01\x00\x00\x00", "LOAD answer of 4 bytes, expected 3"),
    (lambda link: link.stats(), bytes(47), "STATS answer of 47 bytes, expected 48"),
    (lambda link: link.sensor(0, 0, 0, 50), b"\x01\x01\x00\x00", "SENSOR ACK result of 4 bytes, expected 5"),
    (lambda link: link.ee_read(0x0030, 4), b"\x30\x00\x01\x02\x03", "EE_READ answer for 0x0030+4 is malformed"),
    (lambda link: link.ee_read(0x0030, 4), b"\x31\x00\x01\x02\x03\x04", "EE_READ answer for 0x0030+4 is malformed"),
    (lambda link: link.q_read(0x0100, 2), b"\x00\x02\x01\x02", "Q_READ answer for 0x0100+2 is malformed"),
    (lambda link: link.ee_write(0x0200, b"xy"), b"\x00\x02\x02\x00", "EE_WRITE answer for 0x0200+2 is malformed"),
    (lambda link: link.ee_write(0x0200, b"xy"), b"\x01\x02\x02", "EE_WRITE answer for 0x0200+2 is malformed"),
    (lambda link: link.ee_write(0x0200, b"xy"), b"\x00\x02\x01", "EE_WRITE answer for 0x0200+2 is malformed"),
], ids=lambda v: v.split(" answer")[0].lower() if isinstance(v, str) else "")
def test_a_malformed_answer_is_one_line_naming_it(call, result, message, one_go):
    port, link = make_link(prompt(lambda f: ack(f, result)), one_go)
    with pytest.raises(LinkError) as e:
        call(link)
    assert str(e.value) == message and len(port.writes) == 1


def test_save_and_load_give_slot_and_generation(one_go):
    port, link = make_link(prompt(lambda f: ack(f, b"\x01\x34\x12" if f.type == P.T_SAVE else b"\xff\x00\x00")),
                           one_go)
    s = link.save()
    assert (s.slot, s.generation) == (1, 0x1234)
    s = link.load()
    assert (s.slot, s.generation) == (0xFF, 0)
    assert [f.type for _, f in port.writes] == [P.T_SAVE, P.T_LOAD] and all(not f.payload for _, f in port.writes)


def test_stats_returns_the_48_byte_record(one_go):
    port, link = make_link(prompt(good_answer), one_go)
    assert link.stats() == STATS_RECORD
    link.stats_clear()
    assert [f.type for _, f in port.writes] == [P.T_STATS, P.T_STATS_CLEAR]


def test_configure_sends_the_16_byte_config(one_go):
    port, link = make_link(prompt(good_answer), one_go)
    link.configure(CONFIG)
    frame = port.writes[0][1]
    assert frame.type == P.T_CONFIG
    # features, alpha Q0.8, gamma Q0.8, temperature Q8.8, mu Q8.8, mu/nu Q8.8, seed, width, height, goal,
    # shaping Q0.8, q_range Q0.8
    assert frame.payload == bytes([0x07, 128, 230]) + struct.pack("<HHHH", 32, 64, 128, 7) + bytes([4, 3, 3, 64, 26])


def test_sensor_sends_the_step_and_decodes_the_answer(one_go):
    port, link = make_link(prompt(good_answer), one_go)
    r = link.sensor(5, 0x11, P.FLAG_EPISODE_START | P.FLAG_BUMP, 0x1234)
    assert port.writes[0][1].payload == bytes([5, 0x11, 0x05, 0x34, 0x12])
    assert r == P.SensorReply(3, P.MODE_LEARNING, -1, 0x0A10)


def test_ee_write_splits_into_49_byte_pieces(one_go):
    port, link = make_link(prompt(good_answer), one_go)
    data = bytes(range(100))
    link.ee_write(0x1234, data)
    sent = [f.payload for _, f in port.writes]
    assert sent == [b"\x34\x12" + data[:49], b"\x65\x12" + data[49:98], b"\x96\x12" + data[98:]]
    assert all(f.type == P.T_EE_WRITE for _, f in port.writes)
    port.writes.clear()
    link.ee_write(0x0000, bytes(49))
    assert len(port.writes) == 1
    link.ee_write(0x0000, b"")
    assert len(port.writes) == 1


def test_ee_read_reads_48_bytes_at_a_time(one_go):
    port, link = make_link(prompt(good_answer), one_go)
    assert link.ee_read(0x7F00, 100) == bytes((0x7F00 + i) & 0xFF for i in range(100))
    assert [f.payload for _, f in port.writes] == [b"\x00\x7f\x30", b"\x30\x7f\x30", b"\x60\x7f\x04"]
    assert all(f.type == P.T_EE_READ for _, f in port.writes)
    port.writes.clear()
    assert link.ee_read(0x10, 48) == bytes(range(0x10, 0x40)) and len(port.writes) == 1
    assert link.ee_read(0x10, 0) == b"" and len(port.writes) == 1


# ---- what the link reports, and failures of the port ----

def test_every_frame_written_and_every_answer_read_is_reported_once_with_its_time(one_go):
    tx, rx = [], []
    port, link = make_link(prompt(good_answer), one_go, on_tx=lambda t, b: tx.append((t, b)),
                           on_rx=lambda t, b: rx.append((t, b)))
    link.hello()
    link.stats()
    hello_frame, stats_frame = (P.encode_frame(f.type, f.seq, f.payload) for _, f in port.writes)
    ns = 1e9 * 12 / 11_059_200   # one machine cycle
    assert tx == [(0, hello_frame), (round((cycles(0.001) + 12 * BYTE) * ns), stats_frame)]
    hello_end = cycles(0.001) + 12 * BYTE                          # the ACK of HELLO: 6 + type + 5 bytes
    stats_end = hello_end + cycles(0.001) + (6 + 1 + 48) * BYTE
    assert [b for _, b in rx] == [good_answer(port.writes[0][1]), good_answer(port.writes[1][1])]
    assert [t for t, _ in rx] == [round(hello_end * ns), round(stats_end * ns)]
    assert link.now_ns() == round(stats_end * ns) and link.now_s() == stats_end * 12 / 11_059_200


def test_damaged_bytes_are_reported_too(one_go):
    rx = []
    port, link = make_link(lambda f, n: [(0.001, _bad_crc(ack(f)) if n == 1 else ack(f))], one_go,
                           on_rx=lambda t, b: rx.append(b))
    link.start()
    assert b"".join(rx) == _bad_crc(ack(port.writes[0][1])) + ack(port.writes[1][1])


class Broken(TimedPort):
    def __init__(self, one_go, what):
        super().__init__(lambda f, n: [(0.001, ack(f))], one_go)
        self.what = what

    def write(self, data):
        if self.what == "write":
            raise serial.SerialException("device disconnected")
        return super().write(data)

    def take(self, n, limit):
        if self.what == "read":
            raise serial.SerialException("device reports readiness to read but returned no data")
        return super().take(n, limit)


def test_a_failing_port_is_one_line_naming_the_command(one_go):
    with pytest.raises(LinkError) as e:
        RobotLink(Broken(one_go, "write")).start()
    assert str(e.value) == "write to the board failed: device disconnected"
    with pytest.raises(LinkError) as e:
        RobotLink(Broken(one_go, "read")).hello()
    assert str(e.value) == ("read from the board failed during HELLO: device reports readiness to read but "
                            "returned no data")


def test_a_port_without_the_boards_clock_never_reads_in_one_go():
    """The one-go read takes its limits in board cycles: a port offering it without the board's clock (the
    link then counts host nanoseconds) is read with plain reads."""
    class NoClock:
        timeout = 1.0

        def __init__(self):
            self.rx = bytearray()
            self.frames = self

        def read_frame(self, *a):
            raise AssertionError("read_frame on a link without the board's clock")

        def write(self, data):
            f = P.decode_frame(data)
            self.rx += ack(f)

        def read(self, n):
            out = bytes(self.rx[:n])
            del self.rx[:n]
            return out

    link = RobotLink(NoClock())
    link.start()
    assert link.counters.frames_received == 1 and link.caps.board == "real"


# ---- the link's clock ----

def test_the_clock_counts_the_boards_machine_cycles():
    board = BoardClock()
    clock = LinkClock(board)
    assert clock.ticks(1.0) == 921_600 and clock.ticks(2.0) == 1_843_200 and clock.ticks(10.0) == 9_216_000
    assert clock.ticks(0.05) == QUIET and clock.ticks(3.0) == 2_764_800
    assert clock.ticks(1 / CYCLES_PER_S * 1.5) == 2      # at least the time asked: whole cycles, rounded up
    for t in (1, 7, 160, 46_080, 46_081, 921_599, 921_600, 9_216_000, 123_456_789):
        assert clock.ticks(clock.seconds(t)) == t         # ticks -> seconds -> the same ticks
    assert clock.seconds(921_600) == 1.0 and clock.seconds(460_800) == 0.5
    assert clock.ns(921_600) == 1_000_000_000 and clock.ns(1) == 1085 and clock.ns(3) == 3255
    board.cycles = 12_345
    assert clock.now() == 12_345
    board.cycles = 921_600 * 7
    assert clock.now() == 921_600 * 7


def test_without_the_board_the_clock_counts_host_nanoseconds():
    clock = LinkClock()
    assert clock.ticks(1.0) == 1_000_000_000 and clock.ticks(0.05) == 50_000_000 and clock.ticks(2.5e-9) == 3
    assert clock.seconds(2_500_000_000) == 2.5 and clock.ns(123) == 123
    a = clock.now()
    b = clock.now()
    assert 0 <= a <= b < 60 * 10**9      # since the clock was made
    link = RobotLink(type("Port", (), {"timeout": 1.0})())
    assert 0 <= link.now_ns() < 60 * 10**9 and 0 <= link.now_s() < 60


# ---- the port ----

def test_open_port_deasserts_reset_and_powers_the_board():
    port = open_port("loop://", 57600)
    try:
        assert port.is_open and port.dtr is False and port.rts is True
        assert port.baudrate == 57600 and port.timeout == 1.0
    finally:
        port.close()
    reach_board("loop://", 9600)


def test_open_port_errors_are_one_line_naming_the_port(tmp_path):
    with pytest.raises(LinkError) as e:
        open_port("loop://", 115200)
    assert str(e.value) == "cannot open loop://: baud 115200 is not a firmware baud rate (9600, 57600)"
    missing = tmp_path / "ttyUSB9"
    with pytest.raises(LinkError) as e:
        open_port(str(missing), 57600)
    msg = str(e.value)
    assert msg.startswith(f"cannot open {missing}: ") and "No such file or directory" in msg and "\n" not in msg
    with pytest.raises(LinkError) as e:
        reach_board("nosuchscheme://x", 57600)
    assert str(e.value) == "cannot open nosuchscheme://x: invalid URL, protocol 'nosuchscheme' not known"
    image = tmp_path / "missing.ihx"
    with pytest.raises(LinkError) as e:
        open_port(emu_url(image, None, 1), 57600)
    assert str(e.value).startswith(f"cannot open {emu_url(image, None, 1)}: ") and "\n" not in str(e.value)


def test_the_emulated_boards_url():
    """docs/emulator.md, "The link: emu:// URL": image, eeprom and seed, and the line's noise when asked."""
    assert emu_url("fw/robot.ihx", "ee.bin", 3) == "emu://?image=fw/robot.ihx&eeprom=ee.bin&seed=3"
    assert emu_url("a b&c.ihx", None, 0) == "emu://?image=a%20b%26c.ihx&seed=0"
    assert emu_url("r.ihx", "my ee.bin", 7, 0.01, 5) == "emu://?image=r.ihx&eeprom=my%20ee.bin&seed=7&noise=0.01&noise_seed=5"
    assert emu_url("r.ihx", None, 7, 0.0, 5) == "emu://?image=r.ihx&seed=7"
    assert emu_url("r.ihx", None, 7, 0.25) == "emu://?image=r.ihx&seed=7&noise=0.25&noise_seed=0"


def test_a_clean_emulated_line_is_read_a_frame_at_a_time():
    """The emulated board's one-go read (Ability.FRAMES with its clock) replaces the two reads of a frame."""
    port, link = make_link(prompt(good_answer), one_go=True)
    link.hello()
    link.stats()
    assert port.frames.calls == 2 and port.reads == 0
    port, link = make_link(prompt(good_answer), one_go=False)
    link.hello()
    assert port.reads == 2     # the header, then the rest


def test_the_counters_add_up_over_commands(one_go):
    def board(f, n):
        if f.seq == 1:       # START: two answers echoing other types, then (resent) the good one
            return [(0.001, P.encode_frame(P.T_ACK, f.seq, b"\x41"))] if n <= 2 else [(0.001, ack(f))]
        if f.seq == 2:       # STOP (frames 4..6): the header alone, twice, then the good answer
            return [(0.001, ack(f, b"\x01\x02")[:6])] if n <= 5 else [(0.001, ack(f))]
        return []            # HELLO and SAVE: silence
    port, link = make_link(board, one_go)
    link.start()
    link.stop()
    for call in (link.hello, link.save):
        with pytest.raises(LinkTimeout):
            call()
    c = link.counters
    assert (c.commands, c.mismatched_frames, c.truncated_frames, c.retried_commands, c.failed_commands) == (4, 2, 2,
                                                                                                         2, 2)
    assert (c.resends, c.timeouts) == (2 + 2 + 3 + 3, 8)


def test_wait_boot_counts_what_it_drops(one_go):
    stale = [(0.1 * i, P.encode_frame(P.T_ACK, i, bytes([P.T_STOP]))) for i in (1, 2)]
    port = _silent_then(stale + [(0.5, boot())])(one_go)
    link = RobotLink(port)
    link.wait_boot()
    assert link.counters.stale_frames == 2
    for i in (1, 2):
        port.incoming = [(port.now + 1000 + k * BYTE, b) for k, b in enumerate(_bad_crc(boot()))]
        assert link.wait_boot(0.5, lost_ok=True) is None
        assert link.counters.lost_boots == i


def test_a_corrupt_stream_while_waiting_for_boot(one_go):
    port = _silent_then([(0.1, _bad_crc(boot()) * 15 + boot())])(one_go)
    assert RobotLink(port).wait_boot().type == P.T_BOOT
    port = _silent_then([(0.1, _bad_crc(boot()) * 16 + boot())])(one_go)
    with pytest.raises(CorruptStream) as e:
        RobotLink(port).wait_boot()
    assert str(e.value) == "corrupt frame stream from the board during BOOT: CRC mismatch in frame type 0x80 seq 0"


def test_a_frame_complete_in_the_deadlines_last_cycle_counts(one_go):
    """Bytes that have arrived by the deadline count, to the machine cycle."""
    deadline = cycles(0.5)
    frame = boot()
    port = _silent_then([])(one_go)
    port.incoming = [(deadline - 6 + k, b) for k, b in enumerate(frame[:6])] + [(deadline, b) for b in frame[6:]]
    assert RobotLink(port).wait_boot(0.5).type == P.T_BOOT
    port = _silent_then([])(one_go)
    port.incoming = [(deadline - 6 + k, b) for k, b in enumerate(frame[:6])] + [(deadline + 1, b) for b in frame[6:]]
    with pytest.raises(LinkTimeout, match=r"\(6 byte\(s\) of an unfinished frame\)$"):
        RobotLink(port).wait_boot(0.5)


def test_addresses_are_unsigned_16_bits(one_go):
    """EE_READ, Q_READ and EE_WRITE carry `addr u16`: the host sends and checks any 16-bit address (the robot
    refuses one outside its EEPROM, NAK BAD_ARG)."""
    port, link = make_link(prompt(good_answer), one_go)
    assert link.ee_read(0x9000, 2) == b"\x00\x01" and port.writes[-1][1].payload == b"\x00\x90\x02"
    assert link.q_read(0xFFF0, 1) == b"\xf0"
    link.ee_write(0x8000, b"ab")
    assert port.writes[-1][1].payload == b"\x00\x80ab"
    port, link = make_link(prompt(lambda f: nak(f, P.NAK_BAD_ARG)), one_go)
    with pytest.raises(NakError, match="^robot refused EE_READ: NAK BAD_ARG$"):
        link.ee_read(0x8000, 1)


def test_a_malformed_answer_to_a_later_piece_names_that_piece(one_go):
    port, link = make_link(lambda f, n: [(0.001, good_answer(f) if n == 1 else ack(f, b"\x31\x02\x0a"))], one_go)
    with pytest.raises(LinkError) as e:
        link.ee_write(0x0200, bytes(60))
    assert str(e.value) == "EE_WRITE answer for 0x0231+11 is malformed"
    port, link = make_link(lambda f, n: [(0.001, good_answer(f) if n == 1 else ack(f, b"\x30\x01" + bytes(1)))],
                           one_go)
    with pytest.raises(LinkError) as e:
        link.ee_read(0x0100, 50)
    assert str(e.value) == "EE_READ answer for 0x0130+2 is malformed"


def test_an_open_error_without_a_message_is_named_by_its_type(monkeypatch):
    def refuse(*a, **kw):
        raise OSError()

    monkeypatch.setattr(serial, "serial_for_url", refuse)
    with pytest.raises(LinkError) as e:
        open_port("loop://", 57600)
    assert str(e.value) == "cannot open loop://: OSError"

    def refuse_in_lines(*a, **kw):
        raise serial.SerialException("could not open port\nsecond line")

    monkeypatch.setattr(serial, "serial_for_url", refuse_in_lines)
    with pytest.raises(LinkError) as e:
        open_port("loop://", 57600)
    assert str(e.value) == "cannot open loop://: could not open port"


def test_open_port_opens_the_emulated_board_running_and_powered(tmp_path):
    """emu:// (docs/emulator.md): the board of an image runs as soon as the port opens (RST de-asserted, power
    on). The image is one instruction, SJMP to itself (0x80 0xFE), at address 0."""
    image = tmp_path / "spin.ihx"
    image.write_text(":0200000080FE80\n:00000001FF\n")
    port = open_port(emu_url(image, None, 1), 9600)
    try:
        assert port.is_open and port.dtr is False and port.rts is True and port.baudrate == 9600
        port.timeout = 0.25
        assert port.read(1) == b"" and port.probe.cycles >= cycles(0.25)
    finally:
        port.close()
