"""AT89C52 CPU core, the compiled part: the run loop `_run` and the functions it calls (the Python face that
owns the state arrays is emulator/core.py's `Core`).

Timing model (cycles from emulator/opcodes.py, lazy timers in emulator/timers.py, the event horizon, SFR
accesses one cycle into the instruction, the "datasheet" and "ucsim" interrupt profiles of
emulator/interrupts.py): docs/emulator.md, "Core internals". The hot loop pays one compare per instruction.
"""

from __future__ import annotations

import numpy as np

from emulator import sfr as SFR
from emulator.cpustate import CPU_IDLE, CPU_PD, CPU_RUN
from emulator.devices.wiring import bus_pins
from emulator.interrupts import (
    enter_interrupt,
    pick_interrupt,
    push_return_address,
    raise_hold,
    wake_from_idle,
)
from emulator.jit import compiled
from emulator.opcodes import (
    CYCLES,
    FREQUENT_HANDLERS,
    HANDLER,
    LENGTHS,
    TABLE,
    H,
    instruction,
    operand_offsets,
)
from emulator.timers import sync, t2_baud, timer01_step, timer2_step, timer_horizon, timer_runs
from emulator.uart import (
    NO_LIMIT,
    baud_source_changed,
    start_tx,
    tx_finish,
    tx_queue,
    uart_events,
    uart_horizon,
)

UNMAPPED_READ = 0xFF             # what a MOVX read outside xram returns (floating bus, pulled up)

# run() results (docs/emulator.md); STOP_DEVICE: a device's record is full (stepper fault log), the host
# must collect it
STOP_LIMIT, STOP_CYCLE, STOP_PORT, STOP_TX, STOP_ERROR, STOP_POWERDOWN, STOP_DEVICE = range(7)
STOP_NAMES = dict(enumerate(("limit", "cycle", "port", "tx", "error", "powerdown", "device")))

# SFR kinds: what an access must do besides touching sfr[]
K_PLAIN, K_PORT, K_PSW, K_TIMER, K_SCON, K_SBUF, K_IEIP, K_PCON = range(8)
_KIND_OF = {SFR.PSW: K_PSW, SFR.SCON: K_SCON, SFR.SBUF: K_SBUF, SFR.IE: K_IEIP, SFR.IP: K_IEIP, SFR.PCON: K_PCON}
_KIND_OF.update({a: K_PORT for a in SFR.PORT_ADDRESSES})
_KIND_OF.update({a: K_TIMER for a in SFR.TIMER_ADDRESSES})
SFR_KIND = np.zeros(128, dtype=np.uint8)
for _a, _k in _KIND_OF.items():
    SFR_KIND[_a - 0x80] = _k

PARITY = np.array([bin(i).count("1") & 1 for i in range(256)], dtype=np.uint8)

# Write flags, one bit each (a value names one thing): what a special SFR write did (W_RELOAD .. W_DEVICE,
# the results of _sfr_write_special and _port_latch_write) and what a handler's write left due (W_DUE,
# W_DUE_PORT: _sfr_write's result, with the SFR's address and value in the bits from W_ADDRESS_SHIFT)
W_RELOAD = 1      # the horizon / interrupt state must be re-read
W_PORT_STOP = 2   # a watched port latch bit changed
W_SLEEP = 4       # PCON.IDL or PCON.PD set
W_DEVICE = 8      # a latch bit a board device watches changed
W_DUE = 16        # a special SFR write for the loop's bottom
W_DUE_PORT = 32   # ... and it is a port latch's (the bus devices may see it: _port_write_due)
W_BY_BIT = 64     # ... and a bit instruction made it (SETB/CLR/CPL bit, MOV bit,C, JBC): ie_write_blocks
W_ADDRESS_SHIFT, W_VALUE_SHIFT = 8, 16
assert W_DUE_PORT < 1 << W_ADDRESS_SHIFT
WATCH_STOP, WATCH_DEVICES = 0, 1   # rows of the watch array: latch bits that stop run() / reach the bus
IRQ_SKIP_AFTER_THIS = -1   # st.irq_skip marker set by an IE/IP write inside an instruction
# st.ie_write_blocks: which writes delay the interrupts by one instruction (the poll after the writing
# instruction is skipped); 0: none
IE_WRITES_BLOCK = 1        # every write to IE or IP (datasheet)
IE_BYTE_WRITES_BLOCK = 2   # a byte instruction's write to IE (uCsim: its IE write hook, cl_interrupt::write,
#                            sets was_reti, so do_interrupt skips one poll; a bit instruction sets the cell's
#                            bit without the hook, and IP has none)

# The run loop's one table lookup per instruction: each opcode's handler number, length and machine cycles
# (emulator/opcodes.py) packed into one word, and each code address's word predecoded from it with the
# opcode and both operand bytes that follow (`predecode`): one load per instruction, and the next PC depends
# on that load alone, not on a chain of the opcode fetch, the table load and the operand fetches.
DISPATCH_LENGTH_SHIFT, DISPATCH_CYCLES_SHIFT = 8, 16
DECODED_OPCODE_SHIFT, DECODED_B1_SHIFT, DECODED_B2_SHIFT = 24, 32, 40
assert HANDLER.max() < 1 << DISPATCH_LENGTH_SHIFT and LENGTHS.max() < 1 << (DISPATCH_CYCLES_SHIFT - DISPATCH_LENGTH_SHIFT)
assert CYCLES.max() < 1 << (DECODED_OPCODE_SHIFT - DISPATCH_CYCLES_SHIFT)
DISPATCH = HANDLER | (LENGTHS << DISPATCH_LENGTH_SHIFT) | (CYCLES << DISPATCH_CYCLES_SHIFT)
assert FREQUENT_HANDLERS <= 64 and HANDLER.max() - FREQUENT_HANDLERS < 64   # one jump table each (the run loop)


def bit_byte_address(bit):
    """Byte address holding bit address `bit`: 0x20-0x2F below 0x80, the bit-addressable SFR above."""
    return 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8


BIT_BYTE = np.array([bit_byte_address(bit) for bit in range(256)], dtype=np.int64)


def direct_read(ins) -> tuple[int, bool] | None:
    """The operand an instruction reads as a direct address: (its byte offset from the opcode, True if it
    is a bit address), or None. Every dir, bit and /bit operand is read (read-modify-write instructions
    read their destination, a port its latch), except the destination MOV dir,x and POP dir only write."""
    offsets = operand_offsets(ins)
    for k, kind in enumerate(ins.operands):
        if kind == "dir" and k == 0 and ins.mnemonic in ("MOV", "POP"):
            continue
        if kind in ("dir", "bit", "/bit"):
            return offsets[k], kind != "dir"
    return None


# Per opcode: the byte offset of the direct address it reads (0: none) and whether that is a bit address
_READS = [direct_read(ins) if ins is not None else None for ins in TABLE]
READ_OFFSET = np.array([r[0] if r else 0 for r in _READS], dtype=np.int64)
READ_BIT = np.array([bool(r and r[1]) for r in _READS])
# The two-cycle instructions that read their direct operand in their second cycle, after the first has
# passed (uCsim's bodies call tick(1) before the read: s51.src/jmp.cc JB, JNB, CJNE A,dir and DJNZ dir). Every
# other read, JBC's and ORL/ANL C,bit's included (they read before the tick), is done in the first cycle.
SECOND_CYCLE_READS = ("JB", "JNB", "CJNE", "DJNZ")
READ_LATE = np.array([r is not None and ins.mnemonic in SECOND_CYCLE_READS for r, ins in zip(_READS, TABLE, strict=True)])

