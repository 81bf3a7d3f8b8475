"""The connection to the board: opening it, the handshake after every boot, the power cut, and what the
board lets the rig read besides the protocol (its capabilities, bound when the link is opened)."""

from __future__ import annotations

from collections.abc import Callable

import serial

from rig.board import protocol as P
from rig.board.capabilities import Ability, Capabilities
from rig.board.eeprom_layout import EEPROM_SIZE, XRAM_Q_ADDR
from rig.board.link import LinkError, RobotLink, SlotReply, open_port
from rig.board.power import Power, make_power
from rig.errors import UsageError

FIRMWARE_VERSION_MAJOR = P.FIRMWARE_VERSION_MAJOR  # the protocol version this rig speaks (HELLO must report it)
BOOT_PROBE_S = 0.5  # a real board may have booted long before the rig opened its port: wait this long


class RigInputError(UsageError):
    """Bad input to the rig (exit code 2): missing image or port, a board that does not speak the protocol."""


class Connection:
    """One open board: the protocol link, its power control and its capabilities."""

    def __init__(self, url: str, baud: int, power: str, ask: Callable[[str], str] | None = None):
        self.port = open_port(url, baud)  # LinkError: nothing opened
        self.link = RobotLink(self.port)
        self.caps: Capabilities = self.link.caps
        try:
            self.power: Power = make_power(power, self.port, self.caps)
        except Exception:
            self.close()
            raise
        if ask is not None and hasattr(self.power, "ask"):
            self.power.ask = ask

    def close(self) -> str | None:
        """Close the port (the emulated board saves its EEPROM file now). Returns why that failed, if it did
        (a file that could not be written must not pass unnoticed)."""
        try:
            self.port.close()
        except (OSError, serial.SerialException) as e:
            return str(e).splitlines()[0] if str(e) else type(e).__name__
        except Exception:  # noqa: BLE001 - closing must not hide the run's outcome
            pass
        return None

    @property
    def line_faults(self) -> dict | None:
        """What the emulated line's noise did to the bytes, per direction (None: a clean or real line)."""
        return self.caps.get(Ability.LINE_FAULTS).counts if self.caps.has(Ability.LINE_FAULTS) else None

    @property
    def clock_hz(self) -> int | None:
        return self.caps.get(Ability.CLOCK).clock_hz if self.caps.has(Ability.CLOCK) else None

    def first_boot(self) -> P.Frame | None:
        """The BOOT frame after the port opened (None: a real board that booted before)."""
        if self.caps.has(Ability.CLOCK):  # the emulated board powers on with the port
            return self.link.wait_boot(lost_ok=True)   # None: damaged on a noisy line (HELLO tells)
        try:
            return self.link.wait_boot(BOOT_PROBE_S)
        except LinkError:
            return None

    def handshake(self, config: bytes) -> SlotReply:
        """After power-on or reset (BOOT seen): HELLO, CONFIG, LOAD. Returns the LOAD reply."""
        hello = self.link.hello()
        if hello.version_major != FIRMWARE_VERSION_MAJOR:
            raise RigInputError(f"the robot speaks protocol {hello.version_major}.{hello.version_minor}, "
                                f"this rig {FIRMWARE_VERSION_MAJOR}.x")
        self.link.configure(config)
        return self.link.load()

    def power_cut(self) -> None:
        """Power off, wait for the supply to drain, power on (the BOOT comes next)."""
        self.power.off()
        self.power.wait_off()
        self.link.discard_input()
        self.power.on()

    # ---- reading the board ----
    def read_q(self, n: int, via_link: bool) -> bytes:
        """The Q table: over the protocol (Q_READ), or straight from XRAM when the board has a memory probe."""
        if not via_link and self.caps.has(Ability.MEMORY):
            return self.caps.get(Ability.MEMORY).read_xram(XRAM_Q_ADDR, n)
        return self.link.q_read(0, n)

    def eeprom_image(self) -> bytes:
        if self.caps.has(Ability.MEMORY):
            return self.caps.get(Ability.MEMORY).eeprom_image()
        return self.link.ee_read(0, EEPROM_SIZE)
