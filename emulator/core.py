"""AT89C52 CPU core: the Python face (`Core`) of the compiled run loop (emulator/cpu.py). It owns the state
the loop works on (numpy arrays and one structured record, emulator/cpustate.py), runs the loop and hands
the UART's bytes to and from the host side. API: docs/emulator.md, "Core API".
"""

from __future__ import annotations

import os
import sys

import numpy as np

from emulator import cgen, engines, native
from emulator import sfr as SFR
from emulator.cpu import (  # noqa: F401  (the run loop's STOP_* reasons: the core's API)
    IE_BYTE_WRITES_BLOCK,
    IE_WRITES_BLOCK,
    PARITY,
    STOP_CYCLE,
    STOP_DEVICE,
    STOP_ERROR,
    STOP_LIMIT,
    STOP_NAMES,
    STOP_PORT,
    STOP_POWERDOWN,
    STOP_TX,
    WATCH_DEVICES,
    WATCH_STOP,
    _run,
    predecode,
)
from emulator.cpustate import CPU_IDLE, CPU_PD, CPU_RUN, FIELD_INDEX, StateView
from emulator.devices.bus import Bus
from emulator.devices.wiring import new_bus
from emulator.jit import compiled
from emulator.pins import CLOCK_HZ
from emulator.timers import sync
from emulator.uart import NO_LIMIT, receive_bit_cycles

cgen.attach(compiled)            # the entries run as C where a compiler is (emulator/cgen.py)

CODE_SIZE = 8192                 # AT89C52 on-chip flash
CODE_SPACE = 0x10000             # 64 KB program address space; bytes beyond the image read 0xFF
DEFAULT_XRAM_SIZE = 0x8000


class ImageTooLarge(ValueError):
    """The code image does not fit the AT89C52's 8 KB of on-chip flash."""


_SAID_NO_NATIVE: list[str] = []     # the one line a process prints when the default engine cannot be native


def choose_engine(engine: str | None, code: np.ndarray, decoded: np.ndarray, image_size: int):
    """(engine name, the loaded native image or None). `engine` None: EMULATOR_ENGINE, else the fastest this
    machine has; a default that cannot be native says so in one line and runs the interpreter, a native engine
    asked for by name that cannot be built is an error (NativeBuildError)."""
    asked = engine is not None or bool(os.environ.get(engines.ENGINE_ENV))
    engine = engine if engine is not None else engines.default_engine()
    problem = engines.engine_problem(engine)
    if problem:
        raise ValueError(f"engine {engine!r}: {problem}")
    if engine == "interp":
        return engine, None
    try:
        return engine, native.load(code, decoded, image_size)
    except native.NativeBuildError as exc:
        if asked:
            raise
        if not _SAID_NO_NATIVE:
            _SAID_NO_NATIVE.append(str(exc))
            print(f"emulator: {exc}; running the interpreter", file=sys.stderr)
        return "interp", None


# entry cycles, flag lag, IE write blocks, UART baud divider restarted by the SBUF write (and SMOD ignored),
# interrupt sources taken in vector order whatever their priority, one instruction before the interrupt that
# ends idle (cpustate.py says each)
IRQ_TIMING = {"datasheet": (2, 2, IE_WRITES_BLOCK, 0, 0, 0), "ucsim": (1, 1, IE_BYTE_WRITES_BLOCK, 1, 1, 1)}
RX_QUEUE_SIZE = 4096
TX_QUEUE_SIZE = 64


def _field(name: str) -> property:
    """A read-only Core attribute: one field of the state record, as an int (read through a memoryview of
    the record: the board reads core.cycles after every run, and a memoryview read runs no numpy code)."""
    index = FIELD_INDEX[name]
    return property(lambda self: self.st.values[index])


_RX_HEAD, _RX_TAIL, _TX_COUNT = FIELD_INDEX["rx_head"], FIELD_INDEX["rx_tail"], FIELD_INDEX["tx_count"]
_INSTR = FIELD_INDEX["instr"]
_FRAME_TOTAL, _FRAME_UNTIL = FIELD_INDEX["frame_total"], FIELD_INDEX["frame_until"]
_FRAME_RULE = tuple(FIELD_INDEX[name] for name in
                    ("frame_overhead", "frame_start", "frame_length_at", "frame_length_max", "frame_gap", "frame_bit"))