# A read of a timer SFR or of SCON has a side effect (the lazy timers brought up to date, a TI due by the
# end of the instruction raised: _read_side_effects). Which instruction words read one is known from the
# code, so the predecoded word says so (bits from DECODED_READ_SHIFT) and the run loop does it out of line
# before the instruction, on the PC and counters in the state record: the handlers' SFR reads then call
# nothing, and no value of the loop is kept across a call inside an instruction.
DECODED_READ_SHIFT = 48
READ_SYNC, READ_SCON, READ_SCON_LATE = 1, 2, 4   # READ_SCON_LATE: SCON read in the second cycle (READ_LATE)
READ_T0 = 8       # a read of TL0 or TH0: the timers brought up to it only while timer 0 counts (_timer0_counts)


def predecode(code: np.ndarray) -> np.ndarray:
    """The run loop's word for each address of the 64 KB code space: DISPATCH[opcode] | opcode << 24 |
    first operand byte << 32 | second << 40 (the bytes that follow, wrapping at 0xFFFF as the PC does) |
    READ_SYNC (READ_T0 for TL0, TH0) / READ_SCON (READ_SCON_LATE) << 48 when the instruction reads a timer
    SFR / SCON."""
    c = code.astype(np.int64)
    b1, b2 = np.roll(c, -1), np.roll(c, -2)
    offset = READ_OFFSET[code]
    byte = np.where(offset == 1, b1, b2)
    address = np.where(READ_BIT[code], BIT_BYTE[byte], byte)
    kind = np.where((offset > 0) & (address >= 0x80), SFR_KIND[address & 0x7F], K_PLAIN)
    scon = np.where(READ_LATE[code], READ_SCON_LATE, READ_SCON)
    timer0 = (address == SFR.TL0) | (address == SFR.TH0)
    reads = np.where(kind == K_TIMER, np.where(timer0, READ_T0, READ_SYNC), 0) | np.where(kind == K_SCON, scon, 0)
    return (DISPATCH[code] | (c << DECODED_OPCODE_SHIFT) | (b1 << DECODED_B1_SHIFT) | (b2 << DECODED_B2_SHIFT)
            | (reads.astype(np.int64) << DECODED_READ_SHIFT))


# MOV dir,dir: where its two direct addresses are (the table's source-first encoding, declared once)
MOV_DIR_DIR_DEST, MOV_DIR_DIR_SOURCE = operand_offsets(instruction("MOV", "dir", "dir"))


# ----- Pins, horizon, events -----

@compiled(inline="always")
def _external_flag(tcon, it, ie, pin, fall3, new3):
    """IEx after a P3 pin change: set on a falling edge (ITx = 1), else it follows the pin's low level."""
    if tcon & it:
        return tcon | ie if fall3 & pin else tcon
    return tcon & ~ie & 0xFF if new3 & pin else tcon | ie


@compiled
def pins_changed(sfr, st, pins, t):
    """Re-evaluate P1/P3 pin levels (latch & external level) at cycle t: INT0/INT1 flags, counter
    inputs, T2EX. Timers are synchronised first with the old levels."""
    new3 = np.int64(sfr[SFR.I_P3] & pins[3])
    new1 = np.int64(sfr[SFR.I_P1] & pins[1])
    old3 = st.pins_p3
    old1 = st.pins_p1
    if new3 == old3 and new1 == old1:
        return
    sync(sfr, st, t)
    fall3 = old3 & ~new3
    fall1 = old1 & ~new1
    st.pins_p3 = new3
    st.pins_p1 = new1
    tcon = _external_flag(sfr[SFR.I_TCON], SFR.TCON_IT0, SFR.TCON_IE0, SFR.P3_INT0, fall3, new3)
    sfr[SFR.I_TCON] = _external_flag(tcon, SFR.TCON_IT1, SFR.TCON_IE1, SFR.P3_INT1, fall3, new3)
    tmod = sfr[SFR.I_TMOD]
    if (fall3 & SFR.P3_T0) and (tmod & 0x04) and timer_runs(sfr, st, 0):
        timer01_step(sfr, st, 0, 1, t)
    if (fall3 & SFR.P3_T1) and (tmod & 0x40) and timer_runs(sfr, st, 1):
        timer01_step(sfr, st, 1, 1, t)
    t2con = sfr[SFR.I_T2CON]
    if (fall1 & SFR.P1_T2) and (t2con & SFR.T2_TR2) and (t2con & SFR.T2_CT2):
        timer2_step(sfr, st, 1, t, 1)
    if (fall1 & SFR.P1_T2EX) and (t2con & SFR.T2_EXEN2):
        sfr[SFR.I_T2CON] |= SFR.T2_EXF2
        if t2con & SFR.T2_CPRL2:
            sfr[SFR.I_RCAP2L] = sfr[SFR.I_TL2]
            sfr[SFR.I_RCAP2H] = sfr[SFR.I_TH2]
        elif not t2_baud(t2con):
            sfr[SFR.I_TL2] = sfr[SFR.I_RCAP2L]
            sfr[SFR.I_TH2] = sfr[SFR.I_RCAP2H]
    baud_source_changed(sfr, st)   # a gate (INT1) or counter input of the baud timer may have changed


@compiled
def _horizon(sfr, st, rxq, now):
    """Next cycle at which something can happen that the run loop must act on (the UART's cycles are
    re-predicted where the baud source can change: baud_source_changed)."""
    h = uart_horizon(st, rxq, st.until)
    if st.flag_hold > now and st.flag_hold < h:
        h = st.flag_hold
    st.horizon = timer_horizon(sfr, st, h)
    return st.horizon


@compiled
def _events(sfr, st, rxq, rxq_bit, txq, now, tx_stop):
    """Process what is due at cycle `now`. Returns STOP_TX once `tx_stop` bytes (or a full queue) are
    waiting for the host, else -1."""
    sync(sfr, st, now)
    completed = uart_events(sfr, st, rxq, rxq_bit, txq, now)
    _horizon(sfr, st, rxq, now)
    if completed and (st.tx_count >= tx_stop or st.tx_count >= txq.shape[0]):
        if st.frame_overhead and st.tx_count < txq.shape[0] and _frame_goes_on(sfr, st, rxq, txq, now):
            return -1
        return STOP_TX
    return -1


@compiled
def _frame_goes_on(sfr, st, rxq, txq, now):
    """With a frame rule armed (Core.arm_frame), at or past the run's first tx_stop bytes: whether the run goes
    on to the end of the frame. When those bytes start a valid frame (its start byte, a payload length within
    the limit) that is not complete yet, the stop count becomes the frame's length and the cycle limit at most
    frame_gap cycles from now; otherwise, and at a byte sent at another bit time than the line's (the host
    may read it otherwise, or not at all), the run stops here, as without the rule."""
    n = st.tx_count
    if st.frame_total == 0:
        if n <= st.frame_length_at:
            return False         # (a tx_stop that ends before the length byte)
        for i in range(n):
            if txq[i, 2] != st.frame_bit:
                return False
        length = txq[st.frame_length_at, 0]
        if txq[0, 0] != st.frame_start or length > st.frame_length_max:
            return False
        total = st.frame_overhead + length
        if n >= total:
            return False
        st.frame_total = total
        st.frame_until = now + st.frame_gap
        if st.frame_until < st.until:
            st.until = st.frame_until
            _horizon(sfr, st, rxq, now)
        return True
    return n < st.frame_total and txq[n - 1, 2] == st.frame_bit


# ----- SFR access -----

