"""The one interface every board device implements (emu8051-style pin callbacks, compiled).

A device watches some bits of one port latch (`port`, `watch_mask`) and keeps its state in a record of
the board's compiled bus (`kind` names its record array in emulator/devices/bus.py; `attach` moves the
device onto its row). On every write that changes a watched bit, the CPU's run loop calls the kind's
compiled update with the latch and the board cycle, and the pins the device drives are fed back (open
drain). Power and reset reach every device from the board through the methods below. Adding a device
= one class with these + one entry in Board.devices (a new kind also adds its update to the bus).
"""

from __future__ import annotations

RELEASED = 0xFF


class BoardDevice:
    kind: str = ""         # its record array in the bus ("steppers", "eeproms")
    port: int = 0          # which port latch (0..3) the device is wired to
    watch_mask: int = 0    # latch bits whose change the device must see

    def attach(self, bus, index: int) -> None:
        """Keep the device's state in row `index` of `bus` (state carried over)."""

    def power_on(self, latch: int) -> None:
        """Power came on; `latch` is the port latch then (0xFF after the CPU's reset)."""

    def power_off(self, cycle: int) -> None:
        """Power died at board cycle `cycle`."""

    def reset(self, latch: int, cycle: int) -> None:
        """The CPU's RST pin drove every latch to `latch` (0xFF) at `cycle`."""

    def close(self) -> None:
        """The board is left for good (save what must survive)."""
