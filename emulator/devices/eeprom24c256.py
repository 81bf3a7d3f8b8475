"""24C256 I2C EEPROM (32 KB, 64-byte pages) on two open-drain pins, seen through pin levels and cycles.

The model (addressing, SDA/SCL sampling, tWR = `WRITE_CYCLE_S` with ACK polling, torn writes,
persistence) is docs/emulator.md, "The 24C256 model". `sda_drive` is what the device does to SDA
(1 = released, 0 = pulled low); the line level is the AND with the master's. The state machine runs
compiled (`eeprom_update`), inside the CPU's run loop on every write of the I2C port latch
(emulator/devices/bus.py); `Eeprom24C256` is its Python face on the same record and memory, and owns
the backing file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from emulator.cpustate import CLOCKS_PER_MACHINE_CYCLE
from emulator.devices.base import LATCH_RELEASED, BoardDevice
from emulator.jit import compiled
from emulator.pins import CLOCK_HZ, EEPROM_I2C_ADDRESS, I2C_SCL_BIT, I2C_SDA_BIT, PORT_I2C

EEPROM_SIZE = 0x8000          # 256 kbit
PAGE_SIZE = 64
ADDRESS_MASK = EEPROM_SIZE - 1
PAGE_OFFSET_MASK = PAGE_SIZE - 1
ERASED_BYTE = 0xFF
WRITE_CYCLE_S = 5e-3          # tWR, datasheet maximum
BITS_PER_BYTE = 8
RW_READ = 1

# Bus states
IDLE = 0        # waiting for a START (or ignoring the bus after a NACK)
RECEIVE = 1     # shifting in a byte from the master
TRANSMIT = 2    # shifting out a byte to the master

# What the byte being received is
DEVICE_ADDRESS = 0
WORD_ADDRESS_HIGH = 1
WORD_ADDRESS_LOW = 2
DATA = 3

BYTE_LOG = 1024
NACK_ALWAYS = -1              # nack_left: the fault never wears off
EEPROM_DTYPE = np.dtype([
    ("port", np.int64), ("scl_bit", np.int64), ("sda_bit", np.int64), ("mask", np.int64),  # wiring
    ("seen", np.int64),                 # the port latch at the last call
    ("device_address", np.int64), ("write_cycle", np.int64),
    ("powered", np.int64),
    ("scl", np.int64), ("sda_master", np.int64), ("sda_drive", np.int64),
    ("bus", np.int64), ("receiving", np.int64), ("shift", np.int64), ("bits", np.int64),
    ("address_high", np.int64), ("address_counter", np.int64),
    ("in_ack", np.int64),               # receive: our ACK is on the line; transmit: master's ACK slot
    ("master_acked", np.int64), ("read_mode", np.int64),
    ("page_base", np.int64), ("first_offset", np.int64), ("page_count", np.int64),
    ("page_loaded", np.uint8, (PAGE_SIZE,)), ("page_value", np.uint8, (PAGE_SIZE,)),
    # the internal write cycle in progress: write_n bytes in programming order
    ("write_n", np.int64), ("write_start", np.int64), ("write_end", np.int64),
    ("last_write_start", np.int64),
    ("write_address", np.int64, (PAGE_SIZE,)), ("write_value", np.uint8, (PAGE_SIZE,)),
    ("pages_written", np.int64), ("dirty", np.int64),
    # the board cycle at which each of the last BYTE_LOG bytes on the bus ended (its ACK clock), and how many
    # ended in all (the power-cut tests cut at every byte boundary: probe.i2c_byte_ends)
    ("byte_count", np.int64), ("byte_end", np.int64, (BYTE_LOG,)),
    # injected fault (tests): the word address of a selection landing in [nack_start, nack_end) is not
    # acknowledged, except the first nack_skip such selections; nack_left of them (NACK_ALWAYS: every one)
    ("nack_start", np.int64), ("nack_end", np.int64), ("nack_skip", np.int64), ("nack_left", np.int64),
    ("nacks_given", np.int64),
])


class EepromFileError(Exception):
    """The EEPROM backing file cannot be used (wrong size, unreadable)."""


def write_cycle_cycles(clock_hz: int) -> int:
    """tWR in machine cycles at this crystal frequency (rounded up: never shorter than the datasheet)."""
    machine_hz = clock_hz / CLOCKS_PER_MACHINE_CYCLE
    return int(-(-WRITE_CYCLE_S * machine_hz // 1))


# ----- the compiled state machine: `e` is one EEPROM_DTYPE record, `mem` its 32 KB -----

@compiled(entry=True)
def eeprom_reset_bus(e):
    e.scl = e.sda_master = e.sda_drive = 1
    e.bus, e.receiving = IDLE, DEVICE_ADDRESS
    e.shift = e.bits = e.address_high = e.in_ack = e.master_acked = e.read_mode = 0
    _clear_page(e)
    e.page_base = e.first_offset = 0


@compiled(inline="always")
def _clear_page(e):
    if e.page_count:
        e.page_loaded[:] = 0
        e.page_count = 0


@compiled(entry=True)
def eeprom_settle(e, mem, cycle):
    """Complete the internal write cycle if it has ended by `cycle`."""
    if e.write_n and cycle >= e.write_end:
        _program(e, mem, cycle)


@compiled
def _program(e, mem, cycle):
    """End the write cycle at `cycle`: byte i of n is programmed once `start + (i + 1) * tWR // n` has
    passed (all of them at write_end; a power cut before leaves the rest old, the torn-write model)."""
    n = e.write_n
    for i in range(n):
        if e.write_start + (i + 1) * e.write_cycle // n <= cycle:
            mem[e.write_address[i]] = e.write_value[i]
    e.write_n = 0
    e.dirty = 1


@compiled(entry=True)
def eeprom_update(e, mem, scl, sda, cycle):
    """The master's SCL and SDA levels changed (or were rewritten) at `cycle`."""
    if not e.powered:
        return
    eeprom_settle(e, mem, cycle)
    scl &= 1
    sda &= 1
    if scl == e.scl:
        _sda_change(e, mem, sda, cycle)
    elif scl:
        # Data set up before the clock rises (SDA first, then SCL).
        _sda_change(e, mem, sda, cycle)
        e.scl = 1
        _scl_rising(e)
    else:
        # Data changed after the clock fell (SCL first, then SDA).
        e.scl = 0
        _scl_falling(e, mem, cycle)
        _sda_change(e, mem, sda, cycle)


