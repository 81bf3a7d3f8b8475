"""What a board offers beyond the serial protocol, bound once when its link is opened.

Labgrid style: a driver implements small protocols, and the binding asks each protocol once; the rest of
the rig asks the bound ``Capabilities`` (``caps.has(Ability.COILS)``, ``caps.get(Ability.MEMORY)``) and
never probes the port itself. The emulated board's ``link.probe`` (emulator/urlhandler, docs/emulator.md)
implements all of them; a real board implements none (everything it says comes over the protocol).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class MemoryProbe(Protocol):
    """Reads the board's memories without running it (no protocol traffic, no time passes)."""

    def read_xram(self, addr: int, n: int) -> bytes: ...
    def eeprom_image(self) -> bytes: ...


@runtime_checkable
class CoilProbe(Protocol):
    """Counts the stepper coils' half-steps and the illegal coil sequences since power-on."""

    def motor_steps(self) -> tuple[int, int]: ...
    def motor_faults(self) -> list[str]: ...


@runtime_checkable
class BoardClock(Protocol):
    """The board's own time: exact machine cycles (emulated time), and its crystal."""

    @property
    def time_s(self) -> float: ...
    @property
    def clock_hz(self) -> int: ...


class Ability(Enum):
    MEMORY = MemoryProbe  # XRAM and EEPROM read directly
    COILS = CoilProbe  # stepper half-steps and coil faults observed
    CLOCK = BoardClock  # exact cycles: the rig's time is the board's (and a power cut waits in it)


@dataclass(frozen=True)
class Capabilities:
    bound: dict[Ability, Any]

    def has(self, ability: Ability) -> bool:
        return ability in self.bound

    def get(self, ability: Ability) -> Any:
        try:
            return self.bound[ability]
        except KeyError:
            raise LookupError(f"this board offers no {ability.name.lower()} probe") from None

    @property
    def board(self) -> str:
        """The board kind the log's metadata names: emulated (it keeps the board's time) or real."""
        return "emulated" if self.has(Ability.CLOCK) else "real"


NONE = Capabilities({})


def bind(port: Any) -> Capabilities:
    """The abilities of an open port's driver: each protocol its probe implements (``port.probe``, the
    emulator's driver object; a plain serial port has none)."""
    driver = getattr(port, "probe", None)
    return Capabilities({a: driver for a in Ability if isinstance(driver, a.value)})
