"""Power-cycling a board: one interface, one implementation per kind of rig (docs/scenarios.md "Power").

- ``LinePower`` (default): the serial line's RTS drives the power. On the emulated board (``emu://`` and
  ``python -m emulator serve --pty``) RTS de-asserted is a cold power cut (RAM lost, EEPROM kept); on the
  real rig RTS switches the relay of the bench supply that stands in for the battery.
- ``OperatorPower``: the operator switches the robot off and on when asked (a real board without a relay).

Both wait ``off_time_s`` with the power off so the supply's capacitors drain; on the emulated board the
wait is emulated time (a read with the board off advances the clock), elsewhere it is host time.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable

import serial

from rig.capabilities import NONE, Ability, Capabilities

# Long enough for a real board's supply to drop below the brown-out level; on the emulator it is the
# emulated time the board spends switched off.
DEFAULT_OFF_TIME_S = 0.2
POWER_KINDS = ("rts", "operator")


class PowerError(Exception):
    pass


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

    def off(self) -> None:
        try:
            self.port.rts = False
        except (serial.SerialException, OSError) as e:
            raise PowerError(f"cannot switch the power off with RTS: {e}") from None

    def on(self) -> None:
        try:
            self.port.dtr = False  # not held in reset
            self.port.rts = True
        except (serial.SerialException, OSError) as e:
            raise PowerError(f"cannot switch the power on with RTS: {e}") from None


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


def make_power(kind: str, port: serial.SerialBase, caps: Capabilities = NONE) -> Power:
    if kind == "rts":
        return LinePower(port, caps=caps)
    if kind == "operator":
        return OperatorPower(port, caps=caps)
    raise PowerError(f"unknown power control {kind!r} (choose {', '.join(POWER_KINDS)})")