@compiled
def _sda_change(e, mem, sda, cycle):
    before = e.sda_master & e.sda_drive
    e.sda_master = sda
    after = e.sda_master & e.sda_drive
    if e.scl and before != after:
        if after == 0:
            _start(e)
        else:
            _stop(e, cycle)


@compiled
def _start(e):
    # A repeated START aborts a page write that was not ended by STOP: the buffer is discarded.
    _clear_page(e)
    e.bus, e.receiving = RECEIVE, DEVICE_ADDRESS
    e.shift = e.bits = e.in_ack = 0
    e.sda_drive = 1


@compiled
def _stop(e, cycle):
    if e.bus != IDLE and e.receiving == DATA and not e.read_mode and e.page_count:
        _begin_write(e, cycle)
    _clear_page(e)
    e.bus = IDLE
    e.sda_drive = 1


@compiled
def _scl_rising(e):
    line = e.sda_master & e.sda_drive
    if e.bus == RECEIVE and not e.in_ack and e.bits < BITS_PER_BYTE:
        e.shift = ((e.shift << 1) | line) & 0xFF
        e.bits += 1
    elif e.bus == TRANSMIT and e.in_ack:
        e.master_acked = 1 if line == 0 else 0


@compiled
def _scl_falling(e, mem, cycle):
    if e.bus == RECEIVE:
        if e.in_ack:
            # End of our ACK clock: release SDA, go on with the next byte.
            _byte_ended(e, cycle)
            e.in_ack = 0
            e.sda_drive = 1
            e.shift = 0
            e.bits = 0
            if e.read_mode:
                e.bus = TRANSMIT
                _load_transmit_byte(e, mem)
        elif e.bits == BITS_PER_BYTE:
            if _byte_received(e, mem, e.shift, cycle):
                e.in_ack = 1
                e.sda_drive = 0
            else:
                e.bus = IDLE
                e.sda_drive = 1
    elif e.bus == TRANSMIT:
        if e.in_ack:
            _byte_ended(e, cycle)
            e.in_ack = 0
            if e.master_acked:
                _load_transmit_byte(e, mem)
            else:
                e.bus = IDLE
                e.sda_drive = 1
        elif e.bits < BITS_PER_BYTE:
            e.sda_drive = (e.shift >> (BITS_PER_BYTE - 1 - e.bits)) & 1
            e.bits += 1
        else:
            e.sda_drive = 1       # the master's ACK slot
            e.in_ack = 1
            e.master_acked = 0


