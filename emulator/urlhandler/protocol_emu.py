"""pyserial URL handler `emu://`: the emulated mini-robot board in this process, in virtual time.

    emu://?image=firmware/robot.ihx&eeprom=PATH&seed=1&xram=32768&clock=11059200&engine=native

The parameters, the timing of write/read/flush, DTR (reset), RTS (power), `link.probe` and the line faults
(line_noise.py) are docs/emulator.md, "The link: `emu://` URL (pyserial)".
"""

from __future__ import annotations

import urllib.parse
from operator import attrgetter

from serial.serialutil import (
    EIGHTBITS,
    PARITY_NONE,
    STOPBITS_ONE,
    PortNotOpenError,
    SerialBase,
    SerialException,
    to_bytes,
)

from emulator.board import (
    HELD_IN_RESET,
    POWERED_DOWN,
    POWERED_OFF,
    Board,
    EmulatorError,
)
from emulator.devices.eeprom24c256 import BYTE_LOG, EepromFileError
from emulator.engines import engine_problem
from emulator.native import NativeBuildError
from emulator.pins import CLOCK_HZ, XRAM_SIZE
from emulator.urlhandler import line_noise

SCHEME = "emu"
# read() with timeout=None gives up after this much emulated time without the requested bytes.
READ_WITHOUT_TIMEOUT_LIMIT_S = 60.0
IRAM_SIZE = 256
URL_PARAMETERS = ("image", "eeprom", "seed", "xram", "clock", "engine", *line_noise.PARAMETERS)


