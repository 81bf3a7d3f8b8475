"""What a board offers beyond the serial protocol, bound once when its link is opened.

Labgrid style: a driver implements small protocols; ``bind`` asks once which ones, and the rest of the rig
asks the bound abilities (``caps.has(Ability.COILS)``, ``caps.get(Ability.MEMORY)``), never the port. The
emulated board's ``port.probe`` (emulator/urlhandler, docs/emulator.md) implements all three; a real board
none (all it says comes over the protocol).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class MemoryProbe(Protocol):  # reads XRAM and the EEPROM without running the board
    def read_xram(self, addr: int, n: int) -> bytes: ...
    def eeprom_image(self) -> bytes: ...


@runtime_checkable
class CoilProbe(Protocol):  # half-steps and illegal coil sequences of the steppers since power-on
    def motor_steps(self) -> tuple[int, int]: ...
    def motor_faults(self) -> list[str]: ...


@runtime_checkable
class BoardClock(Protocol):  # exact machine cycles: the rig's time is the board's (rig/board/link.py LinkClock)
    cycles: int      # machine cycles (CLOCKS_PER_MACHINE_CYCLE oscillator clocks each) since the board started
    clock_hz: int


@runtime_checkable
class LineFaults(Protocol):  # what the emulated line's noise did (emu:// noise=..., docs/emulator.md)
    counts: dict


@runtime_checkable
class FrameReads(Protocol):  # a length-prefixed frame's first bytes and its rest in one go (emu:// on a clean line)
    # rule = (overhead, start byte, index of the length byte, largest length); deadline and rest_cycles in
    # the BoardClock's cycles (a board offering it offers the clock)
    def read_frame(self, rule: tuple[int, int, int, int], deadline: int, rest_cycles: int) -> tuple[bytes, bool]: ...


class Ability(Enum):
    MEMORY = MemoryProbe
    COILS = CoilProbe
    CLOCK = BoardClock
    LINE_FAULTS = LineFaults
    FRAMES = FrameReads


@dataclass(frozen=True)
class Capabilities:
    bound: dict[Ability, Any]

    def has(self, ability: Ability) -> bool:
        return ability in self.bound

    def get(self, ability: Ability) -> Any:
        if ability not in self.bound:
            raise LookupError(f"this board offers no {ability.name.lower()} probe")
        return self.bound[ability]

    @property
    def board(self) -> str:
        """The kind of board the log names: emulated (it keeps the board's time) or real."""
        return "emulated" if self.has(Ability.CLOCK) else "real"


NONE = Capabilities({})


def bind(port: Any) -> Capabilities:
    """The abilities of an open port: each protocol its driver objects (``port.probe``, ``port.line_noise``
    when the emulated line is noisy, ``port.frames`` when it is clean) implement."""
    drivers = [d for d in (getattr(port, name, None) for name in ("probe", "line_noise", "frames")) if d is not None]
    return Capabilities({a: d for a in Ability for d in drivers if isinstance(d, a.value)})