@compiled(inline="always")
def _byte_ended(e, cycle):
    e.byte_end[e.byte_count % BYTE_LOG] = cycle
    e.byte_count += 1


@compiled
def _load_transmit_byte(e, mem):
    """Put the byte at the address counter on the bus: its first bit goes out now (SCL is low)."""
    e.shift = mem[e.address_counter]
    e.address_counter = (e.address_counter + 1) & ADDRESS_MASK
    e.sda_drive = (e.shift >> (BITS_PER_BYTE - 1)) & 1
    e.bits = 1


@compiled
def _byte_received(e, mem, value, cycle):
    """A whole byte arrived; return True to acknowledge it."""
    if e.receiving == DEVICE_ADDRESS:
        eeprom_settle(e, mem, cycle)
        if (value >> 1) != e.device_address or e.write_n:
            return False
        e.read_mode = 1 if (value & 1) == RW_READ else 0
        if not e.read_mode:
            e.receiving = WORD_ADDRESS_HIGH
        return True
    if e.receiving == WORD_ADDRESS_HIGH:
        e.address_high = value
        e.receiving = WORD_ADDRESS_LOW
        return True
    if e.receiving == WORD_ADDRESS_LOW:
        e.address_counter = ((e.address_high << 8) | value) & ADDRESS_MASK
        if e.nack_left != 0 and e.nack_start <= e.address_counter < e.nack_end:
            if e.nack_skip:
                e.nack_skip -= 1
            else:
                if e.nack_left > 0:
                    e.nack_left -= 1
                e.nacks_given += 1
                return False
        e.page_base = e.address_counter & ~PAGE_OFFSET_MASK
        e.first_offset = e.address_counter & PAGE_OFFSET_MASK
        _clear_page(e)
        e.receiving = DATA
        return True
    # data byte for a page write: the lower 6 address bits roll over inside the page
    offset = e.address_counter & PAGE_OFFSET_MASK
    if not e.page_loaded[offset]:
        e.page_loaded[offset] = 1
        e.page_count += 1
    e.page_value[offset] = value
    e.address_counter = e.page_base | ((offset + 1) & PAGE_OFFSET_MASK)
    return True


@compiled
def _begin_write(e, cycle):
    # programming order: the address counter's order from the first loaded byte
    n = 0
    for k in range(PAGE_SIZE):
        offset = (e.first_offset + k) & PAGE_OFFSET_MASK
        if e.page_loaded[offset]:
            e.write_address[n] = e.page_base | offset
            e.write_value[n] = e.page_value[offset]
            n += 1
    e.write_n = n
    e.write_start = cycle
    e.last_write_start = cycle
    e.write_end = cycle + e.write_cycle
    e.pages_written += 1


@compiled(entry=True)
def eeprom_power_off(e, mem, cycle):
    """Power dies at `cycle`: a write cycle still running is torn per the model."""
    if not e.powered:
        return
    if e.write_n:
        _program(e, mem, cycle)
    eeprom_reset_bus(e)
    e.powered = 0


# ----- the Python face -----

