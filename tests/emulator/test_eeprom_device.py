"""24C256 device model driven by pin sequences (no CPU), plus end-to-end on the Board with SDCC C code."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from emulator.devices.eeprom24c256 import (
    EEPROM_SIZE,
    PAGE_SIZE,
    Eeprom24C256,
    EepromFileError,
    write_cycle_cycles,
)

CLOCK_HZ = 11_059_200
CYCLES_PER_EDGE = 3          # a bit-banging 8051 spends a few machine cycles between pin changes
WRITE_ADDRESS = 0xA0
READ_ADDRESS = 0xA1


class Master:
    """A bit-banging I2C master on the device's pins, keeping a machine-cycle clock."""

    def __init__(self, device: Eeprom24C256, cycle: int = 0):
        self.dev = device
        self.cycle = cycle
        self.scl = 1
        self.sda = 1

    def _set(self, scl=None, sda=None):
        self.cycle += CYCLES_PER_EDGE
        if scl is not None:
            self.scl = scl
        if sda is not None:
            self.sda = sda
        self.dev.update(self.scl, self.sda, self.cycle)

    def start(self):
        self._set(sda=1)
        self._set(scl=1)
        self._set(sda=0)
        self._set(scl=0)

    def stop(self):
        self._set(sda=0)
        self._set(scl=1)
        self._set(sda=1)

    def write_byte(self, value: int) -> bool:
        for bit in range(7, -1, -1):
            self._set(sda=(value >> bit) & 1)
            self._set(scl=1)
            self._set(scl=0)
        self._set(sda=1)
        self._set(scl=1)
        acked = self.dev.sda_line == 0
        self._set(scl=0)
        return acked

    def read_byte(self, ack: bool) -> int:
        self._set(sda=1)
        value = 0
        for _ in range(8):
            self._set(scl=1)
            value = (value << 1) | self.dev.sda_line
            self._set(scl=0)
        self._set(sda=0 if ack else 1)
        self._set(scl=1)
        self._set(scl=0)
        self._set(sda=1)
        return value

    # transactions
    def write(self, address: int, data: bytes) -> bool:
        self.start()
        ok = self.write_byte(WRITE_ADDRESS)
        if ok:
            assert self.write_byte(address >> 8)
            assert self.write_byte(address & 0xFF)
            for b in data:
                assert self.write_byte(b)
        self.stop()
        return ok

    def read(self, address: int, n: int) -> bytes:
        self.start()
        assert self.write_byte(WRITE_ADDRESS)
        assert self.write_byte(address >> 8)
        assert self.write_byte(address & 0xFF)
        return self.read_current(n)

    def read_current(self, n: int) -> bytes:
        self.start()
        assert self.write_byte(READ_ADDRESS)
        out = bytes(self.read_byte(ack=i < n - 1) for i in range(n))
        self.stop()
        return out

    def wait_write(self) -> int:
        """ACK polling: returns the cycle at which the device acknowledged again."""
        while True:
            self.start()
            if self.write_byte(WRITE_ADDRESS):
                self.stop()
                return self.cycle
            self.stop()


T_WR = write_cycle_cycles(CLOCK_HZ)


def test_write_cycle_is_5ms():
    assert T_WR == 4608  # 5 ms at 921.6 kHz machine cycles


def test_fresh_chip_is_erased_and_byte_write_reads_back():
    dev = Eeprom24C256()
    m = Master(dev)
    assert m.read(0x1234, 4) == b"\xff" * 4
    assert m.write(0x1234, b"\x5a")
    m.wait_write()
    assert m.read(0x1233, 3) == b"\xff\x5a\xff"
    assert dev.image()[0x1234] == 0x5A


def test_page_write_rolls_over_inside_the_page():
    dev = Eeprom24C256()
    m = Master(dev)
    data = bytes(range(1, 11))
    assert m.write(0x0100 + 60, data)   # offsets 60..63 then 0..5 of the same page
    m.wait_write()
    image = dev.image()
    assert image[0x013C:0x0140] == data[:4]
    assert image[0x0100:0x0106] == data[4:]
    assert image[0x0140] == 0xFF and image[0x0106] == 0xFF


def test_more_than_a_page_overwrites_the_buffer():
    dev = Eeprom24C256()
    m = Master(dev)
    data = bytes(range(PAGE_SIZE + 3))
    assert m.write(0x0200, data)
    m.wait_write()
    assert dev.image()[0x0200:0x0240] == bytes([64, 65, 66]) + bytes(range(3, 64))


def test_sequential_read_rolls_over_the_whole_array():
    dev = Eeprom24C256()
    dev.memory[EEPROM_SIZE - 2:] = b"\x01\x02"
    dev.memory[:2] = b"\x03\x04"
    m = Master(dev)
    assert m.read(EEPROM_SIZE - 2, 4) == b"\x01\x02\x03\x04"
    assert m.read_current(1) == b"\xff"  # counter kept going: address 2


def test_current_address_read_after_write():
    dev = Eeprom24C256()
    m = Master(dev)
    m.write(0x0010, b"\x11\x22")
    m.wait_write()
    dev.memory[0x0012] = 0x33
    assert m.read_current(1) == b"\x33"