@compiled(inline="always")
def _sfr_read(sfr, pins, a, latch):
    """Read SFR a (0x80-0xFF): ports give their pins, or their latch for read-modify-write (`latch`)."""
    i = a - 0x80
    kind = SFR_KIND[i]
    if kind == K_PLAIN:
        return np.int64(sfr[i])
    if kind == K_PORT and not latch:
        return np.int64(sfr[i] & pins[i >> 4])
    if kind == K_PSW:
        return np.int64((sfr[i] & 0xFE) | PARITY[sfr[SFR.I_ACC]])
    return np.int64(sfr[i])   # a timer SFR or SCON: its side effect came before the instruction (READ_SYNC)


@compiled(inline="always")
def _sfr_write(sfr, a, v):
    """Write SFR a (0x80-0xFF) if it is a plain byte (0 returned); any other SFR's write is left to the run
    loop's bottom (`_sfr_write_due`, or `_port_write_due` for a port latch: W_DUE_PORT), returned as W_DUE
    with its address and value: the out-of-line SFR write calls then sit at one place, where the loop's PC
    and counters are in the state record, not at every handler that may write an SFR (no instruction writes
    an SFR and then reads state that write changes)."""
    i = a - 0x80
    kind = SFR_KIND[i]
    if kind == K_PLAIN or kind == K_PSW:
        sfr[i] = v
        return 0
    due = W_DUE | W_DUE_PORT if kind == K_PORT else W_DUE
    return due | (np.int64(a) << W_ADDRESS_SHIFT) | (np.int64(v) << W_VALUE_SHIFT)


@compiled(inline="always")
def _timer0_counts(sfr, st):
    """Whether timer 0's registers change as the timers are brought up to a cycle: TL0 counting machine
    cycles, or TH0 as the 8-bit timer of mode 3. While they do not (stopped, gated off, a counter of T0's
    pin edges, which come with their own sync: pins_changed), reading or writing TL0 and TH0 needs no sync
    (the registers are exact at any cycle, the other timers' counts come from st.tsync whenever they are
    brought up) and a write moves no horizon (timer_horizon's timer 0 term is absent before and after it;
    neither is a baud source)."""
    tmod = sfr[SFR.I_TMOD]
    if (tmod & 3) == 3:
        return True
    if tmod & 0x04:
        return False
    return timer_runs(sfr, st, 0)


@compiled
def _read_side_effects(sfr, st, reads):
    """Before an instruction that reads a timer SFR or SCON (READ_SYNC, READ_SCON, READ_SCON_LATE in
    `reads`) at cycle t = st.cycles + 1: the timers brought up to t; a TI that comes by t is seen, or by t + 1
    when the read is in the instruction's second cycle (uCsim's JNB TI loops exit one turn earlier than a
    read at cycle t would, its JBC TI loops do not: tests/emulator/test_cpu_ucsim.py)."""
    t = st.cycles + 1
    if reads & READ_SYNC or (reads & READ_T0 and _timer0_counts(sfr, st)):
        sync(sfr, st, t)
    if reads & (READ_SCON | READ_SCON_LATE) and st.tx_busy and not st.line_busy:
        seen_by = t + 1 if reads & READ_SCON_LATE else t
        if st.tx_done <= seen_by:
            tx_finish(sfr, st, seen_by)


@compiled(inline="always")
def _watched_changes(watch, port, changed):
    """W_PORT_STOP, W_DEVICE for the latch bits `changed` of a port: those that stop run(), those a board
    device watches."""
    r = 0
    if changed & watch[WATCH_STOP, port]:
        r = W_PORT_STOP
    if changed & watch[WATCH_DEVICES, port]:
        r |= W_DEVICE
    return r


@compiled(inline="always")
def _port_latch_write(sfr, st, pins, watch, a, v, t):
    """A port latch write (K_PORT) at cycle t: W_PORT_STOP, W_DEVICE for watched bits that changed."""
    i = a - 0x80
    port = i >> 4
    old = sfr[i]
    sfr[i] = v
    r = _watched_changes(watch, port, old ^ v)
    if port == 1 or port == 3:
        pins_changed(sfr, st, pins, t)
        r |= W_RELOAD
    return r


@compiled(inline="always")
def _sfr_write_special(sfr, st, rxq, a, v, t, by_bit):
    """The write of any other special SFR (timers, SCON, SBUF, IE/IP, PCON) at cycle t (by_bit: made by a bit
    instruction)."""
    i = a - 0x80
    kind = SFR_KIND[i]
    if (i == SFR.I_TL0 or i == SFR.I_TH0) and not _timer0_counts(sfr, st):
        sfr[i] = v            # timer 0's count while it does not count: nothing else depends on it
        return 0
    if kind == K_TIMER:
        sync(sfr, st, t)
        old = sfr[i]
        sfr[i] = v
        if (i == SFR.I_TCON and (v & ~old & (SFR.TCON_TF1 | SFR.TCON_TF0 | SFR.TCON_IE1 | SFR.TCON_IE0))) or \
                (i == SFR.I_T2CON and (v & ~old & (SFR.T2_TF2 | SFR.T2_EXF2))):
            raise_hold(st, t - 1, t)      # software raised an interrupt flag
        if i == SFR.I_TCON:
            # level-triggered external interrupts follow their pin whatever software writes
            p3 = st.pins_p3
            if not (v & SFR.TCON_IT0) and not (p3 & SFR.P3_INT0):
                sfr[SFR.I_TCON] |= SFR.TCON_IE0
            if not (v & SFR.TCON_IT1) and not (p3 & SFR.P3_INT1):
                sfr[SFR.I_TCON] |= SFR.TCON_IE1
        baud_source_changed(sfr, st)
    elif kind == K_SCON:
        if st.tx_busy and not st.line_busy and st.tx_done <= t:
            tx_finish(sfr, st, t)     # TI was set before this write
        if v & ~sfr[i] & (SFR.SCON_TI | SFR.SCON_RI):
            raise_hold(st, t - 1, t)
        sfr[i] = v
    elif kind == K_SBUF:
        # SBUF reads give the receive buffer (kept in sfr[]); a write starts a transmission.
        start_tx(sfr, st, v, t)
    elif kind == K_IEIP:
        # No sync: enables and priorities take no part in the counts, and the only flags a sync can still
        # raise late are those of disabled timers (an enabled one's overflow is on the horizon, as the UART's
        # and the pins' flags are raised when they come). A write that enables one computes the horizon from
        # st.tsync: when that overflow is already past, the checks before the next instruction bring the
        # timers up to the cycle and poll, as a sync here would have had them poll. A write that enables
        # nothing (IP, or IE bits cleared) moves no horizon that matters: one left earlier only stops the
        # run for nothing. Clearing IE bits makes nothing pending either: no poll (the firmware's tick
        # clears and sets ET0 around each read of its tick count, three times a tick).
        old = sfr[i]
        sfr[i] = v
        blocks = st.ie_write_blocks == IE_WRITES_BLOCK or (st.ie_write_blocks == IE_BYTE_WRITES_BLOCK
                                                            and i == SFR.I_IE and not by_bit)
        if i == SFR.I_IE and not (v & ~old):
            if blocks:
                st.irq_skip = st.instr + 1      # (st.instr: after this instruction) a poll already due waits
            return 0
        if blocks:
            st.irq_skip = IRQ_SKIP_AFTER_THIS   # the run loop turns it into "after the next instruction"
        if i != SFR.I_IE:
            return W_RELOAD                     # IP: a pending source may now outrank the one in service
    else:
        sfr[i] = v
        if kind != K_PCON or not v & (SFR.PCON_PD | SFR.PCON_IDL):
            return 0
        st.cpu_state = CPU_PD if v & SFR.PCON_PD else CPU_IDLE
        return W_SLEEP | W_RELOAD
    _horizon(sfr, st, rxq, t)
    return W_RELOAD


