"""The CPU's scalar state as one numpy structured record (named fields that numba compiles to offsets).

`new_state()` gives a one-element array; the compiled code takes `st = state[0]` (a record that writes
through to the array). Python code reaches the record one way, a `StateView`: the fields by name (`view.pc`),
by FIELD_INDEX in `view.values` (a memoryview: plain ints, for the per-byte host-side work) and the array
itself in `view.array` (what the compiled functions take).
"""

from __future__ import annotations

import numpy as np

CPU_RUN, CPU_IDLE, CPU_PD = range(3)

FIELDS = (
    ("pc", "program counter"),
    ("cycles", "machine cycles since power-on"),
    ("instr", "instructions since power-on"),
    ("error_pc", "PC of the undefined opcode (STOP_ERROR)"),
    ("max_sp", "deepest SP since power-on"),
    ("cpu_state", "CPU_RUN / CPU_IDLE / CPU_PD"),
    ("irq_active", "bit 0: low-priority service in progress, bit 1: high-priority"),
    ("irq_skip", "no interrupt is taken before this instruction count (RETI, IE/IP write, entry)"),
    ("tsync", "cycle up to which the timer registers are exact"),
    ("flag_hold", "datasheet profile: interrupts not taken before this cycle (fresh flag)"),
    ("tx_busy", "a byte is being shifted out on TXD"),
    ("tx_done", "the cycle at which the byte on TXD raises TI"),
    ("tx_source", "baud clock of the byte on TXD (modes 1, 3): 1 timer 1, 2 timer 2; 0 fixed (modes 0, 2)"),
    ("tx_overflows", "the baud source's overflow count (t1_overflows / t2_overflows) that raises its TI"),
    ("t1_overflows", "timer 1 overflows since power-on (the UART's free-running baud divider counts them)"),
    ("t2_overflows", "timer 2 overflows as baud generator since power-on"),
    ("uart_restart", "1 (uCsim): the baud divider restarts at the SBUF write and ignores SMOD"),
    ("tx_byte", "the byte on TXD"),
    ("tx_count", "entries in the tx queue"),
    ("tx_stop_bit", "baud-source overflows from TI to the end of the frame (0: TI at the frame's end, uCsim)"),
    ("line_busy", "a byte whose TI is set is still finishing its stop bit on TXD"),
    ("line_byte", "that byte"),
    ("line_source", "its baud source (as tx_source)"),
    ("line_overflows", "the baud source's overflow count that ends its stop bit"),
    ("line_done", "the cycle that ends its stop bit: the host has the byte"),
    ("rx_head", "next host byte of the rx queue"),
    ("rx_tail", "end of the rx queue"),
    ("pins_p1", "P1 pin levels (latch & port_pins) as last seen by the peripherals"),
    ("pins_p3", "P3 pin levels as last seen by the peripherals"),
    ("entry_cycles", "machine cycles of the interrupt vectoring (2 datasheet, 1 uCsim)"),
    ("flag_lag", "cycles from a flag being raised to the poll that can see it (2 datasheet, 1 uCsim)"),
    ("ie_write_blocks", "the writes that delay interrupts by one instruction: cpu.IE_WRITES_BLOCK (every IE/IP write,"
                        " datasheet), cpu.IE_BYTE_WRITES_BLOCK (a byte instruction's IE write, uCsim)"),
    ("irq_in_order", "1: the first pending source in vector order above the level in service is taken, whatever"
                     " its priority (uCsim's do_interrupt); 0: a high-priority source first (datasheet)"),
    ("idle_wake_first", "1: the interrupt that ends idle is taken after one instruction (uCsim's do_interrupt wakes"
                        " the CPU and sets was_reti); 0: at once (datasheet)"),
    ("until", "run(): cycle limit"),
    ("max_instr", "run(): instruction limit (the instruction count at which it stops)"),
    ("irq_check", "1: the interrupt system must be polled before the next instruction"),
    ("fast_until", "the run loop executes without its checks while cycles < fast_until (0: check first)"),
    ("horizon", "next cycle at which the run loop must look at the peripherals"),
    ("rx_lost", "host bytes that arrived with REN=0 or RI still set"),
    ("rx_rejected", "checked host bytes lost before SBUF: no asynchronous receiver, or a false start bit"),
    ("idle_step", "1: idle advances one machine cycle per loop turn (reference for the fast-forward)"),
    # run() with a frame rule (Core.arm_frame): reading a length-prefixed frame in one run
    ("frame_overhead", "bytes of a frame besides its payload (0: no frame rule armed)"),
    ("frame_start", "the byte a frame starts with"),
    ("frame_length_at", "index in the frame of its payload length byte"),
    ("frame_length_max", "the largest valid payload length"),
    ("frame_gap", "cycles the rest of a frame may take after its first tx_stop bytes"),
    ("frame_bit", "the line's bit time: a byte sent at another (the host may read it otherwise) ends the rule"),
    ("frame_total", "the frame's length once its first tx_stop bytes are valid (0: not known, or no rule)"),
    ("frame_until", "with frame_total: the cycle limit of the rest of the frame (frame_gap after those bytes)"),
)
STATE_DTYPE = np.dtype([(name, np.int64) for name, _ in FIELDS])
FIELD_INDEX = {name: i for i, (name, _) in enumerate(FIELDS)}


def new_state() -> np.ndarray:
    return np.zeros(1, dtype=STATE_DTYPE)


class StateView:
    """The record for Python code: its fields by name (`view.cycles`), as ints: cheaper than a numpy record.

    One property per field (made below from FIELDS): the host side reads and writes a few fields per byte it
    hands the UART, so the lookup is a plain attribute, not a __getattr__ fallback and a dict."""

    __slots__ = ("array", "values")

    def __init__(self, state: np.ndarray | None = None):
        self.array = new_state() if state is None else state
        self.values = memoryview(self.array.view(np.int64)).cast("B").cast("q")

    def clear(self) -> None:
        """Every field 0."""
        self.array[:] = 0


def _field_property(index: int, doc: str) -> property:
    def get(view: StateView) -> int:
        return view.values[index]

    def put(view: StateView, value: int) -> None:
        view.values[index] = value

    return property(get, put, doc=doc)


for _name, _doc in FIELDS:
    setattr(StateView, _name, _field_property(FIELD_INDEX[_name], _doc))
del _name, _doc


CLOCKS_PER_MACHINE_CYCLE = 12   # oscillator clocks per machine cycle (the 8051 core)