def test_nack_during_write_cycle_then_ack_after_twr():
    dev = Eeprom24C256()
    m = Master(dev)
    m.write(0x0040, b"\xaa" * 8)
    stop_cycle = m.cycle                  # the STOP's SDA rise is the last edge
    m.start()
    assert not m.write_byte(WRITE_ADDRESS), "the chip must not ACK during tWR"
    m.stop()
    acked_at = m.wait_write()
    # the first poll after tWR gets the ACK; a poll costs ~ 13 edges
    poll = 40 * CYCLES_PER_EDGE
    assert stop_cycle + T_WR <= acked_at <= stop_cycle + T_WR + poll
    assert dev.image()[0x0040:0x0048] == b"\xaa" * 8


def test_other_device_address_not_acknowledged():
    dev = Eeprom24C256()
    m = Master(dev)
    m.start()
    assert not m.write_byte(0xA2)
    m.stop()
    m.start()
    assert m.write_byte(WRITE_ADDRESS)
    m.stop()


def test_repeated_start_instead_of_stop_writes_nothing():
    dev = Eeprom24C256()
    m = Master(dev)
    m.start()
    m.write_byte(WRITE_ADDRESS)
    m.write_byte(0)
    m.write_byte(0)
    m.write_byte(0x42)
    m.start()                 # aborts: no STOP, no write cycle
    m.write_byte(WRITE_ADDRESS)
    m.stop()
    assert not dev.busy(m.cycle)
    assert dev.image()[0] == 0xFF


def test_persistence_across_power_cycles(tmp_path):
    path = tmp_path / "ee.bin"
    dev = Eeprom24C256(path)
    m = Master(dev)
    m.write(0x7FC0, b"hello")
    m.wait_write()
    dev.power_off(m.cycle)
    assert path.stat().st_size == EEPROM_SIZE
    assert not list(tmp_path.glob("*.tmp")), "temp file left behind"
    dev2 = Eeprom24C256(path)
    assert Master(dev2).read(0x7FC0, 5) == b"hello"


def test_wrong_size_file_is_a_clear_error(tmp_path):
    path = tmp_path / "short.bin"
    path.write_bytes(b"\x00" * 100)
    with pytest.raises(EepromFileError, match=r"short\.bin.*100 bytes.*32768"):
        Eeprom24C256(path)


def test_missing_directory_is_a_clear_error(tmp_path):
    with pytest.raises(EepromFileError, match="does not exist"):
        Eeprom24C256(tmp_path / "nowhere" / "ee.bin")


def _start_page_write(n: int) -> tuple[Eeprom24C256, Master, bytes, int]:
    dev = Eeprom24C256()
    dev.memory[0x0400:0x0440] = b"\x00" * PAGE_SIZE
    m = Master(dev)
    data = bytes(range(0x80, 0x80 + n))
    m.write(0x0400, data)
    return dev, m, data, m.cycle


@pytest.mark.parametrize("n", [64, 10])
def test_torn_write_leaves_the_documented_prefix(n):
    for fraction_index in (0, 1, n // 3, n // 2, n - 1):
        dev, m, data, start = _start_page_write(n)
        done_at = start + (fraction_index + 1) * T_WR // n   # byte fraction_index is programmed here
        # one cycle before: bytes 0..fraction_index-1 new
        dev.power_off(done_at - 1)
        assert dev.image()[0x0400:0x0400 + n] == data[:fraction_index] + b"\x00" * (n - fraction_index)
        dev, m, data, start = _start_page_write(n)
        dev.power_off(done_at)
        k = fraction_index + 1
        assert dev.image()[0x0400:0x0400 + n] == data[:k] + b"\x00" * (n - k)


def test_cut_at_write_end_is_complete_and_at_start_is_nothing():
    dev, m, data, start = _start_page_write(PAGE_SIZE)
    dev.power_off(start + T_WR)
    assert dev.image()[0x0400:0x0440] == data
    dev, m, data, start = _start_page_write(PAGE_SIZE)
    dev.power_off(start)
    assert dev.image()[0x0400:0x0440] == b"\x00" * PAGE_SIZE


def test_cut_before_stop_writes_nothing():
    dev = Eeprom24C256()
    m = Master(dev)
    m.start()
    m.write_byte(WRITE_ADDRESS)
    m.write_byte(0x00)
    m.write_byte(0x00)
    for b in b"torn":
        m.write_byte(b)
    dev.power_off(m.cycle + 1)
    assert dev.image()[:4] == b"\xff" * 4


def test_torn_order_follows_the_address_counter_across_roll_over():
    dev = Eeprom24C256()
    m = Master(dev)
    data = bytes(range(1, 9))
    m.write(0x0000 + 60, data)   # offsets 60, 61, 62, 63, 0, 1, 2, 3
    dev.power_off(m.cycle + 5 * T_WR // 8)  # five of eight bytes done
    image = dev.image()
    assert image[60:64] == data[:4]
    assert image[0:1] == data[4:5]
    assert image[1:4] == b"\xff" * 3


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.integers(0, EEPROM_SIZE - 1),
                          st.binary(min_size=1, max_size=PAGE_SIZE + 6)), min_size=1, max_size=6))
def test_random_writes_and_reads_match_a_reference_model(ops):
    dev = Eeprom24C256()
    m = Master(dev)
    model = bytearray([0xFF]) * EEPROM_SIZE
    for is_write, addr, data in ops:
        if is_write:
            base, off = addr & ~(PAGE_SIZE - 1), addr & (PAGE_SIZE - 1)
            for i, b in enumerate(data):
                model[base | ((off + i) & (PAGE_SIZE - 1))] = b
            assert m.write(addr, data)
            m.wait_write()
        else:
            n = len(data)
            expected = bytes(model[(addr + i) % EEPROM_SIZE] for i in range(n))
            assert m.read(addr, n) == expected
    assert dev.image() == bytes(model)