# ----- Handlers and operand decodings -----

# Handler numbers: H.<name> (emulator/opcodes.py), the run loop's single switch.

@compiled(inline="always")
def _rd(iram, sfr, pins, d):
    """Direct-address operand read (internal RAM below 0x80, SFR above; ports read their pins)."""
    if d < 0x80:
        return np.int64(iram[d])
    return _sfr_read(sfr, pins, d, False)


@compiled(inline="always")
def _rd_latch(iram, sfr, pins, d):
    """Direct-address read for read-modify-write instructions (ports read their latch)."""
    if d < 0x80:
        return np.int64(iram[d])
    return _sfr_read(sfr, pins, d, True)


@compiled(inline="always")
def _wr(iram, sfr, d, v):
    """Direct-address write; returns 0 or the special SFR write due (_sfr_write)."""
    if d < 0x80:
        iram[d] = v
        return 0
    return _sfr_write(sfr, d, v)


@compiled(inline="always")
def _reg(iram, sfr, op):
    """Internal RAM address of a register operand (opcode columns 6-F): @R0/@R1 (6, 7) point through
    R0/R1, R0..R7 (8-F) are in the bank PSW selects."""
    bank = sfr[SFR.I_PSW] & SFR.PSW_BANK
    if op & 0x08:
        return np.int64(bank + (op & 7))
    return np.int64(iram[bank + (op & 1)])


@compiled(inline="always")
def _src(iram, sfr, pins, op, b1):
    """Source operand of the "A, src" rows (b1: the operand byte): column 4 #imm, 5 dir, 6-F a register."""
    column = op & 0x0F
    if column >= 6:
        return np.int64(iram[_reg(iram, sfr, op)])
    if column == 5:
        return _rd(iram, sfr, pins, b1)
    return np.int64(b1)


_bit_byte = compiled(inline="always")(bit_byte_address)   # the handlers' (predecode's: BIT_BYTE)


@compiled(inline="always")
def _read_bit(iram, sfr, pins, bit):
    return (_rd(iram, sfr, pins, _bit_byte(bit)) >> (bit & 7)) & 1


@compiled(inline="always")
def _rel(pc, rel):
    """Branch target: the (already advanced) PC plus a signed 8-bit offset."""
    return pc + np.int64(rel) - ((rel & 0x80) << 1)


@compiled(inline="always")
def _set_cy(sfr, c):
    if c:
        sfr[SFR.I_PSW] |= SFR.PSW_CY
    else:
        sfr[SFR.I_PSW] &= ~SFR.PSW_CY & 0xFF


@compiled(inline="always")
def _add(a, b, c, psw):
    """A + b + c: (result, PSW with CY, AC, OV)."""
    s = a + b + c
    r = s & 0xFF
    psw &= 0x3B
    if s > 0xFF:
        psw |= SFR.PSW_CY
    if (a & 0xF) + (b & 0xF) + c > 0xF:
        psw |= 0x40
    if (a ^ r) & (b ^ r) & 0x80:
        psw |= SFR.PSW_OV
    return r, psw


# Read-modify-write operations of the direct-address and bit handlers, chosen by a constant at each call
# site: the inlined helper folds to the one operation (no test of the handler number inside a handler).
RMW_OR, RMW_AND, RMW_XOR = range(3)
BIT_CLR, BIT_SET, BIT_CPL, BIT_FROM_C = range(4)


@compiled(inline="always")
def _logic(kind, v, x):
    if kind == RMW_OR:
        return v | x
    if kind == RMW_AND:
        return v & x
    return v ^ x


@compiled(inline="always")
def _logic_dir(iram, sfr, pins, d, x, kind):
    """ORL/ANL/XRL dir, x (read-modify-write: a port gives its latch). Returns the SFR write flags."""
    return _wr(iram, sfr, d, _logic(kind, _rd_latch(iram, sfr, pins, d), x))


@compiled(inline="always")
def _step_dir(iram, sfr, pins, d, step):
    """INC/DEC dir (read-modify-write). Returns the SFR write flags."""
    return _wr(iram, sfr, d, (_rd_latch(iram, sfr, pins, d) + step) & 0xFF)


@compiled(inline="always")
def _by_bit(w):
    """A bit instruction's SFR write flags: a special write due is marked W_BY_BIT."""
    return w | W_BY_BIT if w else w


@compiled(inline="always")
def _write_bit(iram, sfr, pins, bit, kind):
    """CLR/SETB/CPL bit, MOV bit,C (read-modify-write of the byte holding the bit). Returns the SFR write
    flags."""
    ba = _bit_byte(bit)
    m = 1 << (bit & 7)
    v = _rd_latch(iram, sfr, pins, ba)
    if kind == BIT_FROM_C:
        kind = BIT_SET if sfr[SFR.I_PSW] & SFR.PSW_CY else BIT_CLR
    if kind == BIT_CPL:
        v ^= m
    elif kind == BIT_SET:
        v |= m
    else:
        v &= ~m & 0xFF
    return _by_bit(_wr(iram, sfr, ba, v))


@compiled(inline="always")
def _carry_bit(sfr, value, orl):
    """ORL C, bit (orl) / ANL C, bit with the bit's (possibly complemented) value."""
    if orl:
        if value:
            sfr[SFR.I_PSW] |= SFR.PSW_CY
    elif not value:
        sfr[SFR.I_PSW] &= ~SFR.PSW_CY & 0xFF


@compiled(inline="always")
def _cjne(sfr, x, y):
    """CJNE: CY = x < y; True when the operands differ (the branch is taken)."""
    _set_cy(sfr, x < y)
    return x != y


@compiled(inline="always")
def _page(pc, op, b1):
    """AJMP/ACALL target: the page bits of the opcode and the operand byte in the (advanced) PC's 2 KB."""
    return (pc & 0xF800) | ((op & 0xE0) << 3) | b1


@compiled(inline="always")
def _pop_pc(iram, sfr):
    """RET/RETI: the return address, high byte first off the stack."""
    sp = sfr[SFR.I_SP]
    hi8 = np.int64(iram[sp])
    sp = (sp - 1) & 0xFF
    lo8 = np.int64(iram[sp])
    sfr[SFR.I_SP] = (sp - 1) & 0xFF
    return hi8 * 256 + lo8


@compiled(inline="always")
def _dptr(sfr):
    return np.int64(sfr[SFR.I_DPH]) * 256 + sfr[SFR.I_DPL]


@compiled(inline="always")
def _add_acc(sfr, b, c):
    """ADD/ADDC: A = A + b + c with CY, AC, OV."""
    sfr[SFR.I_ACC], sfr[SFR.I_PSW] = _add(np.int64(sfr[SFR.I_ACC]), b, c, sfr[SFR.I_PSW])


@compiled(inline="always")
def _movx_read(sfr, xram, xa):
    sfr[SFR.I_ACC] = xram[xa] if xa < xram.shape[0] else UNMAPPED_READ


@compiled(inline="always")
def _movx_write(sfr, xram, xa):
    if xa < xram.shape[0]:
        xram[xa] = sfr[SFR.I_ACC]

# ----- The run loop -----

EVENTS_DUE = -2   # _before_instruction: the horizon is reached, the run loop must process the events first


@compiled
def _due_events(sfr, st, rxq, rxq_bit, txq, tx_stop):
    """Events due at st.cycles (a byte that arrived, one that finished), then the cycle limit: a STOP_*
    reason or -1. The interrupt system is polled next."""
    cycles = st.cycles
    r = _events(sfr, st, rxq, rxq_bit, txq, cycles, tx_stop)
    st.irq_check = 1
    if r >= 0:
        return r
    if cycles >= st.until:
        return STOP_CYCLE
    return -1


