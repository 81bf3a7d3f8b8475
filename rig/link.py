"""Opening a board and talking to it: the host side of docs/protocol.md over any pyserial port.

One code path for the three kinds of board: the emulated board in process (``emu://`` URL), an emulator in
another process (the pseudo-terminal of ``python -m emulator serve --pty``) and the real robot
(``/dev/ttyUSB0``), all opened with ``serial.serial_for_url``. What only the emulated board offers (memory
probe, stepper coils, emulated time) is bound as ``link.caps`` (rig/capabilities.py) when the link opens.

Robustness: commands are numbered (SEQ 1..255, never 0), every wait has a deadline and a clear error, a
command NAK'd BAD_CRC or TRUNCATED (never acted on) is sent once more, an answer with a stale SEQ is dropped,
and a BOOT frame in the middle of a command raises RobotReset so the runner can resynchronise.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

import serial

from rig import protocol as P
from rig.capabilities import Ability, bind

# Seconds (emulated on the emulated board) to wait for an answer. A SENSOR ACK comes after the motors
# finished the move (a half turn plus a diagonal is 89 half-steps of STEP_PERIOD_MS); SAVE/LOAD/STATS touch
# up to two 8 KB slots of EEPROM with 5 ms page writes.
COMMAND_TIMEOUT_S = 1.0
SENSOR_TIMEOUT_S = 2.0
EEPROM_TIMEOUT_S = 10.0
BOOT_TIMEOUT_S = 3.0
# Consecutive malformed frames (CRC, length) from the robot before the stream counts as corrupt.
MAX_STREAM_ERRORS = 8
# EE_READ/Q_READ length limit: the ACK carries type + addr u16 + data within MAX_PAYLOAD.
EE_ACCESS_MAX_LEN = P.MAX_PAYLOAD - 3
RETRYABLE_NAKS = (P.NAK_BAD_CRC, P.NAK_TRUNCATED)
EEPROM_TYPES = (P.T_SAVE, P.T_LOAD, P.T_STATS, P.T_STATS_CLEAR, P.T_EE_WRITE, P.T_EE_READ, P.T_CONFIG)


class LinkError(Exception):
    """The board did not answer as the protocol says (one line, naming the command)."""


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


def emu_url(image: str | Path, eeprom: str | Path | None, seed: int) -> str:
    q = f"emu://?image={quote(str(image))}"
    if eeprom is not None:
        q += f"&eeprom={quote(str(eeprom))}"
    return q + f"&seed={seed}"


def open_port(url: str, baud: int) -> serial.SerialBase:
    """Open any board. DTR is de-asserted before opening (it drives RST: asserted = held in reset) and RTS
    asserted (on the rig's bench supply and the emulator: RTS = power)."""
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


class RobotLink:
    """Protocol client over an open port. ``on_tx``/``on_rx`` get (t_ns, bytes) for the serial log."""

    def __init__(self, port: serial.SerialBase, on_tx: Callable[[int, bytes], None] | None = None,
                 on_rx: Callable[[int, bytes], None] | None = None):
        self.port = port
        self.caps = bind(port)
        self._clock = self.caps.get(Ability.CLOCK) if self.caps.has(Ability.CLOCK) else None
        self.on_tx, self.on_rx = on_tx, on_rx
        self.decoder = P.FrameDecoder()
        self._frames: list[P.Frame] = []
        self._seq = 0
        self._t0 = time.monotonic()
        self.stream_errors = 0
        self.stale_frames = 0
        self.retries = 0
        self.boots: list[P.Frame] = []
        self._rx_pending = bytearray()

    # ---- time ----
    def now_s(self) -> float:
        """Emulated seconds on the emulated board, host seconds since the link opened otherwise."""
        return self._clock.time_s if self._clock is not None else time.monotonic() - self._t0

    def now_ns(self) -> int:
        return round(self.now_s() * 1e9)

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
        if self._rx_pending and self.on_rx:
            self.on_rx(self.now_ns(), bytes(self._rx_pending))
        self._rx_pending.clear()

    def _next_frame(self, deadline: float, what: str) -> P.Frame:
        try:
            return self._next_frame_unreported(deadline, what)
        finally:
            self._flush_rx()

    def _next_frame_unreported(self, deadline: float, what: str) -> P.Frame:
        consecutive_errors = 0
        while not self._frames:
            remaining = deadline - self.now_s()
            if remaining <= 0:
                raise LinkTimeout(f"no answer to {what} within {self._budget:g} s"
                                  + (f" ({self.decoder.pending} byte(s) of an unfinished frame)"
                                     if self.decoder.pending else ""))
            self.port.timeout = remaining
            try:
                data = self.port.read(self.decoder.needed())
            except serial.SerialException as e:
                raise LinkError(f"read from the board failed during {what}: {e}") from None
            if not data:
                continue
            self._rx_pending += data
            frames, errors = self.decoder.feed(data)
            self._frames.extend(frames)
            if errors:
                self.stream_errors += len(errors)
                consecutive_errors += len(errors)
                if consecutive_errors >= MAX_STREAM_ERRORS:
                    raise CorruptStream(f"corrupt frame stream from the board during {what}: {errors[-1]}")
            elif frames:
                consecutive_errors = 0
        return self._frames.pop(0)

    # ---- commands ----
    def _new_seq(self) -> int:
        self._seq = self._seq % 255 + 1
        return self._seq

    def command(self, ftype: int, payload: bytes = b"", timeout_s: float | None = None) -> bytes:
        """Send one command, return the ACK result (after the echoed type). Retries once after a NAK
        BAD_CRC/TRUNCATED; raises NakError, LinkTimeout, CorruptStream or RobotReset."""
        name = P.TYPE_NAMES.get(ftype, hex(ftype))
        if timeout_s is None:
            timeout_s = EEPROM_TIMEOUT_S if ftype in EEPROM_TYPES else (
                SENSOR_TIMEOUT_S if ftype == P.T_SENSOR else COMMAND_TIMEOUT_S)
        for attempt in (1, 2):
            seq = self._new_seq()
            self._write(P.encode_frame(ftype, seq, payload))
            self._budget = timeout_s
            deadline = self.now_s() + timeout_s
            while True:
                f = self._next_frame(deadline, name)
                if f.type == P.T_BOOT:
                    self.boots.append(f)
                    raise RobotReset(f, name)
                if f.seq != seq or f.type not in (P.T_ACK, P.T_NAK):
                    self.stale_frames += 1
                    continue
                if not f.payload or f.payload[0] != ftype:
                    raise LinkError(f"answer to {name} (seq {seq}) echoes type "
                                    f"{f.payload[0] if f.payload else 'nothing'}")
                if f.type == P.T_ACK:
                    return f.payload[1:]
                reason = f.payload[1] if len(f.payload) > 1 else 0
                if reason in RETRYABLE_NAKS and attempt == 1:
                    self.retries += 1
                    break
                raise NakError(ftype, reason)
        raise AssertionError("unreachable")

    def wait_boot(self, timeout_s: float = BOOT_TIMEOUT_S) -> P.Frame:
        """Wait for the robot's BOOT frame (after power-on or reset); other frames are dropped."""
        self._budget = timeout_s
        deadline = self.now_s() + timeout_s
        while True:
            f = self._next_frame(deadline, "BOOT")
            if f.type == P.T_BOOT:
                self.boots.append(f)
                return f
            self.stale_frames += 1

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
