"""Opening a board and talking to it: the host side of docs/protocol.md over any pyserial port.

One code path for the three kinds of board: the emulated board in process (``emu://`` URL), an emulator in
another process (the pseudo-terminal of ``python -m emulator serve --pty``) and the real robot
(``/dev/ttyUSB0``), all opened with ``serial.serial_for_url``. What only the emulated board offers (memory
probe, stepper coils, emulated time) is bound as ``link.caps`` (rig/board/capabilities.py) when the link opens.

Robustness: commands are numbered (SEQ 1..255, never 0), every wait has a deadline and a clear error; a
command whose answer does not come, comes damaged or is a NAK for a damaged frame is sent again with the
same SEQ (bounded: MAX_ATTEMPTS; the firmware answers a repeat from its cache, never executing twice); an
answer with a stale SEQ is dropped; a BOOT frame in the middle of a command raises RobotReset so the runner
can resynchronise. ``link.counters`` counts what the line did.
"""

from __future__ import annotations

import enum
import functools
import math
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import serial

from rig.board import protocol as P
from rig.board.capabilities import Ability, bind
from rig.board.mcu import CLOCKS_PER_MACHINE_CYCLE
from rig.board.settings import check_port
from rig.errors import LinkError, UsageError

# Seconds (emulated on the emulated board) to wait for an answer. A SENSOR ACK comes after the motors
# finished the move (a half turn plus a diagonal is 89 half-steps of STEP_PERIOD_MS); SAVE/LOAD/STATS touch
# up to two 8 KB slots of EEPROM with 5 ms page writes.
COMMAND_TIMEOUT_S = 1.0
SENSOR_TIMEOUT_S = 2.0
EEPROM_TIMEOUT_S = 10.0
BOOT_TIMEOUT_S = 3.0
# Consecutive malformed frames (CRC, length) from the robot, over all attempts of one command, before the
# stream counts as corrupt (a wrong baud rate, not noise: a damaged frame rarely yields more than two).
MAX_STREAM_ERRORS = 16
# Sends of one command (the first and the resends with the same SEQ) before the link gives up. At a 1 %
# byte-error rate the longest exchange (Q_READ of 48 bytes: 9 + 57 bytes) fails one attempt in two:
# 24 attempts all failing is ~2e-8. Attempts that hear nothing at all (a board gone) end it sooner.
MAX_ATTEMPTS = 24
MAX_SILENT_ATTEMPTS = 4
# After a damaged frame, the line must stay quiet this long before the command is sent again (the rest of a
# damaged frame and the robot's NAKs for it arrive first); it is also how long a frame's bytes may stop
# before the frame counts as truncated (the robot's own limit is INTERBYTE_TIMEOUT_MS).
REPLY_GAP_S = 2.5 * P.INTERBYTE_TIMEOUT_MS / 1000
RESEND_TIMEOUT = "timeout"
# Seconds -> ticks rounds up after scaling by this: ticks converted to seconds come back as the same count
# (as the emulated port's own conversion: emulator/board.py seconds_to_cycles)
SECONDS_ROUNDING = 1 - 1e-12
# EE_READ/Q_READ length limit: the ACK carries type + addr u16 + data within MAX_PAYLOAD.
EE_ACCESS_MAX_LEN = P.MAX_PAYLOAD - 3
# NAKs for a frame that arrived damaged (never acted on): the command is sent again.
RETRYABLE_NAKS = (P.NAK_BAD_CRC, P.NAK_BAD_LEN, P.NAK_TRUNCATED)
# The protocol's frames as Ability.FRAMES reads them: (overhead, start byte, index of the length, largest length)
FRAME_RULE = (P.FRAME_OVERHEAD, P.SOF, P.LENGTH_AT, P.MAX_PAYLOAD)
EEPROM_TYPES = (P.T_SAVE, P.T_LOAD, P.T_STATS, P.T_STATS_CLEAR, P.T_EE_WRITE, P.T_EE_READ, P.T_CONFIG)


class LinkTimeout(LinkError):
    pass


class CorruptStream(LinkError):
    pass


class NakError(LinkError):
    def __init__(self, command: int, reason: int):
        self.command, self.reason = command, reason
        super().__init__(f"robot refused {P.TYPE_NAMES.get(command, hex(command))}: NAK "
                         f"{P.NAK_NAMES.get(reason, reason)}")


