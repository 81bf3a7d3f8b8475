"""The board's devices as compiled records, run by the CPU's loop on every write of a watched port latch.

Each device kind keeps its state in a numpy structured array (one record per instance) that the compiled
code updates in place; the Python device objects are views on their row. The kinds bring their arrays
(`BoardDevice.records`): this module knows none of them; emulator/devices/wiring.py names the kinds the
board carries and routes a latch write to their models. A Core without a board has an empty bus. How to
add a device: docs/emulator.md, "Board API".
"""

from __future__ import annotations

import numpy as np

from emulator.jit import compiled
from emulator.sfr import PORT_ADDRESSES

N_PORTS = len(PORT_ADDRESSES)
PORT_SHIFT = 4          # sfr[] index of port n's latch = n << PORT_SHIFT


class Bus:
    """The record arrays of every device kind in `kinds` (BoardDevice subclasses), as attributes named by
    the kinds (`records`); `counts` says how many devices of each kind (by `kind`, none when left out)."""

    def __init__(self, kinds, counts: dict[str, int] | None = None):
        self.kinds = tuple(kinds)
        counts = counts or {}
        for kind in self.kinds:
            for name, array in kind.records(counts.get(kind.kind, 0)).items():
                setattr(self, name, array)

    @classmethod
    def of(cls, kinds, devices) -> Bus:
        """A bus of these kinds holding these devices (each is moved onto its row, state kept)."""
        names = [d.kind for d in devices]
        bus = cls(kinds, {kind.kind: names.count(kind.kind) for kind in kinds})
        index = dict.fromkeys(names, 0)
        for device in devices:
            device.attach(bus, index[device.kind])
            index[device.kind] += 1
        return bus

    def watch_masks(self) -> np.ndarray:
        masks = np.zeros(N_PORTS, dtype=np.uint8)
        for kind in self.kinds:
            for rec in getattr(self, kind.kind):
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
