"""Unipolar stepper coil decoding: four coil levels in, signed half-step count and fault reports out.

Decoding rules (docs/emulator.md, docs/pin-map.md):
- A coil pattern (coils A..D = bits 0..3) is one of the eight half-step positions of
  `HALF_STEP_SEQUENCE`, or 0000 (released), or illegal.
- From position p to position q, the move is the signed shortest distance d = q - p (mod 8, in -3..4):
  d = +-1 is a half step (counted +-1), d = +-2 is a full step (the rotor moves two positions of the
  half-step table, through the valid intermediate position; counted +-2 half-steps). This covers the
  one-phase-on (wave) and two-phase-on full-step patterns, which are every other entry of the table.
  d = +-3 or 4 is an illegal transition (the rotor cannot follow; direction undefined).
- 0000 releases the motor; the next pattern sets the position without counting a step.
- An illegal pattern or transition is reported (`StepFault`) and leaves the position unknown: the next
  valid pattern restarts from wherever it lands, like after a release.
- `restart(pattern)` (reset) and `power_on(pattern)` take the pattern present then as the starting point,
  unchecked: port latches are 1111 after a reset until the firmware writes them. Power-on also zeroes the
  step count (counts are "since power-on"); a reset keeps it.
"""

from __future__ import annotations

from dataclasses import dataclass

from emulator.devices.base import BoardDevice
from emulator.pins import HALF_STEP_SEQUENCE, PORT_MOTORS

RELEASED = 0b0000
COIL_MASK = 0b1111
N_POSITIONS = len(HALF_STEP_SEQUENCE)
HALF_STEP = 1
FULL_STEP = 2
POSITION_OF = {pattern: index for index, pattern in enumerate(HALF_STEP_SEQUENCE)}


@dataclass(frozen=True)
class StepFault:
    cycle: int
    motor: str
    from_pattern: int
    to_pattern: int
    reason: str

    def __str__(self) -> str:
        return (f"cycle {self.cycle}: {self.motor} motor coils {self.from_pattern:04b} -> "
                f"{self.to_pattern:04b}: {self.reason}")


class StepperDecoder(BoardDevice):
    """One motor's four coils: bits shift..shift+3 of the port latch (the ULN2003 inputs)."""

    def __init__(self, name: str, shift: int = 0, port: int = PORT_MOTORS):
        self.name = name
        self.port = port
        self.shift = shift
        self.watch_mask = COIL_MASK << shift
        self.steps = 0
        self.faults: list[StepFault] = []
        self.pattern = RELEASED
        self.position: int | None = None

    def restart(self, pattern: int) -> None:
        """Reset: the current pattern is the (unchecked) starting point; the step count is kept."""
        self.pattern = pattern & COIL_MASK
        self.position = None

    def power_on(self, latch: int) -> None:
        """Power-on: like restart, and the step count starts again from 0 (faults are kept)."""
        self.restart(latch >> self.shift)
        self.steps = 0

    def power_off(self, cycle: int) -> None:
        self.restart(RELEASED)

    def reset(self, latch: int, cycle: int) -> None:
        self.restart(latch >> self.shift)

    def on_pins(self, latch: int, cycle: int) -> None:
        self.update(latch >> self.shift, cycle)

    def update(self, pattern: int, cycle: int) -> None:
        pattern &= COIL_MASK
        previous = self.pattern
        if pattern == previous:
            return
        self.pattern = pattern
        if pattern == RELEASED:
            self.position = None
            return
        position = POSITION_OF.get(pattern)
        if position is None:
            self._fault(cycle, previous, pattern, "not a half-step pattern")
            self.position = None
            return
        if self.position is None:
            self.position = position
            return
        distance = (position - self.position) % N_POSITIONS
        if distance > N_POSITIONS // 2:
            distance -= N_POSITIONS
        if abs(distance) > FULL_STEP:
            self._fault(cycle, previous, pattern, f"skips {abs(distance) - 1} positions")
            self.position = None
            return
        self.steps += distance
        self.position = position

    def _fault(self, cycle: int, previous: int, pattern: int, reason: str) -> None:
        self.faults.append(StepFault(cycle, self.name, previous, pattern, reason))
