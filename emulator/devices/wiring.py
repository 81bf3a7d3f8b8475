"""The device kinds the board's bus carries, and the compiled routing of a watched latch write to their
models (the run loop calls `bus_pins`). The one module that imports both the bus and the device models:
the bus knows no device kind, the devices know no bus (emulator/devices/bus.py).
"""

from __future__ import annotations

import numpy as np

from emulator.devices.bus import PORT_SHIFT, Bus, bus_drive
from emulator.devices.eeprom24c256 import Eeprom24C256, eeprom_update
from emulator.devices.stepper import StepperDecoder, stepper_update
from emulator.jit import compiled

# The kinds, in the order of the run loop's arguments (Core._bind_run_arrays: steppers, eeproms, memory)
DEVICE_KINDS = (StepperDecoder, Eeprom24C256)


def new_bus(devices=()) -> Bus:
    """A bus of the board's device kinds holding `devices` (none: the bus of a Core without a board)."""
    return Bus.of(DEVICE_KINDS, tuple(devices))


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
