"""The mini-robot board: AT89C52 core + 24C256 EEPROM + two steppers + the UART line to the host.

Board time (`board.cycles`, monotonic across power cycles: every cycle argument and device timestamp is a
board cycle), the host side of the UART and the devices inside the compiled loop: docs/emulator.md,
"Board API" and "The link".
"""

from __future__ import annotations

import math
import os
from collections import deque
from itertools import repeat
from typing import NamedTuple

import numpy as np

from emulator import core as core_module
from emulator import hexfile
from emulator.core import NO_LIMIT, STOP_DEVICE, STOP_ERROR, STOP_POWERDOWN, TX_QUEUE_SIZE
from emulator.cpustate import CLOCKS_PER_MACHINE_CYCLE
from emulator.devices.base import BoardDevice
from emulator.devices.bus import bus_drive, bus_see_latches
from emulator.devices.eeprom24c256 import Eeprom24C256
from emulator.devices.stepper import StepFault, StepperDecoder
from emulator.devices.wiring import new_bus
from emulator.pins import CLOCK_HZ, LEFT_MOTOR_SHIFT, RIGHT_MOTOR_SHIFT, XRAM_SIZE
from emulator.sfr import port_index
from emulator.uart import BAUD_TOLERANCE, LOST, resample

DEFAULT_BAUD = 57600
BITS_PER_FRAME = 10             # 8N1: start + 8 data + stop
RUN_CHUNK_INSTRUCTIONS = 1 << 20   # bound on one core.run call, so Python regains control regularly
# seconds_to_cycles scales by this before rounding up: a time that is a whole number of cycles up to a float's
# rounding error (relative, a few 1e-16) is that number; any real fraction of a cycle (below 2**40 cycles, 13
# days of board time) still rounds up
SECONDS_ROUNDING = 1 - 1e-12

# CPU states
RUNNING = "running"
POWERED_OFF = "off"
HELD_IN_RESET = "reset"
POWERED_DOWN = "power-down"


class EmulatorError(Exception):
    """The emulated board cannot go on (undefined opcode, bad image, bad request)."""


class FrameRule(NamedTuple):
    """A length-prefixed frame as the host's protocol defines it (the board knows no protocol): `overhead`
    bytes besides the payload, the first of them `start`, the payload's length at index `length_at` (at most
    `length_max`). Board.advance_to_frame reads one in one run of the compiled loop."""
    overhead: int
    start: int
    length_at: int
    length_max: int


# A host byte on its way to the board is a plain tuple (built for every byte sent: a dataclass costs more):
# (value, board cycle at which its stop bit completes, the line's bit time when it was sent).
HostByte = tuple[int, int, float]


def uart_resample(value: int, sender_bit: float, receiver_bit: float) -> int | None:
    """What a receiver with bit time `receiver_bit` reads from an 8N1 frame sent with `sender_bit`
    (emulator/uart.py); None when the start-bit sample is 1 (the byte is lost)."""
    out = int(resample(value, float(sender_bit), float(receiver_bit)))
    return None if out == LOST else out


def power_cycle_seed(board_seed: int, power_cycle: int) -> int:
    """A different but deterministic RAM seed for each power-on of the board."""
    state = np.random.SeedSequence([board_seed, power_cycle]).generate_state(1, dtype=np.uint32)
    return int(state[0])


def load_image(image: bytes | bytearray | str | os.PathLike) -> bytes:
    """Code bytes from raw bytes or an Intel HEX file (through emulator.hexfile)."""
    if isinstance(image, (bytes, bytearray)):
        return bytes(image)
    return hexfile.load_image(image)


class LoopExits:
    """A count of core.run calls, kept in an object of its own: counting in an attribute of the Board class
    would change the class at every exit and so undo the interpreter's attribute caches for every board."""

    __slots__ = ("count",)

    def __init__(self) -> None:
        self.count = 0