def _int_parameter(name: str, text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise SerialException(f"emu:// parameter {name}={text!r} is not an integer") from None


def parse_url(url: str) -> dict:
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != SCHEME:
        raise SerialException(f"not an emu:// URL: {url!r}")
    if parts.netloc or parts.path not in ("", "/"):
        raise SerialException(f"emu:// takes its settings as query parameters (emu://?image=...), got {url!r}")
    options = {"image": None, "eeprom": None, "seed": 0, "xram": XRAM_SIZE, "clock": CLOCK_HZ, "engine": None}
    noise_values: dict[str, str] = {}
    for name, values in urllib.parse.parse_qs(parts.query, keep_blank_values=True, strict_parsing=False).items():
        if name not in URL_PARAMETERS:
            raise SerialException(f"emu:// unknown parameter {name!r} (known: {', '.join(URL_PARAMETERS)})")
        value = values[-1]
        if name in line_noise.PARAMETERS:
            noise_values[name] = value
        elif name in ("image", "eeprom"):
            options[name] = value
        elif name == "engine":
            problem = engine_problem(value)
            if problem:
                raise SerialException(f"emu:// parameter engine={value!r}: {problem}")
            options[name] = value
        else:
            options[name] = _int_parameter(name, value)
    if not options["image"]:
        raise SerialException(f"emu:// needs an image parameter (emu://?image=robot.ihx), got {url!r}")
    try:
        options["noise"] = line_noise.NoiseSettings.from_query(noise_values)
    except line_noise.LineNoiseError as exc:
        raise SerialException(f"emu:// {exc}") from None
    return options


class Probe:
    """Emulator-only view of the board (docs/emulator.md). Reading runs nothing and changes nothing."""

    def __init__(self, board: Board):
        self._board = board

    # attrgetter: the link reads the board's time at every read, and a C getter runs no Python frame
    cycles = property(attrgetter("_board.cycles"))
    clock_hz = property(lambda self: self._board.clock_hz)
    time_s = property(lambda self: self._board.time_s)
    power_cycles = property(lambda self: self._board.power_cycles)

    def read_xram(self, addr: int, n: int) -> bytes:
        xram = self._board.core.xram
        if addr < 0 or n < 0 or addr + n > len(xram):
            raise ValueError(f"read_xram({addr:#x}, {n}) outside the {len(xram)}-byte XRAM")
        return bytes(xram[addr:addr + n])

    def read_iram(self, addr: int, n: int) -> bytes:
        if addr < 0 or n < 0 or addr + n > IRAM_SIZE:
            raise ValueError(f"read_iram({addr:#x}, {n}) outside the 256-byte internal RAM")
        return bytes(self._board.core.iram[addr:addr + n])

    def motor_steps(self) -> tuple[int, int]:
        return self._board.motors

    def motor_faults(self) -> list[str]:
        return [str(f) for f in self._board.motor_faults]

    def max_sp(self) -> int:
        return int(self._board.core.max_sp)

    def eeprom_image(self) -> bytes:
        eeprom = self._board.eeprom
        eeprom.settle(self._board.cycles)   # a write cycle that has already ended by now is in the array
        return eeprom.image()

    def cut_power_at(self, cycle: int) -> None:
        self._board.cut_power_at(cycle)

    def eeprom_refuse(self, start: int, end: int, after: int = 0, times: int | None = None) -> None:
        """Fault injection: the EEPROM leaves a selection of an address in [start, end) unacknowledged (a
        NACK), except the first `after` of them, `times` of them (None: all, across power cycles);
        (0, 0) ends it (Eeprom24C256.refuse_addresses)."""
        self._board.eeprom.refuse_addresses(start, end, after, times)

    def eeprom_refusals(self) -> int:
        """Selections the EEPROM refused through eeprom_refuse() so far."""
        return self._board.eeprom.refusals

    def record_i2c_bytes(self, on: bool = True) -> None:
        """Mark where i2c_byte_ends() starts: the bytes on the EEPROM's I2C bus from now on."""
        self._i2c_from = int(self._board.eeprom.rec["byte_count"]) if on else None

    def i2c_byte_ends(self) -> list[int]:
        """Board cycles at which each I2C byte ended (with its ACK clock) since record_i2c_bytes(); the
        device keeps the last BYTE_LOG of them (ValueError if more ended since)."""
        rec = self._board.eeprom.rec
        start, count = getattr(self, "_i2c_from", None), int(rec["byte_count"])
        if start is None:
            return []
        if count - start > BYTE_LOG:
            raise ValueError(f"{count - start} I2C bytes since record_i2c_bytes(): only the last {BYTE_LOG} are kept")
        return [int(rec["byte_end"][i % BYTE_LOG]) for i in range(start, count)]


class FrameReader:
    """Reads a length-prefixed frame in one run of the compiled loop (Board.advance_to_frame): what reading its
    first bytes and then its rest gives, with one exit from the loop instead of two. The port offers it on a
    clean line only (line noise changes the bytes between the board and the reader). Its times are board
    cycles, the probe's clock (the rig's link keeps its time in them: no conversion to seconds and back at
    every read)."""

    def __init__(self, port: Serial):
        self._port = port

    def read_frame(self, rule: tuple[int, int, int, int], deadline: int, rest_cycles: int) -> tuple[bytes, bool]:
        """read(overhead) with board cycle `deadline` as its limit, and when those bytes start a longer frame
        of `rule` (overhead, start byte, index of the length byte, largest length: a FrameRule or its
        tuple), then the read of its rest until min(deadline, `rest_cycles` after them), in one run of the
        board. Returns (the bytes of both reads, whether the second one was made)."""
        port = self._port
        board = port._board   # the port's board now (a reopened port has a new one)
        if board is None or not port.is_open:
            raise PortNotOpenError()
        try:
            total = board.advance_to_frame(deadline, rule, rest_cycles)
        except EmulatorError as exc:
            raise SerialException(f"emu://: {exc}") from None
        return board.take_received(total or rule[0]), total > 0


class Serial(SerialBase):
    """The emulated board as a pyserial port."""

    def __init__(self, *args, **kwargs):
        self._board: Board | None = None
        self.probe: Probe | None = None
        self.line_noise: line_noise.LineNoise | None = None   # faults on the line (line_noise.py), if asked
        self.frames: FrameReader | None = None                # on a clean line
        do_not_open = kwargs.pop("do_not_open", False)
        port = args[0] if args else kwargs.pop("port", None)
        super().__init__(None, *args[1:], **kwargs)
        self._dtr_state = False        # the board runs when the link opens (see module docstring)
        if port is not None:
            self.port = port
            if not do_not_open:
                self.open()

    def open(self):
        if self.is_open:
            raise SerialException("emu:// port is already open")
        if self._port is None:
            raise SerialException("emu:// port must be configured before it can be used")
        options = parse_url(self._port)
        try:
            self._board = Board(options["image"], eeprom_path=options["eeprom"], xram_size=options["xram"],
                                seed=options["seed"], clock_hz=options["clock"], baudrate=self._baudrate,
                                engine=options["engine"])
        except (OSError, ValueError, EmulatorError, EepromFileError, NativeBuildError) as exc:
            raise SerialException(f"emu://: {exc}") from None
        self.probe = Probe(self._board)
        if options["noise"].active:
            self.line_noise = line_noise.LineNoise(options["noise"])
        else:
            self.frames = FrameReader(self)
        self._reconfigure_port()
        self.is_open = True
        self._update_dtr_state()
        self._update_rts_state()

    def close(self):
        if self.is_open and self._board is not None:
            self._board.close()
        self.is_open = False

    def _reconfigure_port(self):
        if self._board is None:
            return
        if self._bytesize != EIGHTBITS or self._parity != PARITY_NONE or self._stopbits != STOPBITS_ONE:
            raise SerialException(
                f"emu:// carries the firmware's 8N1 UART; got {self._bytesize}{self._parity}{self._stopbits}")
        try:
            self._board.set_baudrate(int(self._baudrate))
        except EmulatorError as exc:
            raise SerialException(f"emu://: {exc}") from None

    # pyserial's timeout setter reconfigures the port; an emulated port has nothing to reconfigure for a
    # timeout, and the link sets one before every read
    @property
    def timeout(self):
        return self._timeout

    @timeout.setter
    def timeout(self, timeout):
        if timeout is not None:
            try:
                timeout + 1
            except TypeError:
                raise ValueError(f"Not a valid timeout: {timeout!r}") from None
            if timeout < 0:
                raise ValueError(f"Not a valid timeout: {timeout!r}")
        self._timeout = timeout

    def _require_open(self) -> Board:
        if not self.is_open or self._board is None:
            raise PortNotOpenError()
        return self._board

    # ----- data -----
    @property
    def in_waiting(self) -> int:
        return self._require_open().in_waiting + (self.line_noise.unread if self.line_noise else 0)

    @property
    def out_waiting(self) -> int:
        return self._require_open().out_waiting

    def write(self, data) -> int:
        board = self._require_open()
        data = to_bytes(data)
        board.send(self.line_noise.to_board(data) if self.line_noise else data)  # on RXD, paced at the baud
        return len(data)

    def flush(self) -> None:
        board = self._require_open()
        self._run(board, board.line_idle_cycle(), None)

    def read(self, size: int = 1) -> bytes:
        if self.line_noise is not None:
            return self.line_noise.read(self._read_line, size)
        return self._read_line(size)

    def _read_line(self, size: int) -> bytes:
        """read() of the bytes as the board sent them (before any line noise)."""
        board = self._board
        if board is None or not self.is_open:
            raise PortNotOpenError()
        if size <= 0:
            return b""
        timeout = self._timeout
        if timeout == 0:
            return board.take_received(size)
        if timeout is None:
            if board.state in (POWERED_OFF, HELD_IN_RESET, POWERED_DOWN) and board.in_waiting < size:
                raise SerialException(
                    f"emu:// read({size}) with timeout=None while the board is {board.state}: "
                    "it can never answer")
            deadline = board.cycles + board.seconds_to_cycles(READ_WITHOUT_TIMEOUT_LIMIT_S)
        else:
            deadline = board.cycles + board.seconds_to_cycles(timeout)
        if self._inter_byte_timeout is None:    # the usual case: straight to the byte that completes `size`
            try:
                board.advance_to(deadline, until_received=size)
            except EmulatorError as exc:
                raise SerialException(f"emu://: {exc}") from None
        else:
            self._wait(board, size, deadline)
        if timeout is None and board.in_waiting < size:
            got = board.in_waiting
            raise SerialException(
                f"emu:// read({size}) with timeout=None got {got} byte(s) in "
                f"{READ_WITHOUT_TIMEOUT_LIMIT_S:g} emulated seconds; the firmware is not answering")
        return board.take_received(size)

    def _wait(self, board: Board, size: int, deadline: int) -> None:
        """Run until `size` bytes wait or board cycle `deadline` (and the inter-byte timeout) passes."""
        if self._inter_byte_timeout is None:
            self._run(board, deadline, size)
            return
        gap = board.seconds_to_cycles(self._inter_byte_timeout)
        while board.in_waiting < size and board.cycles < deadline:
            have = board.in_waiting
            limit = deadline
            if have:
                limit = min(deadline, board.peek_received()[-1][1] + gap)
                if board.cycles >= limit:
                    break
            self._run(board, limit, have + 1)

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        """pyserial's read_until, with `timeout` counted in emulated seconds over the whole call."""
        board = self._require_open()
        line = bytearray()
        deadline = None if self._timeout is None else board.cycles + board.seconds_to_cycles(self._timeout)
        while size is None or len(line) < size:
            if deadline is None:
                c = self.read(1)
            else:
                if deadline - board.cycles <= 0 and board.in_waiting == 0:
                    break
                if self.line_noise is not None and self.line_noise.unread:
                    c = self.line_noise.read(lambda n: b"", 1)
                else:
                    self._wait(board, 1, deadline)
                    c = (self.line_noise.read(board.take_received, 1) if self.line_noise
                         else board.take_received(1))
            if not c:
                break
            line += c
            if line.endswith(expected):
                break
        return bytes(line)

    @staticmethod
    def _run(board: Board, target: int, until_received: int | None) -> None:
        try:
            board.advance_to(target, until_received=until_received)
        except EmulatorError as exc:
            raise SerialException(f"emu://: {exc}") from None

    def reset_input_buffer(self) -> None:
        self._require_open().received()
        if self.line_noise is not None:
            self.line_noise.discard_unread()

    def reset_output_buffer(self) -> None:
        self._require_open().drop_unsent()

    # ----- control lines -----
    def _update_dtr_state(self):
        if self._board is not None:
            self._board.set_reset(bool(self._dtr_state))

    def _update_rts_state(self):
        if self._board is None:
            return
        if self._rts_state:
            self._board.power_on()
            self._board.set_reset(bool(self._dtr_state))
        else:
            self._board.power_off()

    def _update_break_state(self):
        if self._break_state:
            raise SerialException("emu:// does not emulate a break condition on RXD")

    @property
    def cts(self) -> bool:
        self._require_open()
        return True           # the board has no flow control: the host may always send

    @property
    def dsr(self) -> bool:
        return self._require_open().state != POWERED_OFF   # "data set ready" = the board is powered

    @property
    def ri(self) -> bool:
        self._require_open()
        return False          # no ring indicator on the board

    cd = dsr   # "carrier detect" too: the board is powered