@compiled
def _before_instruction(iram, sfr, st):
    """The run loop's checks before an instruction, when st.fast_until (or the instruction limit) says they
    are due, after the events due at the horizon: power-down, an interrupt to take, idle, the instruction
    limit. Works on st.pc, st.cycles, st.instr. Returns a STOP_* reason; EVENTS_DUE when an interrupt entry
    or the idle CPU reached the horizon (the events first, then these checks again); or -1: execute the
    instruction at st.pc (st.fast_until set for the instructions after it). Out of line, with few
    arguments: its call from the loop is short."""
    cycles = st.cycles
    while True:
        if st.cpu_state == CPU_PD:
            # power-down: only RST ends it (AT89C52), no interrupt is taken
            sync(sfr, st, cycles)
            st.cycles = cycles
            return STOP_POWERDOWN
        k = -1
        if st.irq_check and st.instr >= st.irq_skip and cycles >= st.flag_hold:
            k = pick_interrupt(sfr, st)
            if k < 0:
                st.irq_check = 0
            elif st.cpu_state == CPU_IDLE and st.idle_wake_first:
                # uCsim: the poll that finds it ends idle and skips itself (do_interrupt sets was_reti): the
                # instruction after the one that set IDL runs first, then the poll takes the interrupt
                wake_from_idle(sfr, st)
                st.irq_skip = st.instr + 1
                k = -1
        if k >= 0:
            st.pc = enter_interrupt(iram, sfr, st, st.pc, k)   # wakes the CPU from idle
            cycles += st.entry_cycles
            st.irq_skip = st.instr + 1    # one instruction of the handler runs first
            # the poll after it only if a source can interrupt this handler (nothing it reads changes
            # before the next special write or event, which poll again)
            st.irq_check = 1 if pick_interrupt(sfr, st) >= 0 else 0
        elif st.cpu_state != CPU_RUN:
            # idle: nothing executes until the next event
            if st.horizon >= NO_LIMIT:
                st.cycles = cycles
                return STOP_CYCLE   # nothing can ever wake it and no cycle limit: do not jump to 2^62
            if st.idle_step:
                cycles += 1
            else:
                cycles = st.horizon
        else:
            st.cycles = cycles
            if st.instr >= st.max_instr:
                return STOP_LIMIT
            st.fast_until = 0 if st.irq_check else st.horizon
            return -1
        if cycles >= st.horizon:
            st.cycles = cycles
            return EVENTS_DUE


@compiled
def _checks(iram, sfr, st, rxq, rxq_bit, txq, tx_stop):
    """The run loop's checks when st.fast_until (or the instruction limit) says they are due, on st.pc,
    st.cycles, st.instr: the events due at the horizon, then power-down, an interrupt to take, idle, the
    instruction limit (_before_instruction), again while an interrupt entry or idle reaches the horizon.
    Returns a STOP_* reason, or -1: execute the instruction at st.pc now (st.fast_until set for the ones
    after it). Both engines run these same checks (the native engine their translation)."""
    r = _due_events(sfr, st, rxq, rxq_bit, txq, tx_stop) if st.cycles >= st.horizon else -1
    if r < 0:
        r = _before_instruction(iram, sfr, st)
        while r == EVENTS_DUE:
            r = _due_events(sfr, st, rxq, rxq_bit, txq, tx_stop)
            if r < 0:
                r = _before_instruction(iram, sfr, st)
    return r


@compiled(inline="always")
def _after_special_write(w, sfr, st):
    """After a special write that returned w != 0: it may have changed the horizon or the interrupt state.
    The checks run before the next instruction when they can find something: the CPU going to sleep, an
    interrupt poll already due, or a source now pending and enabled above the level in service (the poll's
    own test, before its instruction-count and flag-hold gates, which the checks then apply). Otherwise
    the poll would find nothing, and nothing it reads changes before the next special write or event
    (each of which comes here or polls): the run goes on to the new horizon without the checks."""
    if w == 0:
        return
    if st.irq_skip == IRQ_SKIP_AFTER_THIS:
        st.irq_skip = st.instr + 1
    if st.irq_check or w & W_SLEEP or pick_interrupt(sfr, st) >= 0:
        st.irq_check = 1
        st.fast_until = 0
    else:
        st.fast_until = st.horizon


@compiled
def _sfr_write_due(w, t, sfr, st, rxq):
    """The special SFR write an instruction left due (W_DUE, _sfr_write) other than a port latch's, at cycle
    t, after the instruction (st.cycles, st.instr: after it). Few arguments: the call is short, and the
    timer and interrupt-enable writes it does come several times every firmware tick."""
    _after_special_write(_sfr_write_special(sfr, st, rxq, (w >> W_ADDRESS_SHIFT) & 0xFF, w >> W_VALUE_SHIFT, t,
                                            w & W_BY_BIT), sfr, st)


@compiled
def _write_due_inside(w, t, sfr, st, pins, watch, rxq):
    """The special SFR write w (W_DUE) at cycle t, as _write_due does it, when it changes no latch bit that
    stops run() or that a board device watches: done, True. A write that does is not done here: False
    (_write_due then does it, and the devices see it). The native engine does these writes itself."""
    if w & W_DUE_PORT:
        a = (w >> W_ADDRESS_SHIFT) & 0xFF
        v = w >> W_VALUE_SHIFT
        i = a - 0x80
        if _watched_changes(watch, i >> 4, sfr[i] ^ v):
            return False
        _after_special_write(_port_latch_write(sfr, st, pins, watch, a, v, t), sfr, st)
        return True
    _sfr_write_due(w, t, sfr, st, rxq)
    return True


@compiled
def _port_write_due(w, t, sfr, st, pins, watch, rxq, steppers, eeproms, eeprom_memory, cycle_base, device_until):
    """The same for a port latch write (W_DUE_PORT): then the bus devices see it. Returns a STOP_* reason
    or -1."""
    w = _port_latch_write(sfr, st, pins, watch, (w >> W_ADDRESS_SHIFT) & 0xFF, w >> W_VALUE_SHIFT, t)
    r = -1
    if w & (W_DEVICE | W_PORT_STOP):
        r = _after_port_write(w, sfr, st, pins, rxq, steppers, eeproms, eeprom_memory, cycle_base, device_until)
    _after_special_write(w, sfr, st)   # after the devices: the pins they drive may raise IE0/IE1
    return r


@compiled(inline="always")
def _after_port_write(w, sfr, st, pins, rxq, steppers, eeproms, eeprom_memory, cycle_base, device_until):
    """After an instruction whose write changed a watched latch bit (W_DEVICE, W_PORT_STOP in w; st.cycles:
    after it): the bus devices see the change. Returns a STOP_* reason or -1."""
    if w & W_DEVICE:
        cycles = st.cycles
        if cycles > device_until:
            return STOP_PORT     # written after the power died: no device sees it
        if bus_pins(sfr, pins, steppers, eeproms, eeprom_memory, cycle_base + cycles):
            pins_changed(sfr, st, pins, cycles)
        _horizon(sfr, st, rxq, cycles)
        if _device_log_full(steppers):
            return STOP_DEVICE
    if w & W_PORT_STOP:
        return STOP_PORT
    return -1


NATIVE_ARGUMENTS = 14   # the native runner's: the arrays' addresses (and sizes) and tx_stop, 64-bit integers each