class Board:
    loop_exits = LoopExits()   # core.run calls by every board of this process: how often the compiled loop was left

    def __init__(self, image, eeprom_path=None, xram_size: int = XRAM_SIZE, seed: int = 0,
                 clock_hz: int = CLOCK_HZ, baudrate: int = DEFAULT_BAUD, engine: str | None = None):
        if not isinstance(seed, int) or seed < 0:
            raise EmulatorError(f"board seed must be a non-negative integer, got {seed!r}")
        self.clock_hz = clock_hz
        self.seed = seed
        code = load_image(image)
        self.eeprom = Eeprom24C256(eeprom_path, clock_hz=clock_hz)
        self.left = StepperDecoder("left", shift=LEFT_MOTOR_SHIFT)
        self.right = StepperDecoder("right", shift=RIGHT_MOTOR_SHIFT)
        # The board's devices (emulator/devices/base.py): pins, power and reset reach them from here only.
        self.devices: tuple[BoardDevice, ...] = (self.left, self.right, self.eeprom)
        self.bus = new_bus(self.devices)        # their compiled records, run inside the CPU's loop
        # the steppers' step and fault counts, columns of their records (rows in registration order: left,
        # right) read through memoryviews: the rig's coil probe reads them at every move
        steppers = self.bus.steppers
        assert steppers["shift"].tolist() == [LEFT_MOTOR_SHIFT, RIGHT_MOTOR_SHIFT]
        self._motor_steps = memoryview(steppers["steps"])
        self._motor_fault_counts = memoryview(steppers["n_faults"])
        self.core = core_module.Core(code, xram_size=xram_size, clock_hz=clock_hz, bus=self.bus, engine=engine)
        self.power_cycles = 0
        self.state = POWERED_OFF
        self._base = 0          # board cycle at which core.cycles was 0 (valid while RUNNING)
        # Board time now (read-only for callers), a plain int attribute kept up to date after every run and
        # state change: the host side reads it several times per host read, and an attribute read runs no code
        self.cycles = 0
        self._handed_until = 0  # board cycle at which the last host byte handed to the core arrives
        self._cut_at: int | None = None
        self._host_queue: deque[HostByte] = deque()
        # bytes the firmware sent on TXD, not read yet: values, and the board cycle each stop bit completed
        self._rx_values = bytearray()
        self._rx_cycles: list[int] = []
        self._lost_while_stopped = 0   # host bytes that reached a board that was off or held in reset
        self._rejected = 0             # host bytes the UART rejected in earlier power cycles
        self.baudrate = 0              # none yet: set_baudrate sets it and the line's time unit
        self._line_free = (0, 1)       # (board cycle * den at which the line is free, den)
        self.set_baudrate(baudrate)
        self.power_on()

    # ----- time -----
    @property
    def time_s(self) -> float:
        return self.cycles * CLOCKS_PER_MACHINE_CYCLE / self.clock_hz

    def seconds_to_cycles(self, seconds: float) -> int:
        """Whole board cycles of at least `seconds`; a cycle count converted to seconds (cycles * 12 /
        clock_hz) comes back as the same count (the float's rounding error is not a cycle more)."""
        return math.ceil(seconds * self.clock_hz / CLOCKS_PER_MACHINE_CYCLE * SECONDS_ROUNDING)

    def _freeze(self, state: str, at: int | None = None) -> None:
        if at is not None:
            self.cycles = at
        self.state = state

    def _unfreeze(self) -> None:
        self._base = self.cycles - self.core.cycles
        self.state = RUNNING

    # ----- pins -----
    def _latch(self, port: int) -> int:
        return int(self.core.sfr[port_index(port)])

    def _arm_pins(self) -> None:
        """After power-on or reset: devices take the latches as seen; the pins they drive are applied."""
        bus_see_latches(self.core.sfr, self.bus.steppers, self.bus.eeproms)
        bus_drive(self.core.port_pins, self.bus.eeproms)

    # ----- power and reset -----
    def power_on(self) -> None:
        """Cold start: RAM random (seeded per power cycle), SFRs at reset values, EEPROM bus idle."""
        if self.state != POWERED_OFF:
            return
        self.power_cycles += 1
        self._rejected += self.core.rx_rejected     # the core's counters restart with it
        self.core.power_on(power_cycle_seed(self.seed, self.power_cycles))
        self._unfreeze()
        for device in self.devices:
            device.power_on(self._latch(device.port))
        self._arm_pins()

    def power_off(self) -> None:
        """Power cut now: an EEPROM write cycle in progress is torn, the CPU stops, RAM is lost."""
        self._power_dies(self.cycles)

    def _power_dies(self, cycle: int) -> None:
        self._cut_at = None
        if self.state == POWERED_OFF:
            return
        self._collect_tx(limit=cycle)
        for device in self.devices:
            device.power_off(cycle)
        # The CPU may have run a few cycles past the cut inside its last instruction: time stays monotonic.
        self._freeze(POWERED_OFF, at=max(cycle, self.cycles))

    def cut_power_at(self, cycle: int) -> None:
        """Power dies at that exact board cycle (the next advance_to that reaches it)."""
        if cycle < self.cycles:
            raise EmulatorError(f"cut_power_at({cycle}): the board is already at cycle {self.cycles}")
        self._cut_at = int(cycle)

    def set_reset(self, asserted: bool) -> None:
        """The RST pin: held high = the CPU is held in reset (ports high); released = it runs from 0."""
        if self.state == POWERED_OFF:
            return
        if asserted:
            if self.state == HELD_IN_RESET:
                return
            now = self.cycles
            self._collect_tx(limit=now)
            self._freeze(HELD_IN_RESET, at=now)
            self.core.reset()
            for device in self.devices:      # reset drives every latch to 1
                device.reset(self._latch(device.port), now)
            self._arm_pins()
        elif self.state == HELD_IN_RESET:
            self._unfreeze()

    def reset_pulse(self) -> None:
        """A short pulse on RST: SFRs to reset values, RAM kept, the program restarts at 0."""
        self.set_reset(True)
        self.set_reset(False)

    # ----- the UART line -----
    def set_baudrate(self, baudrate: int) -> None:
        if baudrate <= 0:
            raise EmulatorError(f"baud rate must be positive, got {baudrate}")
        if baudrate == self.baudrate:
            return        # pyserial reconfigures the port at every timeout change: nothing to redo then
        self.baudrate = baudrate
        # bit time = clock / (12 * baud) cycles: line times are integers in units of 1 / (12 * baud) cycle
        den = CLOCKS_PER_MACHINE_CYCLE * baudrate
        free, old_den = self._line_free
        self._line_free = (-(-free * den // old_den), den)   # (rounded up if bytes are still in flight)
        self.line_bit_cycles = self.clock_hz / den
        # a UART frame (10 bits) in line units, and in whole cycles when the bit time is a whole number of
        # cycles (11.0592 MHz at the usual rates): send() then steps the arrivals by it instead of dividing each
        self._frame_units = BITS_PER_FRAME * self.clock_hz
        self._frame_cycles = self._frame_units // den if self._frame_units % den == 0 else None
        self._line_tolerance = BAUD_TOLERANCE * self.line_bit_cycles

    def send(self, data: bytes) -> None:
        """Queue host bytes on RXD: byte k's stop bit completes one frame after byte k-1's (or after now)."""
        free, den = self._line_free
        frame = self._frame_units
        start = self.cycles * den
        if free < start:
            free = start
        data = bytes(data)
        n = len(data)
        step = self._frame_cycles
        if step is not None:    # whole cycles per frame: stop bit k completes at ceil(free / den) + k * step
            first = -(-free // den)
            arrivals = range(first + step, first + (n + 1) * step, step)
        else:                   # each byte's stop bit rounded up to a whole cycle
            arrivals = [-(-stop // den) for stop in range(free + frame, free + n * frame + 1, frame)]
        self._host_queue.extend(zip(data, arrivals, repeat(self.line_bit_cycles)))
        self._line_free = (free + n * frame, den)

    @property
    def out_waiting(self) -> int:
        return len(self._host_queue)

    @property
    def bytes_lost(self) -> int:
        """Host bytes that reached a board not listening (off, reset, UART off, a false start bit)."""
        return self._lost_while_stopped + self._rejected + self.core.rx_rejected

    def drop_unsent(self) -> None:
        """Forget host bytes that have not arrived yet (pyserial reset_output_buffer)."""
        self._host_queue.clear()
        self._line_free = (self.cycles * self._line_free[1], self._line_free[1])

    def line_idle_cycle(self) -> int:
        """Board cycle at which the last queued host byte has fully arrived."""
        free, den = self._line_free
        return max(self.cycles, -(-free // den))

    def _hand_over_host_bytes(self, until: int) -> None:
        """Host bytes whose stop bit completes by board cycle `until` reach the board: the running CPU's
        UART queue (checked against its bit time on arrival), or nothing when the CPU does not run."""
        queue = self._host_queue
        if not queue or queue[0][1] > until:
            return
        if self.state != RUNNING:
            while queue and queue[0][1] <= until:
                queue.popleft()
                self._lost_while_stopped += 1
            return
        if queue[-1][1] <= until:          # the usual case: the whole command is due
            due = list(queue)
            queue.clear()
        else:
            due = []
            popleft = queue.popleft
            while queue[0][1] <= until:
                due.append(popleft())
        self._handed_until = due[-1][1]
        self.core.rx_push_many(due, offset=self._base)

    def _take_back_host_bytes(self) -> None:
        """The run stopped before some handed-over bytes arrived: they are still on the line."""
        if self._handed_until <= self.cycles:
            return        # every byte handed over has arrived (arrivals never decrease): none to take back
        for value, arrival, bit in reversed(self.core.rx_take_back_after(self.cycles - self._base)):
            self._host_queue.appendleft((value, arrival + self._base, bit))
        self._handed_until = self.cycles

    def _collect_tx(self, limit: int | None = None) -> None:
        if self.state != RUNNING:
            return
        done = self.core.tx_pop_flat()     # [byte, completion cycle, bit time, byte, ...]
        if not done:
            return
        line_bit = self.line_bit_cycles
        base, values, cycles = self._base, self._rx_values, self._rx_cycles
        bits = done[2::3]
        if bits.count(line_bit) == len(bits) and (limit is None or base + done[-2] <= limit):
            values.extend(done[0::3])  # the usual case: every byte at the line's bit time, none after a cut
            cycles.extend([base + end for end in done[1::3]])
            return
        tolerance = self._line_tolerance
        for value, cycle, firmware_bit in zip(done[0::3], done[1::3], bits, strict=True):
            at = base + cycle
            if limit is not None and at > limit:
                continue      # completed after the power died: never reached the host
            if firmware_bit != line_bit and firmware_bit > 0 and abs(firmware_bit - line_bit) > tolerance:
                value = uart_resample(value, firmware_bit, line_bit)
                if value is None:
                    continue
            values.append(value)
            cycles.append(at)

    def received(self) -> bytes:
        """Bytes the firmware sent on TXD since the last call (consumed)."""
        return self.take_received(len(self._rx_values))

    def unread(self, items: list[tuple[int, int]]) -> None:
        """Put back bytes taken by received_with_cycles() that the caller did not use (oldest first)."""
        self._rx_values[:0] = bytes(value for value, _ in items)
        self._rx_cycles[:0] = [cycle for _, cycle in items]

    def take_received(self, size: int) -> bytes:
        """Up to `size` of the waiting bytes, oldest first (consumed)."""
        values = self._rx_values
        if size >= len(values):
            out = bytes(values)
            values.clear()
            self._rx_cycles.clear()
            return out
        out = bytes(values[:size])
        del values[:size]
        del self._rx_cycles[:size]
        return out

    def received_with_cycles(self) -> list[tuple[int, int]]:
        """Like received(), with the board cycle at which each byte's stop bit completed."""
        out = self.peek_received()
        self._rx_values.clear()
        self._rx_cycles.clear()
        return out

    @property
    def in_waiting(self) -> int:
        return len(self._rx_values)

    def peek_received(self) -> list[tuple[int, int]]:
        return list(zip(self._rx_values, self._rx_cycles, strict=True))

    # ----- devices -----
    @property
    def motors(self) -> tuple[int, int]:
        steps = self._motor_steps
        return steps[0], steps[1]

    @property
    def motor_faults(self) -> list[StepFault]:
        left, right = self.left, self.right
        counts = self._motor_fault_counts
        if not counts[0] and not counts[1] and not left.faults_collected and not right.faults_collected:
            return []     # the usual case, without collecting from each record
        return sorted(left.faults + right.faults, key=lambda f: f.cycle)

    # ----- running -----
    def advance_to_frame(self, target: int, rule: FrameRule | tuple[int, int, int, int], rest_cycles: int) -> int:
        """What advance_to(target, until_received=rule.overhead) and then, when those bytes start a frame of
        `rule` that is longer, advance_to(min(target, that cycle + rest_cycles), until_received=its length) do,
        in one run of the compiled loop (one exit instead of two); returns the frame's length when it went on
        to the rest, else 0. Only when no byte is waiting: else (and when the first run stops short of
        rule.overhead bytes for another reason) it is the first advance_to alone."""
        bit = self.line_bit_cycles
        plain = self._rx_values or not bit.is_integer()   # a fractional bit time: bytes are resampled on the way
        return self.advance_to(target, rule[0], None if plain else (rule, rest_cycles, int(bit)))

    def advance_to(self, target: int, until_received: int | None = None, frame=None) -> int:
        """Run until board cycle `target` (or, if given, until `until_received` bytes are waiting); `frame`:
        advance_to_frame's (rule, rest cycles, the line's bit time), for the first run. Returns the length of
        the frame when it went on to its rest (advance_to_frame), else 0.

        The CPU runs only while powered and out of reset; otherwise time just passes (host bytes that
        reach it then are lost). Raises EmulatorError on an undefined opcode.
        """
        core, received, queue, exits = self.core, self._rx_values, self._host_queue, self.loop_exits
        rest = 0
        while True:
            if until_received is not None and len(received) >= until_received:
                return rest
            now, cut = self.cycles, self._cut_at
            if cut is not None and now >= cut:
                self._power_dies(cut)
                continue
            if queue and queue[0][1] <= now:
                self._hand_over_host_bytes(now)
            if now >= target:
                return rest
            stop_at = target if cut is None or target < cut else cut
            if self.state != RUNNING:
                self.cycles = stop_at
                continue
            if queue and queue[0][1] <= stop_at:
                self._hand_over_host_bytes(stop_at)
            base = self._base
            wanted = TX_QUEUE_SIZE if until_received is None else until_received - len(received)
            armed = frame is not None and not received   # the rule holds for the first run only
            if armed:
                rule, rest_cycles, bit = frame
                core.arm_frame(*rule, rest_cycles, bit)   # overhead, start, length_at, length_max
            frame = None
            reason = core.run(RUN_CHUNK_INSTRUCTIONS, stop_at - base, wanted, base,
                              NO_LIMIT if cut is None else cut - base)
            exits.count += 1
            self.cycles = now = base + core.cycles
            if armed:
                total, rest_until = core.disarm_frame()
                if total:             # it went on past the frame's first bytes: the rest, with its own limit
                    rest = until_received = total
                    target = min(target, base + rest_until)
            if self._handed_until > now:     # some handed-over bytes had not arrived when the run stopped
                self._take_back_host_bytes()
            self._collect_tx(cut)
            if reason == STOP_ERROR:
                pc = int(core.error_pc)
                raise EmulatorError(
                    f"undefined opcode 0xA5 at PC 0x{pc:04X} (board cycle {self.cycles})")
            if reason == STOP_POWERDOWN:
                self._freeze(POWERED_DOWN)
            elif reason == STOP_DEVICE:
                for device in (self.left, self.right):
                    device.collect_faults()

    def run_for(self, seconds: float, until_received: int | None = None) -> None:
        self.advance_to(self.cycles + self.seconds_to_cycles(seconds), until_received=until_received)

    def close(self) -> None:
        """Leave the board for good: a running EEPROM write cycle completes, the EEPROM file is saved."""
        for device in self.devices:
            device.close()