class Core:
    """An AT89C52: see docs/emulator.md (Core API)."""

    def __init__(self, code: bytes, xram_size: int = DEFAULT_XRAM_SIZE, clock_hz: int = CLOCK_HZ,
                 irq_timing: str = "datasheet", bus: Bus | None = None, engine: str | None = None):
        code = bytes(code)
        if len(code) > CODE_SIZE:
            raise ImageTooLarge(f"code image is {len(code)} bytes; the AT89C52 has {CODE_SIZE} bytes of flash")
        if irq_timing not in IRQ_TIMING:
            raise ValueError(f"irq_timing must be one of {sorted(IRQ_TIMING)}")
        self.code = np.full(CODE_SPACE, 0xFF, dtype=np.uint8)
        self.code[:len(code)] = np.frombuffer(code, dtype=np.uint8)
        self.code.flags.writeable = False              # flash: the program cannot write it, nor can the host now
        self._decoded = predecode(self.code)           # the run loop's per-address words (kept in step by the above)
        self.engine, self.native = choose_engine(engine, self.code, self._decoded, len(code))
        self._native_address = self.native.address if self.native is not None else 0
        self.clock_hz = clock_hz
        self.irq_timing = irq_timing
        self.iram = np.zeros(256, dtype=np.uint8)
        self.sfr = np.zeros(128, dtype=np.uint8)
        self.xram = np.zeros(xram_size, dtype=np.uint8)
        self.port_pins = np.full(4, 0xFF, dtype=np.uint8)
        self._watch = np.zeros((2, 4), dtype=np.uint8)
        self.watch_mask = self._watch[WATCH_STOP]      # latch bits whose change stops run() (STOP_PORT)
        self.bus = bus if bus is not None else new_bus()   # the board's devices, run inside the loop
        self._watch[WATCH_DEVICES] = self.bus.watch_masks()
        # The CPU's scalar state: by name, by FIELD_INDEX in st.values (the host side's per-byte work after each
        # run reads and writes the record and the UART queues through memoryviews: plain ints, none of numpy's
        # per-call machinery), and st.array, what the compiled code reads and writes
        self.st = StateView()
        self._rxq = np.zeros((RX_QUEUE_SIZE, 2), dtype=np.int64)
        self._rxq_bit = np.zeros(RX_QUEUE_SIZE, dtype=np.float64)
        self._bind_rx_views()
        self._txq = np.zeros((TX_QUEUE_SIZE, 3), dtype=np.int64)
        self._txq_flat = memoryview(self._txq).cast("B").cast("q")
        self._bind_run_arrays()
        self.power_on(0)

    # --- scalar state -------------------------------------------------------------------------
    @property
    def pc(self) -> int:
        return self.st.pc

    @pc.setter
    def pc(self, value: int) -> None:
        self.st.pc = value & 0xFFFF

    cycles = _field("cycles")
    instructions = _field("instr")
    max_sp = _field("max_sp")
    error_pc = _field("error_pc")
    rx_lost = _field("rx_lost")
    rx_rejected = _field("rx_rejected")

    @property
    def idle(self) -> bool:
        return int(self.st.cpu_state) == CPU_IDLE

    @property
    def powered_down(self) -> bool:
        return int(self.st.cpu_state) == CPU_PD

    @property
    def idle_fast_forward(self) -> bool:
        """True (default): idle jumps to the next event; False: it steps one machine cycle at a time
        (the slow reference the fast-forward must agree with)."""
        return not self.st.idle_step

    @idle_fast_forward.setter
    def idle_fast_forward(self, value: bool) -> None:
        self.st.idle_step = 0 if value else 1

    # --- power and reset ----------------------------------------------------------------------
    def power_on(self, seed: int = 0) -> None:
        """Cold start: RAM filled with seeded pseudo-random bytes (as SRAM powers up), SFR reset values,
        cycle and instruction counters at zero."""
        rng = np.random.default_rng(seed)
        self.iram[:] = rng.integers(0, 256, size=self.iram.size, dtype=np.uint8)
        self.xram[:] = rng.integers(0, 256, size=self.xram.size, dtype=np.uint8)
        idle_step = self.st.idle_step
        self.st.clear()
        self.st.idle_step = idle_step
        (self.st.entry_cycles, self.st.flag_lag, self.st.ie_write_blocks,
         self.st.uart_restart, self.st.irq_in_order, self.st.idle_wake_first) = IRQ_TIMING[self.irq_timing]
        self._reset_sfrs()

    def clear_ram(self) -> None:
        """Zero internal and external RAM (for comparing with uCsim after `fill`)."""
        self.iram[:] = 0
        self.xram[:] = 0

    def reset(self) -> None:
        """RST pin: SFR reset values, PC = 0, RAM kept. Cycle counter keeps running."""
        self._reset_sfrs()

    def _reset_sfrs(self) -> None:
        self.sfr[:] = 0
        for address, value in SFR.RESET_VALUES.items():
            self.sfr[address - 0x80] = value
        st = self.st
        st.pc = 0
        st.cpu_state = CPU_RUN
        st.irq_active = 0
        st.irq_skip = 0
        st.tsync = st.cycles
        st.flag_hold = 0
        st.tx_busy = 0
        st.pins_p1 = 0xFF & int(self.port_pins[1])
        st.pins_p3 = 0xFF & int(self.port_pins[3])
        st.max_sp = max(int(st.max_sp), 0x07)

    # --- execution ----------------------------------------------------------------------------
    def run(self, max_instructions: int = NO_LIMIT, until_cycle: int = NO_LIMIT, tx_stop: int = 1,
            cycle_base: int = 0, device_until: int = NO_LIMIT) -> int:
        """Execute; returns one of STOP_* (docs/emulator.md). STOP_TX once `tx_stop` completed bytes
        wait in tx_pop(); devices stamp pin changes with cycle_base + cycles."""
        max_instr = self.st.values[_INSTR] + max_instructions if max_instructions < NO_LIMIT else NO_LIMIT
        return _run(*self._run_arrays, max_instr, until_cycle, tx_stop, cycle_base, device_until,
                    self._native_address)

    def _bind_run_arrays(self) -> None:
        """The arrays _run takes, in its order, gathered once (and again when the host-byte queue grows): the
        board calls run() at every read of the host."""
        bus = self.bus
        self._run_arrays = (self.code, self._decoded, self.iram, self.sfr, self.xram, self.port_pins, self._watch,
                            self.st.array, self._rxq, self._rxq_bit, self._txq,
                            bus.steppers, bus.eeproms, bus.eeprom_memory)

    # --- UART host side -----------------------------------------------------------------------
    def rx_push(self, byte: int, arrival_cycle: int, line_bit_cycles: float = 0.0) -> None:
        """Queue a byte from the host whose stop bit completes at arrival_cycle (non-decreasing).
        With the line's bit time, the byte is checked against the UART's receive bit time on arrival
        (resampled beyond 3 %, counted in rx_rejected when no receiver could take it)."""
        self.rx_push_many(((byte, arrival_cycle, line_bit_cycles),))

    def rx_push_many(self, items, offset: int = 0) -> None:
        """rx_push of every (byte, arrival cycle + offset, line bit time) of `items`, in one go (the board
        hands over all the host bytes due before a run at once)."""
        n = len(items)
        if n == 0:
            return
        values = self.st.values
        head, tail = values[_RX_HEAD], values[_RX_TAIL]
        if tail + n > self._rxq.shape[0]:
            live, live_bit = self._rxq[head:tail].copy(), self._rxq_bit[head:tail].copy()
            size = self._rxq.shape[0]
            while size < tail - head + n:
                size *= 2
            if size > self._rxq.shape[0]:
                self._rxq = np.zeros((size, 2), dtype=np.int64)
                self._rxq_bit = np.zeros(size, dtype=np.float64)
                self._bind_rx_views()
                self._bind_run_arrays()
            self._rxq[: tail - head] = live
            self._rxq_bit[: tail - head] = live_bit
            values[_RX_HEAD], values[_RX_TAIL] = 0, tail - head
            head, tail = 0, tail - head
        # element by element through memoryviews: for the handful of bytes of a command frame, cheaper than
        # numpy's per-call overhead
        queue, queue_bit = self._rxq_flat, self._rxq_bit_flat
        previous = queue[2 * tail - 1] if tail > head else -1 << 62
        i = tail
        for value, arrival, bit in items:
            arrival -= offset
            if arrival < previous:
                raise ValueError("rx_push arrival cycles must not decrease")
            previous = arrival
            queue[2 * i] = value & 0xFF
            queue[2 * i + 1] = arrival
            queue_bit[i] = float(bit)
            i += 1
        values[_RX_TAIL] = i

    def _bind_rx_views(self) -> None:
        """Flat memoryviews of the host-byte queue (rows of (byte, arrival cycle)) and its bit times."""
        self._rxq_flat = memoryview(self._rxq).cast("B").cast("q")
        self._rxq_bit_flat = memoryview(self._rxq_bit).cast("B").cast("d")

    def rx_take_back_after(self, cycle: int) -> list[tuple[int, int, float]]:
        """Unqueue the host bytes that arrive after `cycle`: [(byte, arrival cycle, line bit time)]."""
        head, tail = self.st.values[_RX_HEAD], self.st.values[_RX_TAIL]
        if head == tail or self._rxq_flat[2 * tail - 1] <= cycle:
            return []
        first = head + int(np.searchsorted(self._rxq[head:tail, 1], cycle, side="right"))
        out = [(int(self._rxq[i, 0]), int(self._rxq[i, 1]), float(self._rxq_bit[i])) for i in range(first, tail)]
        self.st.rx_tail = first
        return out

    def tx_pop(self) -> list[tuple[int, int]]:
        """Bytes completed on TXD since the last call, as (byte, completion cycle)."""
        return [(byte, cycle) for byte, cycle, _ in self.tx_pop_with_bit_cycles()]

    def tx_pop_with_bit_cycles(self) -> list[list[int]]:
        """Like tx_pop, with the UART's bit time (uart_bit_cycles) when each byte completed: [byte, completion
        cycle, bit time] rows (lists: the board unpacks them at once)."""
        fields = self.st.values
        n = fields[_TX_COUNT]
        if n == 0:
            return []
        fields[_TX_COUNT] = 0
        return self._txq[:n].tolist()

    def arm_frame(self, overhead: int, start: int, length_at: int, length_max: int, gap: int, bit: int) -> None:
        """A frame rule for the next run() calls (until disarm_frame): once the first tx_stop bytes of the tx
        queue (from empty) start a frame, `start` then a payload length at `length_at` of at most `length_max`,
        that is longer than them (`overhead` + length bytes), the run goes on to its last byte, or to at most
        `gap` cycles after those first bytes, while every byte is sent at bit time `bit` (docs/emulator.md,
        "The link")."""
        if overhead <= 0 or not 0 <= length_at < overhead or gap < 0:
            raise ValueError(f"arm_frame({overhead}, {start}, {length_at}, {length_max}, {gap}): not a frame rule")
        fields = self.st.values
        for index, value in zip(_FRAME_RULE, (overhead, start, length_at, length_max, gap, bit), strict=True):
            fields[index] = value
        fields[_FRAME_TOTAL] = 0

    def disarm_frame(self) -> tuple[int, int]:
        """Remove the frame rule; returns (the frame's length, 0 if no run went on past its first bytes; the
        cycle limit for the rest of it)."""
        fields = self.st.values
        fields[_FRAME_RULE[0]] = 0
        total, fields[_FRAME_TOTAL] = fields[_FRAME_TOTAL], 0
        return total, fields[_FRAME_UNTIL]

    def tx_pop_flat(self) -> list[int]:
        """tx_pop_with_bit_cycles as one flat list, [byte, completion cycle, bit time, byte, ...]: the board
        takes its columns by slicing (no list per byte)."""
        fields = self.st.values
        n = fields[_TX_COUNT]
        if n == 0:
            return []
        fields[_TX_COUNT] = 0
        return self._txq_flat[:3 * n].tolist()

    def uart_bit_cycles(self) -> int:
        """Receive bit time in machine cycles (timer 1 with SMOD, or timer 2 with RCLK); 0 if off."""
        return int(receive_bit_cycles(self.sfr))

    # --- helpers for tools and tests ----------------------------------------------------------
    def sync(self) -> None:
        """Bring the lazily updated timer registers up to the current cycle."""
        sync(self.sfr, self.st.array[0], self.st.cycles)

    def read_sfr(self, address: int) -> int:
        """An SFR as the program would read it (timers synchronised, P = parity of ACC)."""
        self.sync()
        v = int(self.sfr[address - 0x80])
        if address == SFR.PSW:
            v = (v & 0xFE) | int(PARITY[self.sfr[SFR.ACC - 0x80]])
        return v