def _make_call_native():
    """The numba intrinsic that calls the native engine's runner (emulator/native.py) at the address `fn`
    with NATIVE_ARGUMENTS 64-bit integers (the arrays' addresses and sizes, tx_stop) and returns its int64
    result."""
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic

    @intrinsic
    def call_native(typingctx, fn, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13):
        args = (fn, a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11, a12, a13)
        if not all(isinstance(a, types.Integer) and a.bitwidth == 64 for a in args):
            return None

        def codegen(context, builder, signature, values):
            i64 = ir.IntType(64)
            runner = builder.inttoptr(values[0], ir.FunctionType(i64, [i64] * NATIVE_ARGUMENTS).as_pointer())
            return builder.call(runner, values[1:])

        return types.int64(*args), codegen

    return call_native


_call_native = compiled.intrinsic(_make_call_native)
# The native runner's result: what it returns for (bits from NATIVE_KIND_SHIFT) and its detail
NATIVE_EXECUTE = 0   # the instruction at st.pc is not translated: the interpreter executes it now (checks done)
NATIVE_WRITE = 1     # a watched port write is due (below NATIVE_CYCLES_SHIFT; its instruction's cycles above)
NATIVE_STOP = 2      # the run ends: the STOP_* reason in the low byte
NATIVE_CYCLES_SHIFT, NATIVE_KIND_SHIFT = 48, 56
NATIVE_W_MASK = (1 << NATIVE_CYCLES_SHIFT) - 1
assert W_VALUE_SHIFT + 8 <= NATIVE_CYCLES_SHIFT


@compiled(inline="always")
def _write_due(w, t, sfr, st, pins, watch, rxq, steppers, eeproms, eeprom_memory, cycle_base, device_until):
    """The special SFR write an instruction left due (w != 0) at cycle t, its PC and counters (after it) in
    the state record: a STOP_* reason or -1."""
    if w & W_DUE_PORT:
        return _port_write_due(w, t, sfr, st, pins, watch, rxq, steppers, eeproms, eeprom_memory, cycle_base,
                               device_until)
    _sfr_write_due(w, t, sfr, st, rxq)
    return -1