class RobotReset(LinkError):
    """The robot sent BOOT while a command was outstanding: it reset (RAM state lost)."""

    def __init__(self, boot: P.Frame, during: str):
        self.boot = boot
        super().__init__(f"robot reset (BOOT, cause {boot.payload[2] if len(boot.payload) > 2 else '?'}) "
                         f"during {during}")


class Wait(enum.Enum):
    """Why RobotLink._poll returned without a frame."""
    TIMEOUT = "timeout"
    DAMAGED = "damaged"
    TRUNCATED = "truncated"
    QUIET = "quiet"


@dataclass
class LinkCounters:
    """What the line did to the link's frames (the run's /link/health channel and summary)."""
    commands: int = 0          # commands sent (each once, however many attempts)
    frames_received: int = 0   # valid frames from the robot (answers, late or repeated answers, BOOT)
    retried_commands: int = 0  # commands answered only after one or more resends
    resends: int = 0           # frames sent again with the same SEQ
    failed_commands: int = 0   # commands with no valid answer after MAX_ATTEMPTS
    timeouts: int = 0          # attempts with no answer in time (the command or its answer lost)
    line_naks: int = 0         # NAK BAD_CRC/BAD_LEN/TRUNCATED: the robot received a damaged frame
    corrupt_frames: int = 0    # malformed frames from the robot (bad CRC or length)
    truncated_frames: int = 0  # frames from the robot whose bytes stopped coming
    mismatched_frames: int = 0  # valid frames with our SEQ echoing another command type
    stale_frames: int = 0      # valid frames answering nothing outstanding (late or repeated answers)
    skipped_bytes: int = 0     # bytes outside any frame
    lost_boots: int = 0        # BOOT frames lost on the line (the reset cause came from HELLO)

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Hello:
    version_major: int
    version_minor: int
    reset_cause: int
    mode: int
    method: int


@dataclass(frozen=True)
class SlotReply:
    slot: int  # 0 = A, 1 = B, 0xFF = none
    generation: int


def emu_url(image: str | Path, eeprom: str | Path | None, seed: int, line_noise: float | None = None,
            line_seed: int = 0, engine: str | None = None) -> str:
    """The emu:// URL of the emulated board; line_noise = the fraction of bytes damaged on the line (bit
    flipped, lost or doubled, in both directions, seeded by line_seed: docs/emulator.md); engine = the
    emulator's engine (None: its default)."""
    q = f"emu://?image={quote(str(image))}"
    if eeprom is not None:
        q += f"&eeprom={quote(str(eeprom))}"
    q += f"&seed={seed}"
    if line_noise:
        q += f"&noise={line_noise!r}&noise_seed={line_seed}"
    if engine is not None:
        q += f"&engine={engine}"
    return q


def open_port(url: str, baud: int) -> serial.SerialBase:
    """Open any board. DTR is de-asserted before opening (it drives RST: asserted = held in reset) and RTS
    asserted (on the rig's bench supply and the emulator: RTS = power)."""
    try:  # the same checks as a scenario's robot: section (rig/board/settings.py)
        check_port(url, baud)
    except UsageError as e:
        raise LinkError(f"cannot open {url}: {str(e).removeprefix(url + ': ')}") from None
    if url.startswith("emu://"):
        import emulator.urlhandler  # noqa: F401 - registers the emu:// scheme with pyserial
    try:
        port = serial.serial_for_url(url, baudrate=baud, timeout=COMMAND_TIMEOUT_S, do_not_open=True)
        port.dtr = False
        port.rts = True
        port.open()
    except (serial.SerialException, OSError, ValueError) as e:
        raise LinkError(f"cannot open {url}: {str(e).splitlines()[0] if str(e) else type(e).__name__}") from None
    return port


def reach_board(url: str, baud: int) -> None:
    """The port opens (LinkError, one line, if not): checked once before many runs on it."""
    open_port(url, baud).close()


