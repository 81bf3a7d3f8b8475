"""The mini-robot board: AT89C52 core + 24C256 EEPROM + two steppers + the UART line to the host.

Time: `board.cycles` counts machine cycles since the board was created and keeps counting across power
cycles, resets and power-off periods (the core's own counter restarts at each power-on). Every cycle
argument of the Board (advance_to, cut_power_at) and every device timestamp is in board cycles.

The host side of the UART is modelled here (docs/emulator.md, "The link"): bytes sent by the host are
paced at the line's baud rate, and each byte is checked against the firmware's UART bit time when its stop
bit completes; bytes the firmware sends are checked against the line's bit time when they complete.
"""

from __future__ import annotations

import math
import os
from collections import deque
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from emulator import core as core_module
from emulator import hexfile
from emulator.core import STOP_ERROR, STOP_PORT, STOP_POWERDOWN, STOP_TX
from emulator.cpustate import CLOCKS_PER_MACHINE_CYCLE
from emulator.devices.base import RELEASED, BoardDevice
from emulator.devices.eeprom24c256 import Eeprom24C256
from emulator.devices.stepper import StepFault, StepperDecoder
from emulator.pins import CLOCK_HZ, LEFT_MOTOR_SHIFT, RIGHT_MOTOR_SHIFT, XRAM_SIZE
from emulator.sfr import SCON, SCON_MODE_SHIFT, port_index

DEFAULT_BAUD = 57600
BITS_PER_FRAME = 10             # 8N1: start + 8 data + stop
DATA_BITS = 8
BAUD_TOLERANCE = 0.03           # beyond this relative bit-time mismatch, bytes are resampled (corrupted)
SCON_MODE_SHIFT_REGISTER = 0    # mode 0: RXD is a shift-register data pin, not an asynchronous receiver
N_PORTS = 4
RUN_CHUNK_INSTRUCTIONS = 1 << 20   # bound on one core.run call, so Python regains control regularly

# CPU states
RUNNING = "running"
POWERED_OFF = "off"
HELD_IN_RESET = "reset"
POWERED_DOWN = "power-down"


class EmulatorError(Exception):
    """The emulated board cannot go on (undefined opcode, bad image, bad request)."""


@dataclass(frozen=True)
class _HostByte:
    value: int
    arrival: int        # board cycle at which its stop bit completes
    bit_cycles: float   # the line's bit time when it was sent