class Eeprom24C256(BoardDevice):
    kind = "eeproms"
    port = PORT_I2C
    watch_mask = (1 << I2C_SCL_BIT) | (1 << I2C_SDA_BIT)

    def __init__(self, path: str | os.PathLike | None = None, clock_hz: int = CLOCK_HZ,
                 device_address: int = EEPROM_I2C_ADDRESS):
        self.path = Path(path) if path is not None else None
        self.device_address = device_address
        self.write_cycle = write_cycle_cycles(clock_hz)
        if self.path is not None and not self.path.parent.is_dir():
            raise EepromFileError(f"{self.path}: directory {self.path.parent} does not exist")
        self.attach_alone()
        if self.path is not None and self.path.exists():
            data = self.path.read_bytes()
            if len(data) != EEPROM_SIZE:
                raise EepromFileError(
                    f"{self.path}: EEPROM image is {len(data)} bytes, a 24C256 holds {EEPROM_SIZE}")
            self._mem[:] = np.frombuffer(data, dtype=np.uint8)
        rec = self.rec
        rec["port"], rec["scl_bit"], rec["sda_bit"], rec["mask"] = self.port, I2C_SCL_BIT, I2C_SDA_BIT, self.watch_mask
        rec["device_address"], rec["write_cycle"], rec["powered"] = device_address, self.write_cycle, 1
        eeprom_reset_bus(rec)

    @classmethod
    def records(cls, n: int) -> dict:
        return {"eeproms": np.zeros(n, dtype=EEPROM_DTYPE),
                "eeprom_memory": np.full((n, EEPROM_SIZE), ERASED_BYTE, dtype=np.uint8)}

    def attach(self, bus, index: int) -> None:
        old_mem = getattr(self, "_mem", None)
        super().attach(bus, index)
        self._mem = bus.eeprom_memory[index]
        if old_mem is not None:
            self._mem[:] = old_mem

    # ----- state -----
    @property
    def memory(self) -> memoryview:
        """The 32 KB array (writable: tests and tools may preload it)."""
        return memoryview(self._mem)

    @property
    def sda_line(self) -> int:
        return int(self.rec["sda_master"] & self.rec["sda_drive"])

    # ----- fault injection (tests) -----
    def refuse_addresses(self, start: int, end: int, after: int = 0, times: int | None = None) -> None:
        """From now on the chip leaves the low word-address byte of a selection (a random read or a page
        write) unacknowledged when the address lies in [start, end): the master sees a NACK, as from a chip
        that failed or a bus upset at that moment. The first `after` such selections are still
        acknowledged; then `times` of them are refused (None: all). `refuse_addresses(0, 0)` ends it."""
        if not (0 <= start <= end <= EEPROM_SIZE) or after < 0 or (times is not None and times < 0):
            raise ValueError(f"refuse_addresses({start}, {end}, after={after}, times={times}): "
                             f"want 0 <= start <= end <= {EEPROM_SIZE}, after >= 0, times None or >= 0")
        rec = self.rec
        rec["nack_start"], rec["nack_end"], rec["nack_skip"] = start, end, after
        rec["nack_left"] = NACK_ALWAYS if times is None else times

    @property
    def refusals(self) -> int:
        """Selections refused by refuse_addresses() so far."""
        return int(self.rec["nacks_given"])

    @property
    def pages_written(self) -> int:
        return int(self.rec["pages_written"])

    def busy(self, cycle: int) -> bool:
        """True while the internal write cycle runs (the device ignores its address)."""
        self.settle(cycle)
        return bool(self.rec["write_n"])

    def settle(self, cycle: int) -> None:
        """Complete the internal write cycle if it has ended by `cycle`."""
        eeprom_settle(self.rec, self._mem, cycle)

    @property
    def write_start_cycle(self) -> int | None:
        """Cycle of the STOP that started the running write cycle (None when idle)."""
        return int(self.rec["write_start"]) if self.rec["write_n"] else None

    @property
    def last_write_start_cycle(self) -> int | None:
        """Cycle of the STOP that started the latest write cycle, running or done (None if none yet)."""
        return int(self.rec["last_write_start"]) if self.rec["pages_written"] else None

    def update(self, scl: int, sda: int, cycle: int) -> None:
        """The master's SCL and SDA levels changed (or were rewritten) at `cycle`."""
        eeprom_update(self.rec, self._mem, scl, sda, cycle)

    # ----- BoardDevice -----
    def reset(self, latch: int, cycle: int) -> None:
        self.update(latch >> I2C_SCL_BIT, latch >> I2C_SDA_BIT, cycle)

    def power_off(self, cycle: int) -> None:
        """Power dies at `cycle`: a write cycle still running is torn per the model; the file is saved."""
        if self.rec["powered"]:
            eeprom_power_off(self.rec, self._mem, cycle)
            self.save()

    def power_on(self, latch: int = LATCH_RELEASED) -> None:
        eeprom_reset_bus(self.rec)
        self.rec["address_counter"] = 0
        self.rec["powered"] = 1

    def close(self) -> None:
        """A running write cycle completes (power stays on long enough), then the file is saved."""
        if self.rec["write_n"]:
            self.settle(self.rec["write_end"])
        self.save()

    # ----- contents -----
    def image(self) -> bytes:
        """The 32 KB array as programmed so far (a write cycle still running is not in it yet)."""
        return self._mem.tobytes()

    def save(self) -> None:
        """Write the contents to the backing file atomically (temp file + rename), if there is one."""
        if self.path is None or not self.rec["dirty"] and self.path.exists():
            return
        directory = self.path.parent if str(self.path.parent) else Path(".")
        fd, tmp = tempfile.mkstemp(prefix=self.path.name + ".", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "wb") as out:
                out.write(self._mem.tobytes())
            os.replace(tmp, self.path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        self.rec["dirty"] = 0
