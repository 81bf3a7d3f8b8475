"""24C256 I2C EEPROM (32 KB, 64-byte pages) on two open-drain pins, seen through pin levels and cycles.

The device is driven by `update(scl, sda, cycle)`: the levels the master (the 8051 port latches) puts on
SCL and SDA, with the machine cycle of the change. `sda_drive` is what the device itself does to SDA
(1 = released, 0 = pulled low); the line level is the AND of both, which the board feeds back into the
CPU's port pins. The device never stretches SCL.

Timing is in machine cycles. The internal write cycle (tWR) lasts `WRITE_CYCLE_S` (the datasheet maximum,
5 ms); during it the device does not acknowledge its address (ACK polling).

Torn-write model (docs/emulator.md): the chip programs a page in one internal cycle. A power cut during tWR
leaves the page partly programmed: the n loaded bytes are programmed one after the other in the order of
the address counter from the first loaded byte (the order the master sent them), byte i being done at
`start + (i + 1) * tWR // n`. So a cut at cycle c leaves the bytes done at or before c new, the rest old.
A cut before the STOP condition writes nothing (the data is only in the page buffer).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

EEPROM_SIZE = 0x8000          # 256 kbit
PAGE_SIZE = 64
ADDRESS_MASK = EEPROM_SIZE - 1
PAGE_OFFSET_MASK = PAGE_SIZE - 1
ERASED_BYTE = 0xFF
DEVICE_TYPE_CODE = 0b1010     # upper nibble of the device address byte
WRITE_CYCLE_S = 5e-3          # tWR, datasheet maximum
CLOCKS_PER_MACHINE_CYCLE = 12
BITS_PER_BYTE = 8
RW_READ = 1

# Bus states
_IDLE = "idle"            # waiting for a START (or ignoring the bus after a NACK)
_RECEIVE = "receive"      # shifting in a byte from the master
_TRANSMIT = "transmit"    # shifting out a byte to the master

# What the byte being received is
_DEVICE_ADDRESS = "device address"
_WORD_ADDRESS_HIGH = "word address high"
_WORD_ADDRESS_LOW = "word address low"
_DATA = "data"


class EepromFileError(Exception):
    """The EEPROM backing file cannot be used (wrong size, unreadable)."""


def write_cycle_cycles(clock_hz: int) -> int:
    """tWR in machine cycles at this crystal frequency (rounded up: never shorter than the datasheet)."""
    machine_hz = clock_hz / CLOCKS_PER_MACHINE_CYCLE
    return int(-(-WRITE_CYCLE_S * machine_hz // 1))


class Eeprom24C256:
    def __init__(self, path: str | os.PathLike | None = None, clock_hz: int = 11_059_200,
                 device_address: int = 0x50):
        self.path = Path(path) if path is not None else None
        self.device_address = device_address
        self.write_cycle = write_cycle_cycles(clock_hz)
        self.memory = bytearray([ERASED_BYTE]) * EEPROM_SIZE
        if self.path is not None and not self.path.parent.is_dir():
            raise EepromFileError(f"{self.path}: directory {self.path.parent} does not exist")
        if self.path is not None and self.path.exists():
            data = self.path.read_bytes()
            if len(data) != EEPROM_SIZE:
                raise EepromFileError(
                    f"{self.path}: EEPROM image is {len(data)} bytes, a 24C256 holds {EEPROM_SIZE}")
            self.memory[:] = data
        self.dirty = False
        self.address_counter = 0
        # Internal write cycle in progress: list of (address, value) in programming order, start, end.
        self._write_bytes: list[tuple[int, int]] = []
        self._write_start = 0
        self._write_end = 0
        self.powered = True
        self.pages_written = 0
        # When a list: the board cycle at which each byte on the bus (address or data, either direction)
        # ended with its ACK clock. Off by default (it grows with every byte); tests turn it on.
        self.byte_ends: list[int] | None = None
        self._reset_bus()

    # ----- bus state -----
    def _reset_bus(self) -> None:
        self.scl = 1
        self.sda_master = 1
        self.sda_drive = 1
        self._state = _IDLE
        self._receiving = _DEVICE_ADDRESS
        self._shift = 0
        self._bits = 0
        self._address_high = 0
        self._in_ack = False        # receive: our ACK is on the line; transmit: master's ACK slot
        self._ack_decision = False
        self._master_acked = False
        self._read_mode = False
        self._page_buffer: dict[int, int] = {}   # page offset -> value, insertion = load order
        self._page_base = 0
        self._first_offset = 0

    @property
    def sda_line(self) -> int:
        return self.sda_master & self.sda_drive

    def busy(self, cycle: int) -> bool:
        """True while the internal write cycle runs (the device ignores its address)."""
        self.settle(cycle)
        return bool(self._write_bytes)

    def settle(self, cycle: int) -> None:
        """Complete the internal write cycle if it has ended by `cycle`."""
        if self._write_bytes and cycle >= self._write_end:
            for address, value in self._write_bytes:
                self.memory[address] = value
            self._write_bytes = []
            self.dirty = True

    # ----- pins -----
    def update(self, scl: int, sda: int, cycle: int) -> None:
        """The master's SCL and SDA levels changed (or were rewritten) at `cycle`."""
        if not self.powered:
            return
        self.settle(cycle)
        scl &= 1
        sda &= 1
        if scl == self.scl:
            self._sda_change(sda, cycle)
            return
        if scl:
            # Data set up before the clock rises (SDA first, then SCL).
            self._sda_change(sda, cycle)
            self.scl = 1
            self._scl_rising()
        else:
            # Data changed after the clock fell (SCL first, then SDA).
            self.scl = 0
            self._scl_falling(cycle)
            self._sda_change(sda, cycle)

    def _sda_change(self, sda: int, cycle: int) -> None:
        before = self.sda_line
        self.sda_master = sda
        after = self.sda_line
        if self.scl and before != after:
            if after == 0:
                self._start()
            else:
                self._stop(cycle)

    def _start(self) -> None:
        # A repeated START aborts a page write that was not ended by STOP: the buffer is discarded.
        self._page_buffer = {}
        self._state = _RECEIVE
        self._receiving = _DEVICE_ADDRESS
        self._shift = 0
        self._bits = 0
        self._in_ack = False
        self.sda_drive = 1

    def _stop(self, cycle: int) -> None:
        if self._state != _IDLE and self._receiving == _DATA and not self._read_mode and self._page_buffer:
            self._begin_write(cycle)
        self._page_buffer = {}
        self._state = _IDLE
        self.sda_drive = 1

    def _scl_rising(self) -> None:
        if self._state == _RECEIVE and not self._in_ack and self._bits < BITS_PER_BYTE:
            self._shift = ((self._shift << 1) | self.sda_line) & 0xFF
            self._bits += 1
        elif self._state == _TRANSMIT and self._in_ack:
            self._master_acked = self.sda_line == 0

    def _scl_falling(self, cycle: int) -> None:
        if self._state == _RECEIVE:
            if self._in_ack:
                # End of our ACK clock: release SDA, go on with the next byte.
                if self.byte_ends is not None:
                    self.byte_ends.append(cycle)
                self._in_ack = False
                self.sda_drive = 1
                self._shift = 0
                self._bits = 0
                if self._read_mode:
                    self._state = _TRANSMIT
                    self._load_transmit_byte()
            elif self._bits == BITS_PER_BYTE:
                if self._byte_received(self._shift, cycle):
                    self._in_ack = True
                    self.sda_drive = 0
                else:
                    self._state = _IDLE
                    self.sda_drive = 1
        elif self._state == _TRANSMIT:
            if self._in_ack:
                if self.byte_ends is not None:
                    self.byte_ends.append(cycle)
                self._in_ack = False
                if self._master_acked:
                    self._load_transmit_byte()
                else:
                    self._state = _IDLE
                    self.sda_drive = 1
            elif self._bits < BITS_PER_BYTE:
                self.sda_drive = (self._shift >> (BITS_PER_BYTE - 1 - self._bits)) & 1
                self._bits += 1
            else:
                self.sda_drive = 1       # the master's ACK slot
                self._in_ack = True
                self._master_acked = False

    def _load_transmit_byte(self) -> None:
        """Put the byte at the address counter on the bus: its first bit goes out now (SCL is low)."""
        self._shift = self.memory[self.address_counter]
        self.address_counter = (self.address_counter + 1) & ADDRESS_MASK
        self.sda_drive = (self._shift >> (BITS_PER_BYTE - 1)) & 1
        self._bits = 1

    def _byte_received(self, value: int, cycle: int) -> bool:
        """A whole byte arrived; return True to acknowledge it."""
        if self._receiving == _DEVICE_ADDRESS:
            if (value >> 1) != self.device_address or self.busy(cycle):
                return False
            self._read_mode = (value & 1) == RW_READ
            if not self._read_mode:
                self._receiving = _WORD_ADDRESS_HIGH
            return True
        if self._receiving == _WORD_ADDRESS_HIGH:
            self._address_high = value
            self._receiving = _WORD_ADDRESS_LOW
            return True
        if self._receiving == _WORD_ADDRESS_LOW:
            self.address_counter = ((self._address_high << 8) | value) & ADDRESS_MASK
            self._page_base = self.address_counter & ~PAGE_OFFSET_MASK
            self._first_offset = self.address_counter & PAGE_OFFSET_MASK
            self._page_buffer = {}
            self._receiving = _DATA
            return True
        # data byte for a page write: the lower 6 address bits roll over inside the page
        offset = self.address_counter & PAGE_OFFSET_MASK
        self._page_buffer[offset] = value
        self.address_counter = self._page_base | ((offset + 1) & PAGE_OFFSET_MASK)
        return True

    def _begin_write(self, cycle: int) -> None:
        offsets = sorted(self._page_buffer, key=lambda off: (off - self._first_offset) & PAGE_OFFSET_MASK)
        self._write_bytes = [(self._page_base | off, self._page_buffer[off]) for off in offsets]
        self._write_start = cycle
        self._write_end = cycle + self.write_cycle
        self.pages_written += 1

    # ----- power -----
    def power_off(self, cycle: int) -> None:
        """Power dies at `cycle`: a write cycle still running is torn per the model."""
        if not self.powered:
            return
        if self._write_bytes:
            if cycle >= self._write_end:
                self.settle(cycle)
            else:
                n = len(self._write_bytes)
                for i, (address, value) in enumerate(self._write_bytes):
                    if self._write_start + (i + 1) * self.write_cycle // n <= cycle:
                        self.memory[address] = value
                self._write_bytes = []
                self.dirty = True
        self._reset_bus()
        self.powered = False
        self.save()

    def power_on(self) -> None:
        self._reset_bus()
        self.address_counter = 0
        self.powered = True

    def finish_write(self) -> None:
        """Let a running write cycle complete (power stays on long enough), e.g. before exiting."""
        if self._write_bytes:
            self.settle(self._write_end)

    @property
    def write_start_cycle(self) -> int | None:
        """Cycle of the STOP that started the running write cycle (None when idle)."""
        return self._write_start if self._write_bytes else None

    @property
    def write_end_cycle(self) -> int | None:
        return self._write_end if self._write_bytes else None

    # ----- contents -----
    def image(self) -> bytes:
        """The 32 KB array as programmed so far (a write cycle still running is not in it yet)."""
        return bytes(self.memory)

    def save(self) -> None:
        """Write the contents to the backing file atomically (temp file + rename), if there is one."""
        if self.path is None or not self.dirty and self.path.exists():
            return
        directory = self.path.parent if str(self.path.parent) else Path(".")
        fd, tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "wb") as out:
                out.write(self.memory)
            os.replace(tmp, self.path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        self.dirty = False
