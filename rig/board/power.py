"""Power-cycling a board: one interface, one implementation per kind of rig (docs/scenarios.md "Power" says
what each does on the emulated and the real board, and how long the power stays off)."""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable

import serial

from rig.board.capabilities import NONE, Ability, Capabilities
from rig.errors import PowerError

# Long enough for a real board's supply to drop below the brown-out level; on the emulator it is the
# emulated time the board spends switched off.
DEFAULT_OFF_TIME_S = 0.2


class Power(ABC):
    name = "power"

    def __init__(self, port: serial.SerialBase, off_time_s: float = DEFAULT_OFF_TIME_S,
                 caps: Capabilities = NONE):
        self.port = port
        self.off_time_s = off_time_s
        self.caps = caps

    @abstractmethod
    def off(self) -> None: ...

    @abstractmethod
    def on(self) -> None: ...

    def wait_off(self) -> None:
        """Stay off long enough for the supply to drain (between off() and on())."""
        if self.caps.has(Ability.CLOCK):
            # Emulated: let emulated time pass with the board unpowered (nothing can arrive).
            self.port.timeout = self.off_time_s
            self.port.read(1)
        else:
            time.sleep(self.off_time_s)

    def cycle(self) -> None:
        self.off()
        self.wait_off()
        self.on()


class LinePower(Power):
    name = "rts"

    def _switch(self, on: bool) -> None:
        try:
            if on:
                self.port.dtr = False  # not held in reset
            self.port.rts = on
        except (serial.SerialException, OSError) as e:
            raise PowerError(f"cannot switch the power {'on' if on else 'off'} with RTS: {e}") from None

    def off(self) -> None:
        self._switch(False)

    def on(self) -> None:
        self._switch(True)


class OperatorPower(Power):
    name = "operator"

    def __init__(self, port: serial.SerialBase, off_time_s: float = DEFAULT_OFF_TIME_S,
                 caps: Capabilities = NONE, ask: Callable[[str], str] = input):
        super().__init__(port, off_time_s, caps)
        self.ask = ask

    def _prompt(self, text: str) -> None:
        try:
            self.ask(text)
        except EOFError:
            raise PowerError("the operator prompt needs a terminal (stdin is closed)") from None

    def off(self) -> None:
        self._prompt("Switch the robot OFF (battery out), then press Enter: ")

    def on(self) -> None:
        self._prompt("Switch the robot ON, then press Enter: ")


POWERS = {p.name: p for p in (LinePower, OperatorPower)}
POWER_KINDS = tuple(POWERS)


def make_power(kind: str, port: serial.SerialBase, caps: Capabilities = NONE) -> Power:
    if kind not in POWERS:
        raise PowerError(f"unknown power control {kind!r} (choose {', '.join(POWER_KINDS)})")
    return POWERS[kind](port, caps=caps)
