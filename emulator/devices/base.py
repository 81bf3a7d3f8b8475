"""The one interface every board device implements (emu8051-style pin callbacks, compiled).

A device watches `watch_mask` bits of one port latch and keeps its state in its `kind`'s record array of
the board's compiled bus (emulator/devices/bus.py), an array the device kind brings (`records`); power and
reset reach it from the board through the methods below (docs/emulator.md, "Board API").
"""

from __future__ import annotations

from types import SimpleNamespace

LATCH_RELEASED = 0xFF     # a port latch after reset: every pin released (pulled up)


class BoardDevice:
    kind: str = ""         # its record array in the bus ("steppers", "eeproms")
    port: int = 0          # which port latch (0..3) the device is wired to
    watch_mask: int = 0    # latch bits whose change the device must see

    @classmethod
    def records(cls, n: int) -> dict:
        """The arrays of n devices of this kind, by the bus attribute that holds each (`kind` first)."""
        raise NotImplementedError(f"{cls.__name__} does not say what its records are")

    def attach_alone(self) -> None:
        """Keep the device's state in records of its own (a device outside any board)."""
        self.attach(SimpleNamespace(**self.records(1)), 0)

    def attach(self, bus, index: int) -> None:
        """Keep the device's state in row `index` of `bus`'s `kind` records (state carried over)."""
        records = getattr(bus, self.kind)
        old = getattr(self, "rec", None)
        self.rec = records[index]   # the record the compiled loop updates
        if old is not None:
            records[index] = old

    def power_on(self, latch: int) -> None:
        """Power came on; `latch` is the port latch then (0xFF after the CPU's reset)."""

    def power_off(self, cycle: int) -> None:
        """Power died at board cycle `cycle`."""

    def reset(self, latch: int, cycle: int) -> None:
        """The CPU's RST pin drove every latch to `latch` (0xFF) at `cycle`."""

    def close(self) -> None:
        """The board is left for good (save what must survive)."""
