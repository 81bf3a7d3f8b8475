"""The board's devices as compiled records, run by the CPU's loop on every write of a watched port latch.

Each device kind keeps its state in a numpy structured array (one record per instance) that the compiled
code updates in place; the Python device objects are views on their row. A Core without a board has an
empty bus. How to add a device: docs/emulator.md, "Board API".
"""

from __future__ import annotations

import numpy as np

from emulator.devices.eeprom24c256 import EEPROM_DTYPE, EEPROM_SIZE, ERASED_BYTE, eeprom_update
from emulator.devices.stepper import STEPPER_DTYPE, stepper_update
from emulator.jit import compiled
from emulator.sfr import PORT_ADDRESSES

N_PORTS = len(PORT_ADDRESSES)
PORT_SHIFT = 4          # sfr[] index of port n's latch = n << PORT_SHIFT


class Bus:
    def __init__(self, steppers: int = 0, eeproms: int = 0):
        self.steppers = np.zeros(steppers, dtype=STEPPER_DTYPE)
        self.eeproms = np.zeros(eeproms, dtype=EEPROM_DTYPE)
        self.eeprom_memory = np.full((eeproms, EEPROM_SIZE), ERASED_BYTE, dtype=np.uint8)

    @classmethod
    def of(cls, devices) -> Bus:
        """A bus holding these devices (each is moved onto its row, state kept)."""
        kinds = [d.kind for d in devices]
        bus = cls(steppers=kinds.count("steppers"), eeproms=kinds.count("eeproms"))
        index = {"steppers": 0, "eeproms": 0}
        for device in devices:
            device.attach(bus, index[device.kind])
            index[device.kind] += 1
        return bus

    def watch_masks(self) -> np.ndarray:
        masks = np.zeros(N_PORTS, dtype=np.uint8)
        for records in (self.steppers, self.eeproms):
            for rec in records:
                masks[rec["port"]] |= rec["mask"]
        return masks


@compiled(entry=True)
def bus_see_latches(sfr, steppers, eeproms):
    """Every device takes the current latches as already seen (after power-on or reset)."""
    for i in range(steppers.shape[0]):
        steppers[i].seen = sfr[steppers[i].port << PORT_SHIFT]
    for i in range(eeproms.shape[0]):
        eeproms[i].seen = sfr[eeproms[i].port << PORT_SHIFT]


@compiled(entry=True)
def bus_drive(pins, eeproms):
    """Recompute the pin levels the devices let the ports take (only the EEPROM drives a pin: SDA)."""
    for port in range(N_PORTS):
        pins[port] = 0xFF
    for i in range(eeproms.shape[0]):
        e = eeproms[i]
        if not e.sda_drive:
            pins[e.port] &= ~(1 << e.sda_bit) & 0xFF


@compiled
def bus_pins(sfr, pins, steppers, eeproms, eeprom_memory, cycle):
    """A watched latch bit was written at board cycle `cycle`: update the devices whose bits changed.
    Returns True if a pin the devices drive changed level."""
    for i in range(steppers.shape[0]):
        m = steppers[i]
        latch = np.int64(sfr[m.port << PORT_SHIFT])
        if (latch ^ m.seen) & m.mask:
            stepper_update(m, latch >> m.shift, cycle)
        m.seen = latch
    driven = False
    for i in range(eeproms.shape[0]):
        e = eeproms[i]
        latch = np.int64(sfr[e.port << PORT_SHIFT])
        if (latch ^ e.seen) & e.mask:
            before = e.sda_drive
            eeprom_update(e, eeprom_memory[i], latch >> e.scl_bit, latch >> e.sda_bit, cycle)
            driven = driven or e.sda_drive != before
        e.seen = latch
    if driven:
        bus_drive(pins, eeproms)
    return driven
