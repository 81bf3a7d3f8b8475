"""The one interface every board device implements (emu8051-style pin callbacks).

A device watches some bits of one port latch (`port`, `watch_mask`). The board calls `on_pins` with the
whole latch and the board cycle when a watched bit was written to a new level, and reads back `drive()`:
the levels the device lets that port's pins take (open drain: 1 = released, 0 = pulled low). Power and
reset reach every device through `power_on`, `power_off` and `reset`; `close` when the board is left
for good. Adding a device to the board = one class with these methods + one entry in Board.devices.
"""

from __future__ import annotations

RELEASED = 0xFF


class BoardDevice:
    port: int = 0          # which port latch (0..3) the device is wired to
    watch_mask: int = 0    # latch bits the device must see change

    def on_pins(self, latch: int, cycle: int) -> None:
        """A watched bit of the port latch changed at board cycle `cycle`."""

    def drive(self) -> int:
        """Pin levels the device lets the port take (AND-ed with the latch by the CPU's port reads)."""
        return RELEASED

    def power_on(self, latch: int) -> None:
        """Power came on; `latch` is the port latch then (0xFF after the CPU's reset)."""

    def power_off(self, cycle: int) -> None:
        """Power died at board cycle `cycle`."""

    def reset(self, latch: int, cycle: int) -> None:
        """The CPU's RST pin drove every latch to `latch` (0xFF) at `cycle`."""

    def close(self) -> None:
        """The board is left for good (save what must survive)."""