class LinkClock:
    """The link's time as an integer count of ticks: the emulated board's machine cycles (its BoardClock),
    else host nanoseconds since the link opened. Deadlines and waits are tick counts; seconds and log
    nanoseconds are made from them only at the edges (a read's timeout, a message's time stamp)."""

    def __init__(self, board_clock=None):
        if board_clock is not None:
            self._clock_hz = board_clock.clock_hz
            self._per_s = (board_clock.clock_hz, CLOCKS_PER_MACHINE_CYCLE)   # machine cycles per second
            # the board's cycle count (read before and after every read: a C partial, no Python frame)
            self.now: Callable[[], int] = functools.partial(getattr, board_clock, "cycles")
        else:
            self._clock_hz = None
            self._per_s = (1_000_000_000, 1)
            t0 = time.monotonic_ns()
            self.now = lambda: time.monotonic_ns() - t0
        self._ticks: dict[float, int] = {}
        if board_clock is not None:
            self.now_ns = self._board_now_ns()

    def _board_now_ns(self) -> Callable[[], int]:
        """now_ns on the board's clock, one closure: a message's time stamp, four every learning step, two by
        two at the same cycle (a step's SENSORS message and its frame sent; the answer read and its ACTION
        message): the last conversion is kept."""
        now, per, hz = self.now, CLOCKS_PER_MACHINE_CYCLE, self._clock_hz
        last = [-1, 0]   # (ticks, ns)

        def now_ns() -> int:
            ticks = now()
            if ticks != last[0]:
                last[0], last[1] = ticks, round(ticks * per / hz * 1e9)   # the expression of ns(), alike
            return last[1]
        return now_ns

    def ticks(self, seconds: float) -> int:
        """Whole ticks of at least `seconds` (each of the link's few timeouts is converted once)."""
        t = self._ticks.get(seconds)
        if t is None:
            num, den = self._per_s
            t = self._ticks[seconds] = math.ceil(seconds * num / den * SECONDS_ROUNDING)
        return t

    def seconds(self, ticks: int) -> float:
        if self._clock_hz is not None:
            return ticks * CLOCKS_PER_MACHINE_CYCLE / self._clock_hz   # the board's own time_s formula
        return ticks / 1e9

    def ns(self, ticks: int) -> int:
        if self._clock_hz is not None:
            return round(ticks * CLOCKS_PER_MACHINE_CYCLE / self._clock_hz * 1e9)
        return ticks

    def now_ns(self) -> int:
        """ns(now()) (a message's time stamp; on the board's clock the instance's closure, _board_now_ns)."""
        return self.ns(self.now())