def uart_resample(value: int, sender_bit: float, receiver_bit: float) -> int | None:
    """What a receiver with bit time `receiver_bit` reads from an 8N1 frame sent with `sender_bit`.

    The receiver samples the middle of each of its bit cells, counted from the falling edge of the start
    bit; after the sender's stop bit the line is idle (1). Returns None when the start-bit sample is 1
    (the receiver rejects a false start and the byte is lost).
    """
    frame = [0] + [(value >> i) & 1 for i in range(DATA_BITS)] + [1]

    def level(t: float) -> int:
        cell = int(t // sender_bit)
        return frame[cell] if cell < len(frame) else 1

    if level(0.5 * receiver_bit) != 0:
        return None
    out = 0
    for i in range(DATA_BITS):
        out |= level((i + 1.5) * receiver_bit) << i
    return out


def power_cycle_seed(board_seed: int, power_cycle: int) -> int:
    """A different but deterministic RAM seed for each power-on of the board."""
    state = np.random.SeedSequence([board_seed, power_cycle]).generate_state(1, dtype=np.uint32)
    return int(state[0])


def load_image(image: bytes | bytearray | str | os.PathLike) -> bytes:
    """Code bytes from raw bytes or an Intel HEX file (through emulator.hexfile)."""
    if isinstance(image, (bytes, bytearray)):
        return bytes(image)
    return hexfile.load_image(image)


class Board:
    def __init__(self, image, eeprom_path=None, xram_size: int = XRAM_SIZE, seed: int = 0,
                 clock_hz: int = CLOCK_HZ, baudrate: int = DEFAULT_BAUD):
        if not isinstance(seed, int) or seed < 0:
            raise EmulatorError(f"board seed must be a non-negative integer, got {seed!r}")
        self.clock_hz = clock_hz
        self.seed = seed
        self.core = core_module.Core(load_image(image), xram_size=xram_size, clock_hz=clock_hz)
        self.eeprom = Eeprom24C256(eeprom_path, clock_hz=clock_hz)
        self.left = StepperDecoder("left", shift=LEFT_MOTOR_SHIFT)
        self.right = StepperDecoder("right", shift=RIGHT_MOTOR_SHIFT)
        # The board's devices (emulator/devices/base.py): pins, power and reset reach them from here only.
        self.devices: tuple[BoardDevice, ...] = (self.left, self.right, self.eeprom)
        self._seen = [RELEASED] * len(self.devices)   # latch each device last saw
        self.power_cycles = 0
        self.state = POWERED_OFF
        self._base = 0          # board cycle at which core.cycles was 0 (valid while RUNNING)
        self._frozen = 0        # board time while the CPU does not run
        self._cut_at: int | None = None
        self._host_queue: deque[_HostByte] = deque()
        self._line_free = Fraction(0)
        self._received: deque[tuple[int, int]] = deque()
        self.bytes_lost = 0     # host bytes that reached a board not listening (off, reset, UART off)
        self.set_baudrate(baudrate)
        self.power_on()

    # ----- time -----
    @property
    def cycles(self) -> int:
        if self.state == RUNNING:
            return self._base + int(self.core.cycles)
        return self._frozen

    @property
    def time_s(self) -> float:
        return self.cycles * CLOCKS_PER_MACHINE_CYCLE / self.clock_hz

    def seconds_to_cycles(self, seconds: float) -> int:
        return math.ceil(seconds * self.clock_hz / CLOCKS_PER_MACHINE_CYCLE)

    def _freeze(self, state: str, at: int | None = None) -> None:
        self._frozen = self.cycles if at is None else at
        self.state = state

    def _unfreeze(self) -> None:
        self._base = self._frozen - int(self.core.cycles)
        self.state = RUNNING

    # ----- pins -----
    def _latch(self, port: int) -> int:
        return int(self.core.sfr[port_index(port)])

    def _arm_pins(self) -> None:
        """Watch the latch bits the devices watch; remember what each saw; apply their pin drives."""
        core = self.core
        core.watch_mask[:] = 0
        for i, device in enumerate(self.devices):
            core.watch_mask[device.port] |= device.watch_mask
            self._seen[i] = self._latch(device.port)
        self._apply_drives()

    def _apply_drives(self) -> None:
        pins = [RELEASED] * N_PORTS
        for device in self.devices:
            pins[device.port] &= device.drive()
        self.core.port_pins[:] = pins

    def _service_ports(self, cycle: int) -> None:
        """A watched latch bit was written: each device whose bits changed sees the new latch."""
        changed = False
        for i, device in enumerate(self.devices):
            latch = self._latch(device.port)
            if (latch ^ self._seen[i]) & device.watch_mask:
                device.on_pins(latch, cycle)
                changed = True
            self._seen[i] = latch
        if changed:
            self._apply_drives()

    # ----- power and reset -----
    def power_on(self) -> None:
        """Cold start: RAM random (seeded per power cycle), SFRs at reset values, EEPROM bus idle."""
        if self.state != POWERED_OFF:
            return
        self.power_cycles += 1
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
        self.baudrate = baudrate
        self._line_bit = Fraction(self.clock_hz, CLOCKS_PER_MACHINE_CYCLE * baudrate)

    @property
    def line_bit_cycles(self) -> float:
        return float(self._line_bit)

    def send(self, data: bytes) -> None:
        """Queue host bytes on RXD: byte k's stop bit completes one frame after byte k-1's (or after now)."""
        frame = self._line_bit * BITS_PER_FRAME
        for value in bytes(data):
            start = max(self._line_free, Fraction(self.cycles))
            arrival = start + frame
            self._line_free = arrival
            self._host_queue.append(_HostByte(value, math.ceil(arrival),
                                              float(self._line_bit)))

    @property
    def out_waiting(self) -> int:
        return len(self._host_queue)

    def drop_unsent(self) -> None:
        """Forget host bytes that have not arrived yet (pyserial reset_output_buffer)."""
        self._host_queue.clear()
        self._line_free = Fraction(self.cycles)

    def line_idle_cycle(self) -> int:
        """Board cycle at which the last queued host byte has fully arrived."""
        return max(self.cycles, math.ceil(self._line_free))

    def _deliver_host_byte(self, item: _HostByte) -> None:
        firmware_bit = 0.0
        if self.state == RUNNING and self._uart_mode() != SCON_MODE_SHIFT_REGISTER:
            firmware_bit = float(self.core.uart_bit_cycles())
        if firmware_bit <= 0:
            self.bytes_lost += 1
            return
        value: int | None = item.value
        if abs(firmware_bit - item.bit_cycles) > BAUD_TOLERANCE * item.bit_cycles:
            value = uart_resample(item.value, item.bit_cycles, firmware_bit)
        if value is None:
            self.bytes_lost += 1
            return
        self.core.rx_push(value, item.arrival - self._base)

    def _uart_mode(self) -> int:
        return int(self.core.sfr[SCON - 0x80]) >> SCON_MODE_SHIFT

    def _collect_tx(self, limit: int | None = None) -> None:
        if self.state != RUNNING:
            return
        line_bit = float(self._line_bit)
        firmware_bit = float(self.core.uart_bit_cycles())
        mismatch = firmware_bit > 0 and abs(firmware_bit - line_bit) > BAUD_TOLERANCE * line_bit
        for value, cycle in self.core.tx_pop():
            at = self._base + int(cycle)
            if limit is not None and at > limit:
                continue      # completed after the power died: never reached the host
            if mismatch:
                value = uart_resample(int(value), firmware_bit, line_bit)
                if value is None:
                    continue
            self._received.append((int(value), at))

    def received(self) -> bytes:
        """Bytes the firmware sent on TXD since the last call (consumed)."""
        out = bytes(v for v, _ in self._received)
        self._received.clear()
        return out

    def unread(self, items: list[tuple[int, int]]) -> None:
        """Put back bytes taken by received_with_cycles() that the caller did not use (oldest first)."""
        self._received.extendleft(reversed(items))

    def received_with_cycles(self) -> list[tuple[int, int]]:
        """Like received(), with the board cycle at which each byte's stop bit completed."""
        out = list(self._received)
        self._received.clear()
        return out

    @property
    def in_waiting(self) -> int:
        return len(self._received)

    def peek_received(self) -> list[tuple[int, int]]:
        return list(self._received)

    # ----- devices -----
    @property
    def motors(self) -> tuple[int, int]:
        return self.left.steps, self.right.steps

    @property
    def motor_faults(self) -> list[StepFault]:
        return sorted(self.left.faults + self.right.faults, key=lambda f: f.cycle)

    # ----- running -----
    def advance_to(self, target: int, until_received: int | None = None) -> None:
        """Run until board cycle `target` (or, if given, until `until_received` bytes are waiting).

        The CPU runs only while powered and out of reset; otherwise time just passes (host bytes that
        reach it then are lost). Raises EmulatorError on an undefined opcode.
        """
        core = self.core
        while True:
            now = self.cycles
            if until_received is not None and len(self._received) >= until_received:
                return
            if self._cut_at is not None and now >= self._cut_at:
                self._power_dies(self._cut_at)
                continue
            # host bytes whose stop bit has completed (pushed only now, so that the core never holds
            # a byte across a reset or power-off)
            while self._host_queue and self._host_queue[0].arrival <= now:
                self._deliver_host_byte(self._host_queue.popleft())
            if now >= target:
                return
            stop_at = target
            if self._host_queue:
                stop_at = min(stop_at, self._host_queue[0].arrival)
            if self._cut_at is not None:
                stop_at = min(stop_at, self._cut_at)
            if self.state != RUNNING:
                self._frozen = stop_at
                continue
            base = self._base
            until_core = stop_at - base
            cut_core = until_core if self._cut_at is None else self._cut_at - base
            reason = core.run(RUN_CHUNK_INSTRUCTIONS, until_core)
            # Pin changes do not move any of the limits above: service them in a tight loop (I2C
            # bit-banging stops here for every edge).
            while reason == STOP_PORT:
                at = core.cycles
                if at > cut_core:
                    break             # written after the power died: no device sees it
                self._service_ports(base + at)
                reason = core.run(RUN_CHUNK_INSTRUCTIONS, until_core)
            if reason == STOP_TX:
                self._collect_tx(limit=self._cut_at)
            elif reason == STOP_ERROR:
                pc = int(core.error_pc)
                raise EmulatorError(
                    f"undefined opcode 0xA5 at PC 0x{pc:04X} (board cycle {self.cycles})")
            elif reason == STOP_POWERDOWN:
                self._collect_tx(limit=self._cut_at)
                self._freeze(POWERED_DOWN)

    def run_for(self, seconds: float, until_received: int | None = None) -> None:
        self.advance_to(self.cycles + self.seconds_to_cycles(seconds), until_received=until_received)

    def close(self) -> None:
        """Leave the board for good: a running EEPROM write cycle completes, the EEPROM file is saved."""
        for device in self.devices:
            device.close()
