"""Unipolar stepper coil decoding: four coil levels in, signed half-step count and fault reports out.

The rules (positions of `HALF_STEP_SEQUENCE`, the signed shortest distance, release, faults) are
docs/emulator.md, "Stepper decoding". `restart` (reset) and `power_on` take the pattern present then
as the unchecked starting point (latches are 1111 after a reset until the firmware writes them); only
power-on zeroes the step count. The decoder runs compiled (`stepper_update`), inside the CPU's run loop
on every write of its port latch (emulator/devices/bus.py); `StepperDecoder` is its Python face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from emulator.devices.base import BoardDevice
from emulator.jit import compiled
from emulator.pins import HALF_STEP_SEQUENCE, PORT_MOTORS

COILS_RELEASED = 0b0000   # no coil driven: the motor holds no position
COIL_MASK = 0b1111
N_POSITIONS = len(HALF_STEP_SEQUENCE)
FULL_STEP = 2  # positions; one position is a half-step
UNKNOWN = -1
POSITION_OF = np.full(COIL_MASK + 1, UNKNOWN, dtype=np.int64)
for _index, _pattern in enumerate(HALF_STEP_SEQUENCE):
    POSITION_OF[_pattern] = _index

FAULT_CAPACITY = 256          # fault records kept in compiled code until the board collects them
NOT_A_HALF_STEP = 0           # fault "skipped" field: 0 = the pattern itself is illegal
STEPPER_DTYPE = np.dtype([
    ("port", np.int64), ("shift", np.int64), ("mask", np.int64),   # wiring: coils = latch bits shift..+3
    ("seen", np.int64),            # the port latch at the last call
    ("pattern", np.int64), ("position", np.int64), ("steps", np.int64),
    ("n_faults", np.int64),
    ("faults", np.int64, (FAULT_CAPACITY, 4)),   # cycle, from pattern, to pattern, positions skipped
])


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


@compiled
def _fault(m, cycle, previous, pattern, skipped):
    k = m.n_faults
    if k < FAULT_CAPACITY:
        m.faults[k, 0] = cycle
        m.faults[k, 1] = previous
        m.faults[k, 2] = pattern
        m.faults[k, 3] = skipped
    m.n_faults = k + 1
    m.position = UNKNOWN


@compiled(entry=True)
def stepper_update(m, pattern, cycle):
    """The coil pattern is now `pattern` (board cycle `cycle`)."""
    pattern &= COIL_MASK
    previous = m.pattern
    if pattern == previous:
        return
    m.pattern = pattern
    if pattern == COILS_RELEASED:
        m.position = UNKNOWN
        return
    position = POSITION_OF[pattern]
    if position == UNKNOWN:
        _fault(m, cycle, previous, pattern, NOT_A_HALF_STEP)
        return
    if m.position == UNKNOWN:
        m.position = position
        return
    distance = (position - m.position) % N_POSITIONS
    if distance > N_POSITIONS // 2:
        distance -= N_POSITIONS
    if abs(distance) > FULL_STEP:
        _fault(m, cycle, previous, pattern, abs(distance) - 1)
        return
    m.steps += distance
    m.position = position


class StepperDecoder(BoardDevice):
    """One motor's four coils: bits shift..shift+3 of the port latch (the ULN2003 inputs)."""

    kind = "steppers"

    def __init__(self, name: str, shift: int = 0, port: int = PORT_MOTORS):
        self.name, self.port, self.shift, self.watch_mask = name, port, shift, COIL_MASK << shift
        self._faults: list[StepFault] = []
        self.attach_alone()
        self.restart(COILS_RELEASED)

    @classmethod
    def records(cls, n: int) -> dict:
        return {"steppers": np.zeros(n, dtype=STEPPER_DTYPE)}

    def attach(self, bus, index: int) -> None:
        super().attach(bus, index)
        self.rec["port"], self.rec["shift"], self.rec["mask"] = self.port, self.shift, self.watch_mask

    @property
    def steps(self) -> int:
        return int(self.rec["steps"])

    @property
    def faults(self) -> list[StepFault]:
        """Every illegal pattern or transition so far."""
        self.collect_faults()
        return self._faults

    @property
    def faults_collected(self) -> int:
        """How many faults were already moved out of the compiled record (the record itself not read)."""
        return len(self._faults)

    def collect_faults(self) -> None:
        """Move the fault records the compiled decoder wrote into `faults`."""
        if not self.rec["n_faults"]:
            return
        for cycle, previous, pattern, skipped in self.rec["faults"][:min(int(self.rec["n_faults"]), FAULT_CAPACITY)]:
            reason = "not a half-step pattern" if skipped == NOT_A_HALF_STEP else f"skips {skipped} positions"
            self._faults.append(StepFault(int(cycle), self.name, int(previous), int(pattern), reason))
        self.rec["n_faults"] = 0

    def restart(self, pattern: int) -> None:
        """Reset: the current pattern is the (unchecked) starting point; the step count is kept."""
        self.rec["pattern"], self.rec["position"] = pattern & COIL_MASK, UNKNOWN

    def update(self, pattern: int, cycle: int) -> None:
        stepper_update(self.rec, pattern, cycle)
        if self.rec["n_faults"] >= FAULT_CAPACITY:
            self.collect_faults()

    # BoardDevice
    def power_on(self, latch: int) -> None:
        """Power-on: like restart, and the step count starts again from 0 (faults are kept)."""
        self.restart(latch >> self.shift)
        self.rec["steps"] = 0

    def power_off(self, cycle: int) -> None:
        self.restart(COILS_RELEASED)

    def reset(self, latch: int, cycle: int) -> None:
        self.restart(latch >> self.shift)