class RobotLink:
    """Protocol client over an open port. ``on_tx``/``on_rx`` get (t_ns, bytes) for the serial log."""

    def __init__(self, port: serial.SerialBase, on_tx: Callable[[int, bytes], None] | None = None,
                 on_rx: Callable[[int, bytes], None] | None = None):
        self.port = port
        self.caps = bind(port)
        self.clock = LinkClock(self.caps.get(Ability.CLOCK) if self.caps.has(Ability.CLOCK) else None)
        self._gap_ticks = self.clock.ticks(REPLY_GAP_S)
        self._sensor_ticks = self.clock.ticks(SENSOR_TIMEOUT_S)
        self.now_ns = self.clock.now_ns   # the method below without its frame (the runner stamps every message)
        # the emulated board on a clean line reads a frame's first bytes and its rest in one go (_poll), with
        # its limits in board cycles: the clock's ticks (a board with the one has the other)
        self._read_frame = (self.caps.get(Ability.FRAMES).read_frame
                            if self.caps.has(Ability.FRAMES) and self.caps.has(Ability.CLOCK) else None)
        self.on_tx, self.on_rx = on_tx, on_rx
        self.on_retry: Callable[[int, dict], None] | None = None   # (t_ns, what a retried command went through)
        self.decoder = P.FrameDecoder()
        self._frames: list[P.Frame] = []
        self._seq = 0
        self._consecutive_errors = 0
        self.counters = LinkCounters()
        self.boots: list[P.Frame] = []
        self._rx_pending = bytearray()

    # ---- time ----
    def now_s(self) -> float:
        """Emulated seconds on the emulated board, host seconds since the link opened otherwise."""
        return self.clock.seconds(self.clock.now())

    def now_ns(self) -> int:
        return self.clock.now_ns()

    # ---- bytes ----
    def _write(self, data: bytes) -> None:
        if self.on_tx:
            self.on_tx(self.now_ns(), data)
        try:
            self.port.write(data)
        except serial.SerialException as e:
            raise LinkError(f"write to the board failed: {e}") from None

    def _flush_rx(self) -> None:
        """Report the bytes read since the last report as one piece (one log message per answer, not per
        read: the link reads a frame in two or three pieces)."""
        if self.on_rx:   # (the bytes are kept only for an on_rx; the caller flushes only when there are some)
            self.on_rx(self.now_ns(), bytes(self._rx_pending))
        self._rx_pending.clear()

    def _poll(self, deadline: int, damaged: bool, what: str,
              first: tuple[bytes, bool] | None = None) -> P.Frame | Wait:
        """The next valid frame from the board, or why there is none: the deadline passed (TIMEOUT), a
        malformed frame arrived (DAMAGED), the line stayed quiet for REPLY_GAP_S after damage (QUIET), or a
        frame's bytes stopped coming for REPLY_GAP_S (TRUNCATED: the partial frame is dropped). `deadline` is
        in the clock's ticks. The bytes read are reported (on_rx) as one piece when it returns. `first`: the
        result of the read_frame this poll would make first, made already (sensor's short way, which made it
        with nothing pending, undamaged, before `deadline`)."""
        try:
            c, port, decoder, pending = self.counters, self.port, self.decoder, self._frames
            now, read_frame, gap_ticks = self.clock.now, self._read_frame, self._gap_ticks
            while not pending:
                if first is not None:
                    (data, rest_read), first, gap = first, None, None
                else:
                    remaining = deadline - now()
                    if remaining <= 0:
                        return Wait.TIMEOUT
                    gap = gap_ticks if damaged or decoder.pending else None
                    wait = remaining if gap is None or remaining < gap else gap
                    try:
                        if gap is None and read_frame is not None:
                            # a frame's first bytes, and when they start a longer frame its rest within the gap:
                            # the two reads of the branch below, in one go
                            data, rest_read = read_frame(FRAME_RULE, deadline, gap_ticks)
                        else:
                            port.timeout = self.clock.seconds(wait)   # the edge: pyserial counts seconds
                            data, rest_read = port.read(decoder.needed()), False
                    except serial.SerialException as e:
                        raise LinkError(f"read from the board failed during {what}: {e}") from None
                if not data:
                    if gap is None or wait >= remaining:
                        continue  # the deadline check above ends it
                    if decoder.pending:
                        decoder.drop_pending()
                        c.truncated_frames += 1
                        return Wait.TRUNCATED
                    return Wait.QUIET
                if self.on_rx is not None:
                    self._rx_pending += data
                skipped = decoder.skipped
                frames, errors = decoder.feed(data)
                noise = decoder.skipped - skipped   # bytes outside any frame: a damaged SOF, or garbage
                if frames:
                    pending.extend(frames)
                    c.frames_received += len(frames)
                    self._consecutive_errors = 0
                if noise:
                    c.skipped_bytes += noise
                    if not frames and not errors:
                        return Wait.DAMAGED
                if errors:
                    c.corrupt_frames += len(errors)
                    self._consecutive_errors += len(errors)
                    if self._consecutive_errors >= MAX_STREAM_ERRORS:
                        raise CorruptStream(f"corrupt frame stream from the board during {what}: {errors[-1]}")
                    if not frames:
                        return Wait.DAMAGED
                if rest_read and len(data) == P.FRAME_OVERHEAD and now() < deadline:
                    decoder.drop_pending()     # the read of the rest got nothing within the gap (as above)
                    c.truncated_frames += 1
                    return Wait.TRUNCATED
            return pending.pop(0)
        finally:
            if self._rx_pending:
                self._flush_rx()

    # ---- commands ----
    def _new_seq(self) -> int:
        self._seq = self._seq % 255 + 1
        return self._seq

    def command(self, ftype: int, payload: bytes = b"", timeout_s: float | None = None) -> bytes:
        """Send one command, return the ACK result (after the echoed type).

        The same frame (same SEQ) is sent again, up to MAX_ATTEMPTS times in all, when no answer came within
        timeout_s, when the robot NAKs a damaged frame (BAD_CRC, BAD_LEN, TRUNCATED, whatever SEQ and type
        that NAK carries: they are the damaged frame's), when the answer with our SEQ echoes another type, or
        when a malformed or truncated frame arrived and the line then went quiet. The firmware answers a
        repeated SEQ from its cache without executing the command again (docs/protocol.md, "Repeated
        commands"), so a resend never steps, saves or writes twice. Raises NakError for any other NAK,
        RobotReset on a BOOT, LinkTimeout or CorruptStream when every attempt failed."""
        name = P.TYPE_NAMES.get(ftype) or hex(ftype)
        if timeout_s is None:
            timeout_s = EEPROM_TIMEOUT_S if ftype in EEPROM_TYPES else (
                SENSOR_TIMEOUT_S if ftype == P.T_SENSOR else COMMAND_TIMEOUT_S)
        self.counters.commands += 1
        seq = self._new_seq()
        frame = P.encode_frame(ftype, seq, payload)
        self._consecutive_errors = 0
        return self._attempts(ftype, seq, frame, name, timeout_s, None)

    def _attempts(self, ftype: int, seq: int, frame: bytes, name: str, timeout_s: float,
                  first: tuple[bytes, bool, int] | None) -> bytes:
        """command's sends and waits of `frame`; `first`: its first send made already, with the first read of
        the answer and that wait's deadline (sensor's short way)."""
        c = self.counters
        reasons: list[str] = []
        silent = 0
        for attempt in range(MAX_ATTEMPTS):
            if silent >= MAX_SILENT_ATTEMPTS:
                break
            if attempt:
                c.resends += 1
            if first is None:
                self._write(frame)
            answer = self._await(ftype, seq, name, timeout_s, first)
            first = None
            if isinstance(answer, P.Frame):
                if reasons:
                    c.retried_commands += 1
                    if self.on_retry:
                        self.on_retry(self.now_ns(), {"command": name, "seq": seq, "attempts": attempt + 1,
                                                      "reasons": reasons, "counters": c.as_dict()})
                if answer.type == P.T_ACK:
                    return answer.payload[1:]
                raise NakError(ftype, answer.payload[1] if len(answer.payload) > 1 else 0)
            reasons.append(answer)
            silent = silent + 1 if answer == RESEND_TIMEOUT else 0
        c.failed_commands += 1
        detail = f"{len(reasons)} attempts ({', '.join(reasons)})"
        if all(r == RESEND_TIMEOUT for r in reasons):
            raise LinkTimeout(f"no answer to {name} within {timeout_s:g} s, {detail}")
        raise LinkError(f"no valid answer to {name} (seq {seq}) after {detail}")

    def _await(self, ftype: int, seq: int, name: str, timeout_s: float,
               first: tuple[bytes, bool, int] | None = None) -> P.Frame | str:
        """Wait for the answer to the frame just sent: the ACK/NAK frame, or why to send it again. `first`:
        the wait's first read made already, and its deadline."""
        c = self.counters
        if first is None:
            deadline, read = self.clock.now() + self.clock.ticks(timeout_s), None
        else:
            deadline, read = first[2], first[:2]
        damaged: str | None = None
        while True:
            got = self._poll(deadline, damaged is not None, name, read)
            read = None
            if isinstance(got, P.Frame):
                if got.type == P.T_BOOT:
                    self.boots.append(got)
                    raise RobotReset(got, name)
                if got.type == P.T_NAK and len(got.payload) > 1 and got.payload[1] in RETRYABLE_NAKS:
                    c.line_naks += 1   # the robot got a damaged frame: ours, or line garbage
                    damaged = damaged or f"NAK {P.NAK_NAMES[got.payload[1]]}"
                    continue
                if got.seq != seq or got.type not in (P.T_ACK, P.T_NAK):
                    c.stale_frames += 1
                    continue
                if not got.payload or got.payload[0] != ftype:
                    c.mismatched_frames += 1
                    damaged = damaged or (f"answer echoes type "
                                          f"{got.payload[0] if got.payload else 'nothing'}")
                    continue
                return got
            if got is Wait.TIMEOUT:
                c.timeouts += 1
                return damaged or RESEND_TIMEOUT
            if got is Wait.DAMAGED:
                damaged = damaged or "malformed frame"
            elif got is Wait.TRUNCATED:
                damaged = damaged or "truncated frame"
            else:   # Wait.QUIET: _poll waits for a quiet line only after damage
                return damaged

    def wait_boot(self, timeout_s: float = BOOT_TIMEOUT_S, lost_ok: bool = False) -> P.Frame | None:
        """Wait for the robot's BOOT frame (after power-on or reset); other frames are dropped. With lost_ok,
        a wait that saw only damaged frames returns None (the BOOT was lost on the line: HELLO tells the
        reset cause) instead of raising LinkTimeout."""
        deadline = self.clock.now() + self.clock.ticks(timeout_s)
        damaged = False
        while True:
            got = self._poll(deadline, False, "BOOT")
            if isinstance(got, P.Frame):
                if got.type == P.T_BOOT:
                    self.boots.append(got)
                    return got
                self.counters.stale_frames += 1
            elif got is Wait.TIMEOUT:
                if lost_ok and damaged:
                    self.counters.lost_boots += 1
                    return None
                raise LinkTimeout(f"no answer to BOOT within {timeout_s:g} s"
                                  + (f" ({self.decoder.pending} byte(s) of an unfinished frame)"
                                     if self.decoder.pending else ""))
            else:
                damaged = True

    def discard_input(self) -> None:
        """Forget everything received so far (after a power cut: half a frame may be left)."""
        self._frames.clear()
        self.decoder = P.FrameDecoder()
        self.port.reset_input_buffer()

    # ---- typed helpers ----
    def hello(self) -> Hello:
        r = self.command(P.T_HELLO)
        if len(r) != 5:
            raise LinkError(f"HELLO answer of {len(r)} bytes, expected 5")
        return Hello(*r)

    def configure(self, config: P.Config) -> None:
        self.command(P.T_CONFIG, config.encode())

    def start(self) -> None:
        self.command(P.T_START)

    def stop(self) -> None:
        self.command(P.T_STOP)

    def _slot(self, ftype: int) -> SlotReply:
        r = self.command(ftype)
        if len(r) != 3:
            raise LinkError(f"{P.TYPE_NAMES[ftype]} answer of {len(r)} bytes, expected 3")
        slot, gen = struct.unpack("<BH", r)
        return SlotReply(slot, gen)

    def save(self) -> SlotReply:
        return self._slot(P.T_SAVE)

    def load(self) -> SlotReply:
        return self._slot(P.T_LOAD)

    def stats(self) -> bytes:
        r = self.command(P.T_STATS)
        if len(r) != P.STATS_LEN:
            raise LinkError(f"STATS answer of {len(r)} bytes, expected {P.STATS_LEN}")
        return r

    def stats_clear(self) -> None:
        self.command(P.T_STATS_CLEAR)

    def sensor(self, cell: int, proximity: int, flags: int, energy: int) -> P.SensorReply:
        """One learning step's exchange. On a board that reads whole frames (the emulated one on a clean
        line), with nothing received and unread, the short way: the frame sent, one read, and when that is
        exactly the valid ACK (P.sensor_ack) the reply, with what command and its waits would have counted and
        logged; anything else read goes on the long way from there (command's attempts and checks)."""
        read_frame = self._read_frame
        if read_frame is not None and not self._frames and not self.decoder.pending:
            self.counters.commands += 1
            seq = self._new_seq()
            frame = P.encode_sensor_frame(seq, cell, proximity, flags, energy)
            self._consecutive_errors = 0
            self._write(frame)
            deadline = self.clock.now() + self._sensor_ticks
            try:
                data, rest_read = read_frame(FRAME_RULE, deadline, self._gap_ticks)
            except serial.SerialException as e:
                raise LinkError(f"read from the board failed during SENSOR: {e}") from None
            reply = P.sensor_ack(data, seq)
            if reply is not None:
                self.counters.frames_received += 1
                if self.on_rx is not None:
                    self.on_rx(self.now_ns(), data)
                return reply
            r = self._attempts(P.T_SENSOR, seq, frame, P.TYPE_NAMES[P.T_SENSOR], SENSOR_TIMEOUT_S,
                               (data, rest_read, deadline))
        else:
            r = self.command(P.T_SENSOR, P.encode_sensor(cell, proximity, flags, energy))
        try:
            return P.SensorReply.decode(r)
        except P.ProtocolError as e:
            raise LinkError(str(e)) from None

    def _read_block(self, ftype: int, addr: int, n: int) -> bytes:
        out = bytearray()
        while len(out) < n:
            k = min(EE_ACCESS_MAX_LEN, n - len(out))
            a = addr + len(out)
            r = self.command(ftype, struct.pack("<HB", a, k))
            if len(r) != 2 + k or struct.unpack_from("<H", r)[0] != a:
                raise LinkError(f"{P.TYPE_NAMES[ftype]} answer for {a:#06x}+{k} is malformed")
            out += r[2:]
        return bytes(out)

    def ee_read(self, addr: int, n: int) -> bytes:
        return self._read_block(P.T_EE_READ, addr, n)

    def q_read(self, offset: int, n: int) -> bytes:
        return self._read_block(P.T_Q_READ, offset, n)

    def ee_write(self, addr: int, data: bytes) -> None:
        max_data = P.MAX_PAYLOAD - 2
        for i in range(0, len(data), max_data):
            chunk = data[i:i + max_data]
            r = self.command(P.T_EE_WRITE, struct.pack("<H", addr + i) + chunk)
            if len(r) != 3 or struct.unpack("<HB", r) != (addr + i, len(chunk)):
                raise LinkError(f"EE_WRITE answer for {addr + i:#06x}+{len(chunk)} is malformed")

    def close(self) -> None:
        try:
            self.port.close()
        except (serial.SerialException, OSError):
            pass