@compiled(entry=True)
def _run(code, decoded, iram, sfr, xram, pins, watch, state, rxq, rxq_bit, txq,
         steppers, eeproms, eeprom_memory, max_instr, until, tx_stop, cycle_base, device_until, native):
    """Execute (docs/emulator.md). Board devices see their pins at board cycle cycle_base + cycles;
    a watched write after `device_until` (the power is cut by then) stops with STOP_PORT instead.
    `native`: the native engine's runner for this image (emulator/native.py), 0: this interpreter alone."""
    st = state[0]
    pc = st.pc
    cycles = st.cycles
    instr = st.instr
    st.until = until
    pins_changed(sfr, st, pins, cycles)
    baud_source_changed(sfr, st)    # the host may have set registers since the last run
    _horizon(sfr, st, rxq, cycles)
    st.max_instr = max_instr
    st.irq_check = 1
    st.fast_until = 0          # the checks first
    reason = STOP_LIMIT
    while True:
        if native != 0:
            # the native engine runs from here, the checks included, and returns only for a watched port
            # write (the devices see it here), an instruction it does not translate, or the end of the run
            # (emulator/native.py)
            st.pc = pc
            st.cycles = cycles
            st.instr = instr
            r = _call_native(native, code.ctypes.data, iram.ctypes.data, sfr.ctypes.data, xram.ctypes.data,
                             np.int64(xram.shape[0]), pins.ctypes.data, state.ctypes.data, watch.ctypes.data,
                             rxq.ctypes.data, np.int64(rxq.shape[0]), rxq_bit.ctypes.data, txq.ctypes.data,
                             np.int64(txq.shape[0]), np.int64(tx_stop))
            pc = st.pc
            cycles = st.cycles
            instr = st.instr
            kind = r >> NATIVE_KIND_SHIFT
            if kind == NATIVE_STOP:
                reason = r & 0xFF
                break
            if kind == NATIVE_WRITE:
                # done here as at the bottom below, at its instruction's cycle
                r = _write_due(r & NATIVE_W_MASK, cycles - ((r >> NATIVE_CYCLES_SHIFT) & 0xFF) + 1, sfr, st, pins,
                               watch, rxq, steppers, eeproms, eeprom_memory, cycle_base, device_until)
                pc = st.pc
                cycles = st.cycles
                if r >= 0:
                    reason = r
                    break
                continue
            # NATIVE_EXECUTE: the instruction at pc runs here, now
        elif cycles >= st.fast_until or instr >= st.max_instr:
            # One test per instruction on the fast path (cycles below st.fast_until: the horizon while the CPU
            # is awake and no interrupt poll is due; the instruction limit). The checks run out of line, on
            # the PC and counters in the state record, so that no call in the loop needs them kept across it.
            st.pc = pc
            st.cycles = cycles
            st.instr = instr
            r = _checks(iram, sfr, st, rxq, rxq_bit, txq, tx_stop)
            pc = st.pc
            cycles = st.cycles
            if r >= 0:
                reason = r
                break

        entry = decoded[np.uint16(pc)]   # predecode(): an unsigned index, no negative-index wrap-around code
        if entry >> DECODED_READ_SHIFT:
            # it reads a timer SFR or SCON: that read's side effect first, out of line (as the checks above)
            st.pc = pc
            st.cycles = cycles
            st.instr = instr
            _read_side_effects(sfr, st, entry >> DECODED_READ_SHIFT)
            pc = st.pc
            cycles = st.cycles
            instr = st.instr
            entry = decoded[np.uint16(pc)]
        h = entry & 0xFF
        op = (entry >> DECODED_OPCODE_SHIFT) & 0xFF
        b1 = (entry >> DECODED_B1_SHIFT) & 0xFF    # operand bytes
        b2 = (entry >> DECODED_B2_SHIFT) & 0xFF
        pc += (entry >> DISPATCH_LENGTH_SHIFT) & 0xFF   # the table's length; only jumps, calls and returns set the PC below
        w = 0                     # SFR write flags
        # One case per handler number, each a plain `h == H.X` (cases sharing a body through `or` and
        # re-testing h inside would split the chain into several switches). LLVM turns an if-chain of at
        # most 64 such cases into one jump table: the frequent handlers (numbered first, opcodes.py) are
        # one chain, the seldom ones a second behind one predictable test.
        if h < FREQUENT_HANDLERS:
            # --- jumps, calls, returns
            if h == H.AJMP_ADDR11:
                pc = _page(pc, op, b1)
            elif h == H.LJMP_ADDR16:
                pc = np.int64(b1) * 256 + b2
            elif h == H.ACALL_ADDR11:
                push_return_address(iram, sfr, st, pc & 0xFFFF)
                pc = _page(pc, op, b1)
            elif h == H.LCALL_ADDR16:
                push_return_address(iram, sfr, st, pc & 0xFFFF)
                pc = np.int64(b1) * 256 + b2
            elif h == H.RET:
                pc = _pop_pc(iram, sfr)
            elif h == H.RETI:
                pc = _pop_pc(iram, sfr)
                act = st.irq_active
                st.irq_active = act & 1 if act & 2 else 0
                st.irq_skip = instr + 2    # counts after RETI itself and one more instruction
                if pick_interrupt(sfr, st) >= 0:   # the poll, when it can find a source (_after_special_write)
                    st.irq_check = 1
                    st.fast_until = 0
            elif h == H.SJMP_REL:
                pc = _rel(pc, b1)
            elif h == H.JC_REL:
                if sfr[SFR.I_PSW] & SFR.PSW_CY:
                    pc = _rel(pc, b1)
            elif h == H.JNC_REL:
                if not sfr[SFR.I_PSW] & SFR.PSW_CY:
                    pc = _rel(pc, b1)
            elif h == H.JZ_REL:
                if sfr[SFR.I_ACC] == 0:
                    pc = _rel(pc, b1)
            elif h == H.JNZ_REL:
                if sfr[SFR.I_ACC] != 0:
                    pc = _rel(pc, b1)
            elif h == H.JB_BIT_REL:
                if _read_bit(iram, sfr, pins, b1):
                    pc = _rel(pc, b2)
            elif h == H.JNB_BIT_REL:
                if not _read_bit(iram, sfr, pins, b1):
                    pc = _rel(pc, b2)
            elif h == H.CJNE_A_IMM_REL:
                if _cjne(sfr, np.int64(sfr[SFR.I_ACC]), np.int64(b1)):
                    pc = _rel(pc, b2)
            elif h == H.CJNE_A_DIR_REL:
                if _cjne(sfr, np.int64(sfr[SFR.I_ACC]), _rd(iram, sfr, pins, b1)):
                    pc = _rel(pc, b2)
            elif h == H.CJNE_REG_IMM_REL:
                if _cjne(sfr, np.int64(iram[_reg(iram, sfr, op)]), np.int64(b1)):
                    pc = _rel(pc, b2)
            elif h == H.DJNZ_REG_REL:
                ra = _reg(iram, sfr, op)
                v = (iram[ra] - 1) & 0xFF
                iram[ra] = v
                if v != 0:
                    pc = _rel(pc, b1)
            # --- accumulator
            elif h == H.RL_A:
                a = sfr[SFR.I_ACC]
                sfr[SFR.I_ACC] = ((a << 1) | (a >> 7)) & 0xFF
            elif h == H.RLC_A:
                a = sfr[SFR.I_ACC]
                c = 1 if (sfr[SFR.I_PSW] & SFR.PSW_CY) else 0
                _set_cy(sfr, a & 0x80)
                sfr[SFR.I_ACC] = ((a << 1) | c) & 0xFF
            elif h == H.CLR_A:
                sfr[SFR.I_ACC] = 0
            elif h == H.CPL_A:
                sfr[SFR.I_ACC] = ~sfr[SFR.I_ACC] & 0xFF
            elif h == H.INC_A:
                sfr[SFR.I_ACC] = (sfr[SFR.I_ACC] + 1) & 0xFF
            elif h == H.DEC_A:
                sfr[SFR.I_ACC] = (sfr[SFR.I_ACC] - 1) & 0xFF
            elif h == H.INC_DIR:
                w = _step_dir(iram, sfr, pins, b1, 1)
            elif h == H.DEC_DIR:
                w = _step_dir(iram, sfr, pins, b1, -1)
            elif h == H.INC_REG:
                ra = _reg(iram, sfr, op)
                iram[ra] = (iram[ra] + 1) & 0xFF
            elif h == H.DEC_REG:
                ra = _reg(iram, sfr, op)
                iram[ra] = (iram[ra] - 1) & 0xFF
            elif h == H.INC_DPTR:
                dp = (_dptr(sfr) + 1) & 0xFFFF
                sfr[SFR.I_DPH] = dp >> 8
                sfr[SFR.I_DPL] = dp & 0xFF
            # --- arithmetic and logic
            elif h == H.ADD_A_SRC:
                _add_acc(sfr, _src(iram, sfr, pins, op, b1), 0)
            elif h == H.ADDC_A_SRC:
                b = _src(iram, sfr, pins, op, b1)
                _add_acc(sfr, b, (sfr[SFR.I_PSW] >> 7) & 1)
            elif h == H.SUBB_A_SRC:   # A - b - c = A + ~b + (1 - c) - 256: CY and AC are borrows, not carries
                b = _src(iram, sfr, pins, op, b1)
                psw = sfr[SFR.I_PSW]
                r, psw = _add(np.int64(sfr[SFR.I_ACC]), ~b & 0xFF, 1 - ((psw >> 7) & 1), psw)
                sfr[SFR.I_ACC], sfr[SFR.I_PSW] = r, psw ^ (SFR.PSW_CY | SFR.PSW_AC)
            elif h == H.ORL_A_SRC:
                sfr[SFR.I_ACC] |= _src(iram, sfr, pins, op, b1)
            elif h == H.ANL_A_SRC:
                sfr[SFR.I_ACC] &= _src(iram, sfr, pins, op, b1)
            elif h == H.XRL_A_SRC:
                sfr[SFR.I_ACC] ^= _src(iram, sfr, pins, op, b1)
            elif h == H.MOV_A_SRC:
                sfr[SFR.I_ACC] = _src(iram, sfr, pins, op, b1)
            elif h == H.ORL_DIR_A:
                w = _logic_dir(iram, sfr, pins, b1, sfr[SFR.I_ACC], RMW_OR)
            elif h == H.ORL_DIR_IMM:
                w = _logic_dir(iram, sfr, pins, b1, b2, RMW_OR)
            elif h == H.ANL_DIR_A:
                w = _logic_dir(iram, sfr, pins, b1, sfr[SFR.I_ACC], RMW_AND)
            elif h == H.ANL_DIR_IMM:
                w = _logic_dir(iram, sfr, pins, b1, b2, RMW_AND)
            elif h == H.XRL_DIR_A:
                w = _logic_dir(iram, sfr, pins, b1, sfr[SFR.I_ACC], RMW_XOR)
            elif h == H.XRL_DIR_IMM:
                w = _logic_dir(iram, sfr, pins, b1, b2, RMW_XOR)
            elif h == H.MUL_AB:
                prod = np.int64(sfr[SFR.I_ACC]) * np.int64(sfr[SFR.I_B])
                sfr[SFR.I_ACC] = prod & 0xFF
                sfr[SFR.I_B] = prod >> 8
                sfr[SFR.I_PSW] = (sfr[SFR.I_PSW] & 0x7B) | (SFR.PSW_OV if prod > 0xFF else 0)
            # --- bits and the carry
            elif h == H.MOV_C_BIT:
                _set_cy(sfr, _read_bit(iram, sfr, pins, b1))
            elif h == H.MOV_BIT_C:
                w = _write_bit(iram, sfr, pins, b1, BIT_FROM_C)
            elif h == H.CLR_BIT:
                w = _write_bit(iram, sfr, pins, b1, BIT_CLR)
            elif h == H.SETB_BIT:
                w = _write_bit(iram, sfr, pins, b1, BIT_SET)
            elif h == H.CPL_C:
                sfr[SFR.I_PSW] ^= SFR.PSW_CY
            elif h == H.CLR_C:
                sfr[SFR.I_PSW] &= ~SFR.PSW_CY & 0xFF
            elif h == H.SETB_C:
                sfr[SFR.I_PSW] |= SFR.PSW_CY
            # --- data moves
            elif h == H.MOV_DIR_A:
                w = _wr(iram, sfr, b1, sfr[SFR.I_ACC])
            elif h == H.MOV_REG_A:
                iram[_reg(iram, sfr, op)] = sfr[SFR.I_ACC]
            elif h == H.MOV_DIR_IMM:
                w = _wr(iram, sfr, b1, b2)
            elif h == H.MOV_REG_IMM:
                iram[_reg(iram, sfr, op)] = b1
            elif h == H.MOV_DIR_DIR:
                source = b1 if MOV_DIR_DIR_SOURCE == 1 else b2
                dest = b1 if MOV_DIR_DIR_DEST == 1 else b2
                w = _wr(iram, sfr, dest, _rd(iram, sfr, pins, source))
            elif h == H.MOV_DIR_REG:
                w = _wr(iram, sfr, b1, iram[_reg(iram, sfr, op)])
            elif h == H.MOV_REG_DIR:
                iram[_reg(iram, sfr, op)] = _rd(iram, sfr, pins, b1)
            elif h == H.MOV_DPTR_IMM16:
                sfr[SFR.I_DPH] = b1
                sfr[SFR.I_DPL] = b2
            elif h == H.MOVC_A_AT_A_DPTR:
                sfr[SFR.I_ACC] = code[np.uint16(_dptr(sfr) + sfr[SFR.I_ACC])]
            elif h == H.MOVX_A_AT_DPTR:
                _movx_read(sfr, xram, _dptr(sfr))
            elif h == H.MOVX_AT_DPTR_A:
                _movx_write(sfr, xram, _dptr(sfr))
            elif h == H.XCH_A_DIR:
                a = sfr[SFR.I_ACC]
                v = _rd(iram, sfr, pins, b1)
                w = _wr(iram, sfr, b1, a)
                if b1 != SFR.ACC:
                    sfr[SFR.I_ACC] = v
            elif h == H.PUSH_DIR:   # SP is incremented before the operand is read (PUSH SP pushes SP+1, as uCsim)
                sp = (sfr[SFR.I_SP] + 1) & 0xFF
                sfr[SFR.I_SP] = sp
                iram[sp] = _rd(iram, sfr, pins, b1)
                if sp > st.max_sp:
                    st.max_sp = sp
            elif h == H.POP_DIR:
                sp = sfr[SFR.I_SP]
                v = iram[sp]
                sfr[SFR.I_SP] = (sp - 1) & 0xFF
                w = _wr(iram, sfr, b1, v)
        else:
            if h == H.NOP:
                pass
            elif h == H.RR_A:
                a = sfr[SFR.I_ACC]
                sfr[SFR.I_ACC] = ((a >> 1) | (a << 7)) & 0xFF
            elif h == H.RRC_A:
                a = sfr[SFR.I_ACC]
                c = 0x80 if (sfr[SFR.I_PSW] & SFR.PSW_CY) else 0
                _set_cy(sfr, a & 1)
                sfr[SFR.I_ACC] = (a >> 1) | c
            elif h == H.SWAP_A:
                a = sfr[SFR.I_ACC]
                sfr[SFR.I_ACC] = ((a << 4) | (a >> 4)) & 0xFF
            elif h == H.DA_A:
                a = np.int64(sfr[SFR.I_ACC])
                psw = sfr[SFR.I_PSW]
                if (a & 0x0F) > 9 or (psw & 0x40):
                    a += 0x06
                    if a > 0xFF:
                        psw |= SFR.PSW_CY
                    a &= 0xFF
                if (a >> 4) > 9 or (psw & SFR.PSW_CY):
                    a += 0x60
                    if a > 0xFF:
                        psw |= SFR.PSW_CY
                    a &= 0xFF
                sfr[SFR.I_PSW] = psw
                sfr[SFR.I_ACC] = a
            elif h == H.JMP_AT_A_DPTR:
                pc = (_dptr(sfr) + sfr[SFR.I_ACC]) & 0xFFFF
            elif h == H.ORL_C_BIT:
                _carry_bit(sfr, _read_bit(iram, sfr, pins, b1), True)
            elif h == H.ANL_C_BIT:
                _carry_bit(sfr, _read_bit(iram, sfr, pins, b1), False)
            elif h == H.ORL_C_NBIT:
                _carry_bit(sfr, _read_bit(iram, sfr, pins, b1) ^ 1, True)
            elif h == H.ANL_C_NBIT:
                _carry_bit(sfr, _read_bit(iram, sfr, pins, b1) ^ 1, False)
            elif h == H.MOVC_A_AT_A_PC:
                sfr[SFR.I_ACC] = code[np.uint16(pc + sfr[SFR.I_ACC])]
            elif h == H.DIV_AB:
                a = np.int64(sfr[SFR.I_ACC])
                b = np.int64(sfr[SFR.I_B])
                psw = sfr[SFR.I_PSW] & 0x7B
                if b == 0:
                    psw |= SFR.PSW_OV   # A and B are left unchanged
                else:
                    sfr[SFR.I_ACC] = a // b
                    sfr[SFR.I_B] = a % b
                sfr[SFR.I_PSW] = psw
            elif h == H.CPL_BIT:
                w = _write_bit(iram, sfr, pins, b1, BIT_CPL)
            elif h == H.XCH_A_REG:
                ra = _reg(iram, sfr, op)
                v = iram[ra]
                iram[ra] = sfr[SFR.I_ACC]
                sfr[SFR.I_ACC] = v
            elif h == H.XCHD_A_REG:
                ra = _reg(iram, sfr, op)
                v = iram[ra]
                a = sfr[SFR.I_ACC]
                iram[ra] = (v & 0xF0) | (a & 0x0F)
                sfr[SFR.I_ACC] = (a & 0xF0) | (v & 0x0F)
            elif h == H.DJNZ_DIR_REL:   # read-modify-write
                v = (_rd_latch(iram, sfr, pins, b1) - 1) & 0xFF
                w = _wr(iram, sfr, b1, v)
                if v != 0:
                    pc = _rel(pc, b2)
            elif h == H.JBC_BIT_REL:   # read-modify-write
                ba = _bit_byte(b1)
                m = 1 << (b1 & 7)
                v = _rd_latch(iram, sfr, pins, ba)
                if v & m:
                    w = _by_bit(_wr(iram, sfr, ba, v & ~m & 0xFF))
                    pc = _rel(pc, b2)
            elif h == H.MOVX_A_REG:   # MOVX @Ri: high address byte from the P2 latch
                _movx_read(sfr, xram, np.int64(sfr[SFR.I_P2]) * 256 + _reg(iram, sfr, op))
            elif h == H.MOVX_REG_A:
                _movx_write(sfr, xram, np.int64(sfr[SFR.I_P2]) * 256 + _reg(iram, sfr, op))
            else:   # the undefined opcode 0xA5: the PC stays on it
                pc -= (entry >> DISPATCH_LENGTH_SHIFT) & 0xFF
                st.error_pc = pc
                reason = STOP_ERROR
                break
        pc &= 0xFFFF
        n = (entry >> DISPATCH_CYCLES_SHIFT) & 0xFF
        cycles += n
        instr += 1
        if w != 0:
            # a special SFR write: out of line, on the PC and counters in the state record (no value of the
            # loop is kept across the call); it happened one cycle into the instruction
            st.pc = pc
            st.cycles = cycles
            st.instr = instr
            r = _write_due(w, cycles - n + 1, sfr, st, pins, watch, rxq, steppers, eeproms, eeprom_memory,
                           cycle_base, device_until)
            pc = st.pc
            cycles = st.cycles
            if r >= 0:
                reason = r
                break
    if st.line_busy and st.line_done <= cycles:
        tx_queue(sfr, st, txq)    # ended inside the last instruction (uCsim timing, an SCON read): the host has it
    # parity is computed lazily: make the stored PSW.P right for everyone outside the loop
    sfr[SFR.I_PSW] = (sfr[SFR.I_PSW] & 0xFE) | PARITY[sfr[SFR.I_ACC]]
    st.pc = pc
    st.cycles = cycles
    st.instr = instr
    return reason


@compiled(inline="always")
def _device_log_full(steppers):
    for i in range(steppers.shape[0]):
        if steppers[i].n_faults >= steppers[i].faults.shape[0]:
            return True
    return False
