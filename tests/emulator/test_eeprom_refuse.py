"""The emulated 24C256's injected NACK (Eeprom24C256.refuse_addresses, probe.eeprom_refuse; docs/emulator.md,
"The 24C256 model"), seen the way the firmware sees it: an EE_READ whose address the chip refuses is answered
NAK EEPROM_FAIL (docs/protocol.md), one it acknowledges is answered with the bytes."""

from __future__ import annotations

from pathlib import Path

import pytest

import rig.board.protocol as P
from rig.board import link as L

IMAGE = Path(__file__).resolve().parents[2] / "firmware" / "robot.ihx"
ADDR = 0x1000


@pytest.fixture
def link():
    link = L.RobotLink(L.open_port(L.emu_url(IMAGE, None, seed=1), 57600))
    link.wait_boot()
    link.ee_write(ADDR, bytes(range(1, 9)))
    yield link
    link.close()


def read_fails(link: L.RobotLink, addr: int) -> bool:
    try:
        got = link.ee_read(addr, 4)
    except L.NakError as e:
        assert e.reason == P.NAK_EEPROM_FAIL
        return True
    assert got == bytes(range(1 + addr - ADDR, 5 + addr - ADDR))
    return False


def test_only_the_chosen_addresses_are_refused(link):
    link.port.probe.eeprom_refuse(ADDR + 2, ADDR + 3)
    assert [read_fails(link, ADDR + k) for k in range(4)] == [False, False, True, False]
    assert link.port.probe.eeprom_refusals() == 1
    link.port.probe.eeprom_refuse(0, 0)
    assert not read_fails(link, ADDR + 2)


def test_after_and_times_count_the_selections_in_the_range(link):
    link.port.probe.eeprom_refuse(ADDR, ADDR + 1, after=2, times=2)
    assert [read_fails(link, ADDR) for _ in range(6)] == [False, False, True, True, False, False]
    assert link.port.probe.eeprom_refusals() == 2


def test_the_fault_survives_a_power_cycle(link):
    link.port.probe.eeprom_refuse(ADDR, ADDR + 4)
    link.port.rts = False
    link.port.rts = True
    link.wait_boot()
    assert read_fails(link, ADDR)


@pytest.mark.parametrize("args", [(-1, 4), (8, 4), (0, 0x8001), (0, 4, -1), (0, 4, 0, -1)])
def test_a_bad_range_or_count_is_refused(link, args):
    with pytest.raises(ValueError, match="refuse_addresses"):
        link.port.probe.eeprom_refuse(*args)
