"""AT89C52 CPU core: state in numpy arrays, one numba-compiled run loop.

Timing model (machine cycles, 12 oscillator clocks each):
- every instruction takes `opcodes.CYCLES[op]` cycles;
- timers are lazy: their registers are brought up to date ("synchronised") only when the program
  touches a timer SFR, when a pin they depend on changes, or at the event horizon (the next cycle at
  which something can happen: an enabled timer overflow becoming visible to the interrupt system, a
  UART byte completing or arriving, `until_cycle`). The hot loop pays one compare per instruction;
- an SFR access inside an instruction happens one machine cycle after the instruction starts
  (the timer has counted the instruction's first cycle, as in uCsim);
- interrupts are polled at the end of every instruction. Two timing profiles exist (`Core.irq_timing`):
  "datasheet" (default: a flag raised in cycle k is seen by the poll in cycle k+1, which must be the
  last cycle of an instruction; the hardware LCALL takes 2 cycles; no interrupt right after RETI or a
  write to IE/IP) and "ucsim" (uCsim 0.6.4: a flag raised during an instruction is taken at its end,
  the vectoring takes 1 cycle, only RETI blocks) for the differential tests.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from emulator.opcodes import CYCLES, HANDLER, handler_id

CODE_SIZE = 8192                 # AT89C52 on-chip flash
CODE_SPACE = 0x10000             # 64 KB program address space; bytes beyond the image read 0xFF
DEFAULT_XRAM_SIZE = 0x8000
NO_LIMIT = 1 << 62               # "no cycle limit" for run()
UNMAPPED_READ = 0xFF             # what a MOVX read outside xram returns (floating bus, pulled up)

# run() results
STOP_LIMIT = 0
STOP_CYCLE = 1
STOP_PORT = 2
STOP_TX = 3
STOP_ERROR = 4
STOP_POWERDOWN = 5
STOP_NAMES = {STOP_LIMIT: "limit", STOP_CYCLE: "cycle", STOP_PORT: "port", STOP_TX: "tx",
              STOP_ERROR: "error", STOP_POWERDOWN: "powerdown"}

# --- indices into the int64 state vector `st` -------------------------------------------------
S_PC = 0
S_CYCLES = 1
S_INSTR = 2
S_ERROR_PC = 3
S_MAX_SP = 4
S_CPU_STATE = 5          # CPU_RUN / CPU_IDLE / CPU_PD
S_IRQ_ACTIVE = 6         # bit 0: low-priority service in progress, bit 1: high-priority
S_IRQ_SKIP = 7           # no interrupt is taken before this instruction count (RETI, IE/IP write, entry)
S_TSYNC = 8              # cycle up to which the timer registers are exact
S_FLAG_HOLD = 9          # datasheet profile: interrupts not taken before this cycle (fresh overflow)
S_TX_BUSY = 10
S_TX_DONE = 11           # completion cycle of the byte on TXD
S_TX_BYTE = 12
S_TX_COUNT = 13          # entries in the tx queue
S_RX_HEAD = 14
S_RX_TAIL = 15
S_PINS_P1 = 16           # pin levels of P1 / P3 (latch & port_pins) as last seen by the peripherals
S_PINS_P3 = 17
S_ENTRY_CYCLES = 18      # machine cycles of the interrupt vectoring (2 datasheet, 1 uCsim)
S_FLAG_LAG = 19          # cycles from a timer overflow to the poll that can see it (2 datasheet, 1 uCsim)
S_IE_WRITE_BLOCKS = 20   # 1: a write to IE/IP delays interrupts by one instruction (datasheet)
S_UNTIL = 21
S_HORIZON = 22
S_RX_LOST = 23           # bytes that arrived with REN=0 or RI still set
S_IDLE_STEP = 24         # 1: idle advances one machine cycle per loop turn (reference for the fast-forward)
N_STATE = 32

CPU_RUN = 0
CPU_IDLE = 1
CPU_PD = 2

# --- SFR addresses (index = address - 0x80) ----------------------------------------------------
P0, SP, DPL, DPH, PCON = 0x80, 0x81, 0x82, 0x83, 0x87
TCON, TMOD, TL0, TL1, TH0, TH1 = 0x88, 0x89, 0x8A, 0x8B, 0x8C, 0x8D
P1, SCON, SBUF, P2, IE, P3, IP = 0x90, 0x98, 0x99, 0xA0, 0xA8, 0xB0, 0xB8
T2CON, T2MOD, RCAP2L, RCAP2H, TL2, TH2 = 0xC8, 0xC9, 0xCA, 0xCB, 0xCC, 0xCD
PSW, ACC, B = 0xD0, 0xE0, 0xF0
PORT_ADDRESSES = (P0, P1, P2, P3)

# SFR kinds: what an access must do besides touching sfr[]
K_PLAIN = 0
K_PORT = 1
K_PSW = 2
K_TIMER = 3
K_SCON = 4
K_SBUF = 5
K_IEIP = 6
K_PCON = 7

_kinds = np.zeros(128, dtype=np.uint8)
for _a in PORT_ADDRESSES:
    _kinds[_a - 0x80] = K_PORT
_kinds[PSW - 0x80] = K_PSW
for _a in (TCON, TMOD, TL0, TL1, TH0, TH1, T2CON, T2MOD, RCAP2L, RCAP2H, TL2, TH2):
    _kinds[_a - 0x80] = K_TIMER
_kinds[SCON - 0x80] = K_SCON
_kinds[SBUF - 0x80] = K_SBUF
_kinds[IE - 0x80] = K_IEIP
_kinds[IP - 0x80] = K_IEIP
_kinds[PCON - 0x80] = K_PCON
SFR_KIND = _kinds

PARITY = np.array([bin(i).count("1") & 1 for i in range(256)], dtype=np.uint8)

# bit masks
PSW_CY, PSW_AC, PSW_OV, PSW_P = 0x80, 0x40, 0x04, 0x01
IE_EA = 0x80
IE_ET0 = 0x02
IE_ET1 = 0x08
IE_ET2 = 0x20
TCON_TF1, TCON_TR1, TCON_TF0, TCON_TR0 = 0x80, 0x40, 0x20, 0x10
TCON_IE1, TCON_IT1, TCON_IE0, TCON_IT0 = 0x08, 0x04, 0x02, 0x01
T2_TF2, T2_EXF2, T2_RCLK, T2_TCLK, T2_EXEN2, T2_TR2, T2_CT2, T2_CPRL2 = 0x80, 0x40, 0x20, 0x10, 8, 4, 2, 1
SCON_REN, SCON_RB8, SCON_TI, SCON_RI = 0x10, 0x04, 0x02, 0x01
PCON_SMOD, PCON_PD, PCON_IDL = 0x80, 0x02, 0x01
P3_INT0, P3_INT1, P3_T0, P3_T1 = 0x04, 0x08, 0x10, 0x20
P1_T2, P1_T2EX = 0x01, 0x02
T2_BAUD_INCREMENTS_PER_CYCLE = 6   # timer 2 as baud generator counts at Fosc/2
CLOCKS_PER_CYCLE = 12

VECTORS = np.array([0x03, 0x0B, 0x13, 0x1B, 0x23, 0x2B], dtype=np.int64)  # INT0 T0 INT1 T1 serial T2

# sfr[] indices used in the jitted code
_ACC = ACC - 0x80
_B = B - 0x80
_PSW = PSW - 0x80
_SP = SP - 0x80
_DPL = DPL - 0x80
_DPH = DPH - 0x80
_P2 = P2 - 0x80
_TCON = TCON - 0x80
_TMOD = TMOD - 0x80
_TL0 = TL0 - 0x80
_TL1 = TL1 - 0x80
_TH0 = TH0 - 0x80
_TH1 = TH1 - 0x80
_SCON = SCON - 0x80
_SBUF = SBUF - 0x80
_IE = IE - 0x80
_IP = IP - 0x80
_PCON = PCON - 0x80
_T2CON = T2CON - 0x80
_RCAP2L = RCAP2L - 0x80
_RCAP2H = RCAP2H - 0x80
_TL2 = TL2 - 0x80
_TH2 = TH2 - 0x80

W_RELOAD = 1     # sfr_write result: horizon / interrupt state must be re-read
W_PORT_STOP = 2  # a watched port latch bit changed
W_SLEEP = 4      # PCON.IDL or PCON.PD set
IRQ_SKIP_AFTER_THIS = -1   # S_IRQ_SKIP marker set by an IE/IP write inside an instruction


class ImageTooLarge(ValueError):
    """The code image does not fit the AT89C52's 8 KB of on-chip flash."""


# ============================================================================================
# Timers
# ============================================================================================

@njit(cache=True, _nrt=False)
def _advance(count, n, modulus, reload):
    """Count n increments of a counter wrapping at modulus to reload.
    Returns (new count, overflows, increments up to and including the last overflow)."""
    first = modulus - count
    if n < first:
        return count + n, 0, 0
    period = modulus - reload
    rest = n - first
    ovf = 1 + rest // period
    return reload + rest % period, ovf, first + (ovf - 1) * period


@njit(cache=True, _nrt=False)
def _hold(sfr, st, t_end, last_j, per_cycle, ie_bit):
    """Datasheet profile: an overflow that happened too recently is not yet visible to the poll.

    Only an overflow whose interrupt is enabled can hold the poll: timer 1 as the baud generator
    (TH1 = 0xFF at 57600 baud) overflows every machine cycle with ET1 = 0, and holding for it would
    block every other interrupt forever."""
    if (sfr[_IE] & IE_EA) == 0 or (sfr[_IE] & ie_bit) == 0:
        return
    if last_j > 0:
        n_total_cycles_before = (last_j - 1) // per_cycle   # cycle offset of the overflowing increment
        visible = st[S_TSYNC] + n_total_cycles_before + st[S_FLAG_LAG]
        if visible > t_end and visible > st[S_FLAG_HOLD]:
            st[S_FLAG_HOLD] = visible


@njit(cache=True, _nrt=False)
def _timer01_step(sfr, st, which, n, t_end):
    """Advance timer 0 or 1 by n increments (already gated). Sets TF on overflow."""
    tmod = sfr[_TMOD] >> (4 * which)
    mode = tmod & 3
    tl_i = _TL0 + which
    th_i = _TH0 + which
    tf = TCON_TF0 if which == 0 else TCON_TF1
    tl = np.int64(sfr[tl_i])
    th = np.int64(sfr[th_i])
    if mode == 1:
        new, ovf, last = _advance(th * 256 + tl, n, 65536, 0)
        sfr[tl_i] = new & 0xFF
        sfr[th_i] = new >> 8
    elif mode == 2:
        new, ovf, last = _advance(tl, n, 256, th)
        sfr[tl_i] = new
    elif mode == 0:
        # 13 bits: TH and the low 5 bits of TL; TL's upper 3 bits survive until the first
        # roll-over of the 5-bit prescaler (as in uCsim).
        low = tl & 0x1F
        new, ovf, last = _advance(th * 32 + low, n, 8192, 0)
        if n < 32 - low:
            sfr[tl_i] = tl + n
        else:
            sfr[tl_i] = new & 0x1F
        sfr[th_i] = new >> 5
    else:
        if which == 1:
            return  # timer 1 in mode 3 holds its count
        new, ovf, last = _advance(tl, n, 256, 0)
        sfr[tl_i] = new
    if ovf > 0:
        sfr[_TCON] |= tf
        _hold(sfr, st, t_end, last, 1, IE_ET0 if which == 0 else IE_ET1)


@njit(cache=True, _nrt=False)
def _timer0_th_mode3(sfr, st, n, t_end):
    new, ovf, last = _advance(np.int64(sfr[_TH0]), n, 256, 0)
    sfr[_TH0] = new
    if ovf > 0:
        sfr[_TCON] |= TCON_TF1
        _hold(sfr, st, t_end, last, 1, IE_ET1)


@njit(cache=True, _nrt=False)
def _timer_runs(sfr, st, which):
    tcon = sfr[_TCON]
    tr = TCON_TR0 if which == 0 else TCON_TR1
    if not (tcon & tr):
        return False
    tmod = sfr[_TMOD] >> (4 * which)
    if tmod & 0x08:   # GATE: count only while INTx is high
        pin = P3_INT0 if which == 0 else P3_INT1
        if not (st[S_PINS_P3] & pin):
            return False
    return True


@njit(cache=True, _nrt=False)
def _t2_baud(t2con):
    return (t2con & (T2_RCLK | T2_TCLK)) != 0


@njit(cache=True, _nrt=False)
def _timer2_step(sfr, st, n, t_end, per_cycle):
    t2con = sfr[_T2CON]
    count = np.int64(sfr[_TH2]) * 256 + sfr[_TL2]
    if _t2_baud(t2con) or not (t2con & T2_CPRL2):
        reload = np.int64(sfr[_RCAP2H]) * 256 + sfr[_RCAP2L]
    else:
        reload = 0
    new, ovf, last = _advance(count, n, 65536, reload)
    sfr[_TL2] = new & 0xFF
    sfr[_TH2] = new >> 8
    if ovf > 0 and not _t2_baud(t2con):
        sfr[_T2CON] |= T2_TF2
        _hold(sfr, st, t_end, last, per_cycle, IE_ET2)


@njit(cache=True, _nrt=False)
def _sync(sfr, st, t):
    """Bring timer 0/1/2 registers up to cycle t."""
    dt = t - st[S_TSYNC]
    if dt <= 0:
        return
    tmod = sfr[_TMOD]
    t0_mode3 = (tmod & 3) == 3
    if not (tmod & 0x04) and _timer_runs(sfr, st, 0):
        _timer01_step(sfr, st, 0, dt, t)
    if t0_mode3 and (sfr[_TCON] & TCON_TR1):
        _timer0_th_mode3(sfr, st, dt, t)
    if not (tmod & 0x40) and _timer_runs(sfr, st, 1):
        _timer01_step(sfr, st, 1, dt, t)
    t2con = sfr[_T2CON]
    if (t2con & T2_TR2) and not (t2con & T2_CT2):
        if _t2_baud(t2con):
            _timer2_step(sfr, st, dt * T2_BAUD_INCREMENTS_PER_CYCLE, t, T2_BAUD_INCREMENTS_PER_CYCLE)
        else:
            _timer2_step(sfr, st, dt, t, 1)
    st[S_TSYNC] = t


@njit(cache=True, _nrt=False)
def _first_overflow_increments(sfr, which):
    """Increments until timer 0/1 next overflows, from its current registers."""
    mode = (sfr[_TMOD] >> (4 * which)) & 3
    tl = np.int64(sfr[_TL0 + which])
    th = np.int64(sfr[_TH0 + which])
    if mode == 1:
        return 65536 - (th * 256 + tl)
    if mode == 2 or mode == 3:
        return 256 - tl
    return 8192 - (th * 32 + (tl & 0x1F))


# ============================================================================================
# UART
# ============================================================================================

@njit(cache=True, _nrt=False)
def _bit_clocks(sfr, use_t2):
    """Oscillator clocks per bit in UART modes 1 and 3; 0 if the baud source does not run."""
    if use_t2:
        t2con = sfr[_T2CON]
        if not (t2con & T2_TR2) or (t2con & T2_CT2):
            return 0
        rcap = np.int64(sfr[_RCAP2H]) * 256 + sfr[_RCAP2L]
        return 32 * (65536 - rcap)
    tcon = sfr[_TCON]
    tmod = sfr[_TMOD] >> 4
    if not (tcon & TCON_TR1) or (tmod & 0x04) or (tmod & 3) == 3:
        return 0
    mode = tmod & 3
    if mode == 2:
        period = 256 - np.int64(sfr[_TH1])
    elif mode == 1:
        period = 65536
    else:
        period = 8192
    div = 16 if (sfr[_PCON] & PCON_SMOD) else 32
    return period * div * CLOCKS_PER_CYCLE


@njit(cache=True, _nrt=False)
def _frame_cycles(sfr, transmit):
    """Machine cycles of one UART frame in the current mode; 0 if the baud source is off."""
    mode = sfr[_SCON] >> 6
    if mode == 0:
        return 8   # shift register: 8 bits at Fosc/12
    if mode == 2:
        bit = 32 if (sfr[_PCON] & PCON_SMOD) else 64
        return (11 * bit + CLOCKS_PER_CYCLE - 1) // CLOCKS_PER_CYCLE
    t2con = sfr[_T2CON]
    use_t2 = (t2con & (T2_TCLK if transmit else T2_RCLK)) != 0
    bit = _bit_clocks(sfr, use_t2)
    if bit == 0:
        return 0
    bits = 10 if mode == 1 else 11
    return (bits * bit + CLOCKS_PER_CYCLE - 1) // CLOCKS_PER_CYCLE


@njit(cache=True, _nrt=False)
def _horizon(sfr, st, rxq, now):
    """Next cycle at which something can happen that the run loop must act on."""
    h = st[S_UNTIL]
    if st[S_TX_BUSY] and st[S_TX_DONE] < h:
        h = st[S_TX_DONE]
    if st[S_RX_HEAD] < st[S_RX_TAIL]:
        arr = rxq[st[S_RX_HEAD], 1]
        if arr < h:
            h = arr
    if st[S_FLAG_HOLD] > now and st[S_FLAG_HOLD] < h:
        h = st[S_FLAG_HOLD]
    ie = sfr[_IE]
    if ie & IE_EA:
        base = st[S_TSYNC]
        lag = st[S_FLAG_LAG]
        tmod = sfr[_TMOD]
        if (ie & 0x02) and not (tmod & 0x04) and _timer_runs(sfr, st, 0):
            v = base + _first_overflow_increments(sfr, 0) - 1 + lag
            if v < h:
                h = v
        if (ie & 0x08):
            if (tmod & 3) == 3:
                if sfr[_TCON] & TCON_TR1:
                    v = base + 256 - np.int64(sfr[_TH0]) - 1 + lag
                    if v < h:
                        h = v
            elif not (tmod & 0x40) and (tmod & 0x30) != 0x30 and _timer_runs(sfr, st, 1):
                v = base + _first_overflow_increments(sfr, 1) - 1 + lag
                if v < h:
                    h = v
        t2con = sfr[_T2CON]
        if (ie & 0x20) and (t2con & T2_TR2) and not (t2con & T2_CT2) and not _t2_baud(t2con):
            count = np.int64(sfr[_TH2]) * 256 + sfr[_TL2]
            v = base + 65536 - count - 1 + lag
            if v < h:
                h = v
    st[S_HORIZON] = h
    return h


@njit(cache=True, _nrt=False)
def _raise_hold(st, raised_in, now):
    """An interrupt flag was raised in cycle `raised_in`: the interrupt system can see it only
    S_FLAG_LAG cycles later (datasheet: sampled, then polled in the next cycle)."""
    visible = raised_in + st[S_FLAG_LAG]
    if visible > now and visible > st[S_FLAG_HOLD]:
        st[S_FLAG_HOLD] = visible


@njit(cache=True, _nrt=False)
def _events(sfr, st, rxq, txq, now):
    """Process what is due at cycle `now`. Returns STOP_TX if a byte completed, else -1."""
    _sync(sfr, st, now)
    result = -1
    if st[S_TX_BUSY] and st[S_TX_DONE] <= now:
        st[S_TX_BUSY] = 0
        sfr[_SCON] |= SCON_TI
        _raise_hold(st, st[S_TX_DONE] - 1, now)
        k = st[S_TX_COUNT]
        if k < txq.shape[0]:
            txq[k, 0] = st[S_TX_BYTE]
            txq[k, 1] = st[S_TX_DONE]
            st[S_TX_COUNT] = k + 1
        result = STOP_TX
    while st[S_RX_HEAD] < st[S_RX_TAIL] and rxq[st[S_RX_HEAD], 1] <= now:
        byte = rxq[st[S_RX_HEAD], 0]
        st[S_RX_HEAD] += 1
        scon = sfr[_SCON]
        if (scon & SCON_REN) and not (scon & SCON_RI):
            sfr[_SBUF] = byte
            sfr[_SCON] = scon | SCON_RI | SCON_RB8   # RB8 = the stop bit (always 1 from the host)
            _raise_hold(st, rxq[st[S_RX_HEAD] - 1, 1] - 1, now)
        else:
            st[S_RX_LOST] += 1
    _horizon(sfr, st, rxq, now)
    return result


# ============================================================================================
# Pins, SFR access
# ============================================================================================

@njit(cache=True, _nrt=False)
def _pins_changed(sfr, st, pins, t):
    """Re-evaluate P1/P3 pin levels (latch & external level) at cycle t: INT0/INT1 flags, counter
    inputs, T2EX. Timers are synchronised first with the old levels."""
    new3 = np.int64(sfr[P3 - 0x80] & pins[3])
    new1 = np.int64(sfr[P1 - 0x80] & pins[1])
    old3 = st[S_PINS_P3]
    old1 = st[S_PINS_P1]
    if new3 == old3 and new1 == old1:
        return
    _sync(sfr, st, t)
    fall3 = old3 & ~new3
    fall1 = old1 & ~new1
    st[S_PINS_P3] = new3
    st[S_PINS_P1] = new1
    tcon = sfr[_TCON]
    if tcon & TCON_IT0:
        if fall3 & P3_INT0:
            tcon |= TCON_IE0
    elif new3 & P3_INT0:
        tcon &= ~TCON_IE0 & 0xFF
    else:
        tcon |= TCON_IE0
    if tcon & TCON_IT1:
        if fall3 & P3_INT1:
            tcon |= TCON_IE1
    elif new3 & P3_INT1:
        tcon &= ~TCON_IE1 & 0xFF
    else:
        tcon |= TCON_IE1
    sfr[_TCON] = tcon
    tmod = sfr[_TMOD]
    if (fall3 & P3_T0) and (tmod & 0x04) and _timer_runs(sfr, st, 0):
        _timer01_step(sfr, st, 0, 1, t)
    if (fall3 & P3_T1) and (tmod & 0x40) and _timer_runs(sfr, st, 1):
        _timer01_step(sfr, st, 1, 1, t)
    t2con = sfr[_T2CON]
    if (fall1 & P1_T2) and (t2con & T2_TR2) and (t2con & T2_CT2):
        _timer2_step(sfr, st, 1, t, 1)
    if (fall1 & P1_T2EX) and (t2con & T2_EXEN2):
        sfr[_T2CON] |= T2_EXF2
        if t2con & T2_CPRL2:
            sfr[_RCAP2L] = sfr[_TL2]
            sfr[_RCAP2H] = sfr[_TH2]
        elif not _t2_baud(t2con):
            sfr[_TL2] = sfr[_RCAP2L]
            sfr[_TH2] = sfr[_RCAP2H]


@njit(cache=True, _nrt=False, inline="always")
def _sfr_read(sfr, st, pins, a, t):
    """Read SFR a (0x80-0xFF) as an instruction operand (port pins, not latches)."""
    i = a - 0x80
    kind = SFR_KIND[i]
    if kind == K_PLAIN:
        return np.int64(sfr[i])
    if kind == K_PORT:
        return np.int64(sfr[i] & pins[i >> 4])
    if kind == K_PSW:
        return np.int64((sfr[i] & 0xFE) | PARITY[sfr[_ACC]])
    if kind == K_TIMER:
        _sync_call(sfr, st, t)
    return np.int64(sfr[i])


@njit(cache=True, _nrt=False, inline="always")
def _sfr_read_latch(sfr, st, pins, a, t):
    """Read SFR a for a read-modify-write instruction: ports give their latch."""
    i = a - 0x80
    kind = SFR_KIND[i]
    if kind == K_PSW:
        return np.int64((sfr[i] & 0xFE) | PARITY[sfr[_ACC]])
    if kind == K_TIMER:
        _sync_call(sfr, st, t)
    return np.int64(sfr[i])


@njit(cache=True, _nrt=False, inline="always")
def _sfr_write(sfr, st, pins, watch, rxq, a, v, t):
    """Write SFR a (0x80-0xFF). Returns W_* flags for the run loop."""
    i = a - 0x80
    kind = SFR_KIND[i]
    if kind == K_PLAIN or kind == K_PSW:
        sfr[i] = v
        return 0
    return _sfr_write_special(sfr, st, pins, watch, rxq, a, v, t)


@njit(cache=True, _nrt=False)
def _sync_call(sfr, st, t):
    _sync(sfr, st, t)


@njit(cache=True, _nrt=False)
def _sfr_write_special(sfr, st, pins, watch, rxq, a, v, t):
    i = a - 0x80
    kind = SFR_KIND[i]
    if kind == K_PORT:
        port = i >> 4
        old = sfr[i]
        sfr[i] = v
        r = 0
        if (old ^ v) & watch[port]:
            r = W_PORT_STOP
        if port == 1 or port == 3:
            _pins_changed(sfr, st, pins, t)
            r |= W_RELOAD
        return r
    if kind == K_TIMER:
        _sync(sfr, st, t)
        old = sfr[i]
        sfr[i] = v
        if (i == _TCON and (v & ~old & (TCON_TF1 | TCON_TF0 | TCON_IE1 | TCON_IE0))) or \
                (i == _T2CON and (v & ~old & (T2_TF2 | T2_EXF2))):
            _raise_hold(st, t - 1, t)      # software raised an interrupt flag
        if i == _TCON:
            # level-triggered external interrupts follow their pin whatever software writes
            p3 = st[S_PINS_P3]
            if not (v & TCON_IT0) and not (p3 & P3_INT0):
                sfr[_TCON] |= TCON_IE0
            if not (v & TCON_IT1) and not (p3 & P3_INT1):
                sfr[_TCON] |= TCON_IE1
        _horizon(sfr, st, rxq, t)
        return W_RELOAD
    if kind == K_SCON:
        if v & ~sfr[i] & (SCON_TI | SCON_RI):
            _raise_hold(st, t - 1, t)
        sfr[i] = v
        _horizon(sfr, st, rxq, t)
        return W_RELOAD
    if kind == K_SBUF:
        # SBUF reads give the receive buffer (kept in sfr[]); a write starts a transmission.
        frame = _frame_cycles(sfr, True)
        st[S_TX_BYTE] = v
        st[S_TX_BUSY] = 1
        st[S_TX_DONE] = t + frame if frame > 0 else NO_LIMIT
        _horizon(sfr, st, rxq, t)
        return W_RELOAD
    if kind == K_IEIP:
        _sync(sfr, st, t)
        sfr[i] = v
        if st[S_IE_WRITE_BLOCKS]:
            st[S_IRQ_SKIP] = IRQ_SKIP_AFTER_THIS   # the run loop turns it into "after the next instruction"
        _horizon(sfr, st, rxq, t)
        return W_RELOAD
    if kind == K_PCON:
        sfr[i] = v
        if v & PCON_PD:
            st[S_CPU_STATE] = CPU_PD
            return W_SLEEP | W_RELOAD
        if v & PCON_IDL:
            st[S_CPU_STATE] = CPU_IDLE
            return W_SLEEP | W_RELOAD
        return 0
    sfr[i] = v
    return 0


# ============================================================================================
# Interrupts
# ============================================================================================

@njit(cache=True, _nrt=False)
def _pick_interrupt(sfr, st):
    """Index (0..5) of the interrupt to take now, or -1."""
    ie = sfr[_IE]
    if not (ie & IE_EA):
        return -1
    tcon = sfr[_TCON]
    scon = sfr[_SCON]
    t2con = sfr[_T2CON]
    pending = 0
    if tcon & TCON_IE0:
        pending |= 0x01
    if tcon & TCON_TF0:
        pending |= 0x02
    if tcon & TCON_IE1:
        pending |= 0x04
    if tcon & TCON_TF1:
        pending |= 0x08
    if scon & (SCON_RI | SCON_TI):
        pending |= 0x10
    if t2con & (T2_TF2 | T2_EXF2):
        pending |= 0x20
    pending &= ie & 0x3F
    if pending == 0:
        return -1
    active = st[S_IRQ_ACTIVE]
    if active & 2:
        return -1
    ip = sfr[_IP]
    high = pending & ip
    if high:
        sel = high
    elif active & 1:
        return -1
    else:
        sel = pending
    for k in range(6):
        if sel & (1 << k):
            return k
    return -1


# ============================================================================================
# The run loop
# ============================================================================================

# Handler numbers (emulator/opcodes.py HANDLER): the run loop's single switch.
H_NOP = handler_id("NOP")
H_AJMP = handler_id("AJMP", "addr11")
H_LJMP = handler_id("LJMP", "addr16")
H_RR = handler_id("RR", "A")
H_INC_A = handler_id("INC", "A")
H_INC_DIR = handler_id("INC", "dir")
H_INC_IR = handler_id("INC", "@Ri")
H_INC_RN = handler_id("INC", "Rn")
H_JBC = handler_id("JBC", "bit", "rel")
H_ACALL = handler_id("ACALL", "addr11")
H_LCALL = handler_id("LCALL", "addr16")
H_RRC = handler_id("RRC", "A")
H_DEC_A = handler_id("DEC", "A")
H_DEC_DIR = handler_id("DEC", "dir")
H_DEC_IR = handler_id("DEC", "@Ri")
H_DEC_RN = handler_id("DEC", "Rn")
H_JB = handler_id("JB", "bit", "rel")
H_RET = handler_id("RET")
H_RL = handler_id("RL", "A")
H_ADD_IMM = handler_id("ADD", "A", "#imm")
H_ADD_DIR = handler_id("ADD", "A", "dir")
H_ADD_IR = handler_id("ADD", "A", "@Ri")
H_ADD_RN = handler_id("ADD", "A", "Rn")
H_JNB = handler_id("JNB", "bit", "rel")
H_RETI = handler_id("RETI")
H_RLC = handler_id("RLC", "A")
H_ADDC_IMM = handler_id("ADDC", "A", "#imm")
H_ADDC_DIR = handler_id("ADDC", "A", "dir")
H_ADDC_IR = handler_id("ADDC", "A", "@Ri")
H_ADDC_RN = handler_id("ADDC", "A", "Rn")
H_JC = handler_id("JC", "rel")
H_ORL_DIR_A = handler_id("ORL", "dir", "A")
H_ORL_DIR_IMM = handler_id("ORL", "dir", "#imm")
H_ORL_IMM = handler_id("ORL", "A", "#imm")
H_ORL_DIR = handler_id("ORL", "A", "dir")
H_ORL_IR = handler_id("ORL", "A", "@Ri")
H_ORL_RN = handler_id("ORL", "A", "Rn")
H_JNC = handler_id("JNC", "rel")
H_ANL_DIR_A = handler_id("ANL", "dir", "A")
H_ANL_DIR_IMM = handler_id("ANL", "dir", "#imm")
H_ANL_IMM = handler_id("ANL", "A", "#imm")
H_ANL_DIR = handler_id("ANL", "A", "dir")
H_ANL_IR = handler_id("ANL", "A", "@Ri")
H_ANL_RN = handler_id("ANL", "A", "Rn")
H_JZ = handler_id("JZ", "rel")
H_XRL_DIR_A = handler_id("XRL", "dir", "A")
H_XRL_DIR_IMM = handler_id("XRL", "dir", "#imm")
H_XRL_IMM = handler_id("XRL", "A", "#imm")
H_XRL_DIR = handler_id("XRL", "A", "dir")
H_XRL_IR = handler_id("XRL", "A", "@Ri")
H_XRL_RN = handler_id("XRL", "A", "Rn")
H_JNZ = handler_id("JNZ", "rel")
H_ORL_C_BIT = handler_id("ORL", "C", "bit")
H_JMP_A_DPTR = handler_id("JMP", "@A+DPTR")
H_MOV_A_IMM = handler_id("MOV", "A", "#imm")
H_MOV_DIR_IMM = handler_id("MOV", "dir", "#imm")
H_MOV_IR_IMM = handler_id("MOV", "@Ri", "#imm")
H_MOV_RN_IMM = handler_id("MOV", "Rn", "#imm")
H_SJMP = handler_id("SJMP", "rel")
H_ANL_C_BIT = handler_id("ANL", "C", "bit")
H_MOVC_PC = handler_id("MOVC", "A", "@A+PC")
H_DIV = handler_id("DIV", "AB")
H_MOV_DIR_DIR = handler_id("MOV", "dir", "dir")
H_MOV_DIR_IR = handler_id("MOV", "dir", "@Ri")
H_MOV_DIR_RN = handler_id("MOV", "dir", "Rn")
H_MOV_DPTR = handler_id("MOV", "DPTR", "#imm16")
H_MOV_BIT_C = handler_id("MOV", "bit", "C")
H_MOVC_DPTR = handler_id("MOVC", "A", "@A+DPTR")
H_SUBB_IMM = handler_id("SUBB", "A", "#imm")
H_SUBB_DIR = handler_id("SUBB", "A", "dir")
H_SUBB_IR = handler_id("SUBB", "A", "@Ri")
H_SUBB_RN = handler_id("SUBB", "A", "Rn")
H_ORL_C_NBIT = handler_id("ORL", "C", "/bit")
H_MOV_C_BIT = handler_id("MOV", "C", "bit")
H_INC_DPTR = handler_id("INC", "DPTR")
H_MUL = handler_id("MUL", "AB")
H_MOV_IR_DIR = handler_id("MOV", "@Ri", "dir")
H_MOV_RN_DIR = handler_id("MOV", "Rn", "dir")
H_ANL_C_NBIT = handler_id("ANL", "C", "/bit")
H_CPL_BIT = handler_id("CPL", "bit")
H_CPL_C = handler_id("CPL", "C")
H_CJNE_A_IMM = handler_id("CJNE", "A", "#imm", "rel")
H_CJNE_A_DIR = handler_id("CJNE", "A", "dir", "rel")
H_CJNE_IR_IMM = handler_id("CJNE", "@Ri", "#imm", "rel")
H_CJNE_RN_IMM = handler_id("CJNE", "Rn", "#imm", "rel")
H_PUSH = handler_id("PUSH", "dir")
H_CLR_BIT = handler_id("CLR", "bit")
H_CLR_C = handler_id("CLR", "C")
H_SWAP = handler_id("SWAP", "A")
H_XCH_DIR = handler_id("XCH", "A", "dir")
H_XCH_IR = handler_id("XCH", "A", "@Ri")
H_XCH_RN = handler_id("XCH", "A", "Rn")
H_POP = handler_id("POP", "dir")
H_SETB_BIT = handler_id("SETB", "bit")
H_SETB_C = handler_id("SETB", "C")
H_DA = handler_id("DA", "A")
H_DJNZ_DIR = handler_id("DJNZ", "dir", "rel")
H_XCHD = handler_id("XCHD", "A", "@Ri")
H_DJNZ_RN = handler_id("DJNZ", "Rn", "rel")
H_MOVX_A_DPTR = handler_id("MOVX", "A", "@DPTR")
H_MOVX_A_IR = handler_id("MOVX", "A", "@Ri")
H_CLR_A = handler_id("CLR", "A")
H_MOV_A_DIR = handler_id("MOV", "A", "dir")
H_MOV_A_IR = handler_id("MOV", "A", "@Ri")
H_MOV_A_RN = handler_id("MOV", "A", "Rn")
H_MOVX_DPTR_A = handler_id("MOVX", "@DPTR", "A")
H_MOVX_IR_A = handler_id("MOVX", "@Ri", "A")
H_CPL_A = handler_id("CPL", "A")
H_MOV_DIR_A = handler_id("MOV", "dir", "A")
H_MOV_IR_A = handler_id("MOV", "@Ri", "A")
H_MOV_RN_A = handler_id("MOV", "Rn", "A")


@njit(cache=True, _nrt=False, inline="always")
def _rd(iram, sfr, st, pins, d, t):
    """Direct-address operand read (internal RAM below 0x80, SFR above; ports read their pins)."""
    if d < 0x80:
        return np.int64(iram[d])
    return _sfr_read(sfr, st, pins, d, t)


@njit(cache=True, _nrt=False, inline="always")
def _rd_latch(iram, sfr, st, pins, d, t):
    """Direct-address read for read-modify-write instructions (ports read their latch)."""
    if d < 0x80:
        return np.int64(iram[d])
    return _sfr_read_latch(sfr, st, pins, d, t)


@njit(cache=True, _nrt=False, inline="always")
def _wr(iram, sfr, st, pins, watch, rxq, d, v, t):
    """Direct-address write; returns the SFR write flags (W_*)."""
    if d < 0x80:
        iram[d] = v
        return 0
    return _sfr_write(sfr, st, pins, watch, rxq, d, v, t)


@njit(cache=True, _nrt=False)
def _add(a, b, c, psw):
    """A + b + c: (result, PSW with CY, AC, OV)."""
    s = a + b + c
    r = s & 0xFF
    psw &= 0x3B
    if s > 0xFF:
        psw |= PSW_CY
    if (a & 0xF) + (b & 0xF) + c > 0xF:
        psw |= PSW_AC
    if (a ^ r) & (b ^ r) & 0x80:
        psw |= PSW_OV
    return r, psw


@njit(cache=True, _nrt=False)
def _sub(a, b, c, psw):
    """A - b - c (SUBB): (result, PSW with CY, AC, OV)."""
    s = a - b - c
    r = s & 0xFF
    psw &= 0x3B
    if s < 0:
        psw |= PSW_CY
    if (a & 0xF) - (b & 0xF) - c < 0:
        psw |= PSW_AC
    if (a ^ b) & (a ^ r) & 0x80:
        psw |= PSW_OV
    return r, psw


@njit(cache=True, _nrt=False)
def _bit_op(v, m, op_kind):
    if op_kind == 0:
        return v ^ m          # CPL
    if op_kind == 1:
        return v & ~m & 0xFF  # CLR
    return v | m              # SETB


@njit(cache=True, _nrt=False)
def _enter_interrupt(iram, sfr, st, pc, k):
    """Vector to interrupt k: clear the flags the hardware clears, push PC, raise the level."""
    tcon = sfr[_TCON]
    if k == 1:
        tcon &= ~TCON_TF0 & 0xFF
    elif k == 3:
        tcon &= ~TCON_TF1 & 0xFF
    elif k == 0 and (tcon & TCON_IT0):
        tcon &= ~TCON_IE0 & 0xFF
    elif k == 2 and (tcon & TCON_IT1):
        tcon &= ~TCON_IE1 & 0xFF
    sfr[_TCON] = tcon
    if st[S_CPU_STATE] == CPU_IDLE:
        st[S_CPU_STATE] = CPU_RUN
        sfr[_PCON] &= ~PCON_IDL & 0xFF
    sp = (sfr[_SP] + 1) & 0xFF
    iram[sp] = pc & 0xFF
    sp = (sp + 1) & 0xFF
    iram[sp] = (pc >> 8) & 0xFF
    sfr[_SP] = sp
    if sp > st[S_MAX_SP]:
        st[S_MAX_SP] = sp
    st[S_IRQ_ACTIVE] |= 2 if (sfr[_IP] >> k) & 1 else 1
    return VECTORS[k]


@njit(cache=True, _nrt=False)
def _run(code, iram, sfr, xram, pins, watch, st, cyc, handler, rxq, txq, max_instr, until):
    pc = st[S_PC]
    cycles = st[S_CYCLES]
    instr = st[S_INSTR]
    xsize = xram.shape[0]
    st[S_UNTIL] = until
    _pins_changed(sfr, st, pins, cycles)
    horizon = _horizon(sfr, st, rxq, cycles)
    irq_check = True
    awake = st[S_CPU_STATE] == CPU_RUN
    reason = STOP_LIMIT
    while True:
        if cycles >= horizon:
            # events due now first (a byte that arrived, one that finished), then the cycle limit
            r = _events(sfr, st, rxq, txq, cycles)
            horizon = st[S_HORIZON]
            irq_check = True
            if r >= 0:
                reason = r
                break
            if cycles >= until:
                reason = STOP_CYCLE
                break
        if not awake and st[S_CPU_STATE] == CPU_PD:
            # power-down: only RST ends it (AT89C52), no interrupt is taken
            _sync(sfr, st, cycles)
            reason = STOP_POWERDOWN
            break
        if irq_check and instr >= st[S_IRQ_SKIP] and cycles >= st[S_FLAG_HOLD]:
            k = _pick_interrupt(sfr, st)
            if k < 0:
                irq_check = False
            else:
                pc = _enter_interrupt(iram, sfr, st, pc, k)
                cycles += st[S_ENTRY_CYCLES]
                st[S_IRQ_SKIP] = instr + 1    # one instruction of the handler runs first
                awake = True
                continue
        if not awake:
            # idle: nothing executes until the next event
            if horizon >= NO_LIMIT:
                reason = STOP_CYCLE   # nothing can ever wake it and no cycle limit: do not jump to 2^62
                break
            if st[S_IDLE_STEP]:
                cycles += 1
            else:
                cycles = horizon
            continue
        if instr >= max_instr:
            break

        op = code[pc]
        h = handler[op]
        t = cycles + 1            # when this instruction's SFR accesses happen
        w = 0                     # SFR write flags
        p1 = (pc + 1) & 0xFFFF
        p2 = (pc + 2) & 0xFFFF
        if h == H_NOP:
            pc += 1
        elif h == H_AJMP:
            pc = ((pc + 2) & 0xF800) | ((op & 0xE0) << 3) | code[p1]
        elif h == H_LJMP:
            pc = np.int64(code[p1]) * 256 + code[p2]
        elif h == H_RR:
            a = sfr[_ACC]
            sfr[_ACC] = ((a >> 1) | (a << 7)) & 0xFF
            pc += 1
        elif h == H_INC_A:
            sfr[_ACC] = (sfr[_ACC] + 1) & 0xFF
            pc += 1
        elif h == H_INC_DIR:
            d = code[p1]
            w = _wr(iram, sfr, st, pins, watch, rxq, d, (_rd_latch(iram, sfr, st, pins, d, t) + 1) & 0xFF, t)
            pc += 2
        elif h == H_INC_IR:
            ra = iram[(sfr[_PSW] & 0x18) + (op & 1)]
            iram[ra] = (iram[ra] + 1) & 0xFF
            pc += 1
        elif h == H_INC_RN:
            ra = (sfr[_PSW] & 0x18) + (op & 7)
            iram[ra] = (iram[ra] + 1) & 0xFF
            pc += 1
        elif h == H_JBC:
            bit = code[p1]
            rel = np.int64(code[p2])
            m = 1 << (bit & 7)
            ba = 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8
            v = _rd_latch(iram, sfr, st, pins, ba, t)
            pc += 3
            if v & m:
                w = _wr(iram, sfr, st, pins, watch, rxq, ba, v & ~m & 0xFF, t)
                pc += rel - ((rel & 0x80) << 1)
        elif h == H_ACALL or h == H_LCALL:
            if h == H_ACALL:
                target = ((pc + 2) & 0xF800) | ((op & 0xE0) << 3) | code[p1]
                ret = (pc + 2) & 0xFFFF
            else:
                target = np.int64(code[p1]) * 256 + code[p2]
                ret = (pc + 3) & 0xFFFF
            sp = (sfr[_SP] + 1) & 0xFF
            iram[sp] = ret & 0xFF
            sp = (sp + 1) & 0xFF
            iram[sp] = ret >> 8
            sfr[_SP] = sp
            if sp > st[S_MAX_SP]:
                st[S_MAX_SP] = sp
            pc = target
        elif h == H_RRC:
            a = sfr[_ACC]
            psw = sfr[_PSW]
            c = 0x80 if (psw & PSW_CY) else 0
            sfr[_PSW] = (psw | PSW_CY) if (a & 1) else (psw & ~PSW_CY & 0xFF)
            sfr[_ACC] = (a >> 1) | c
            pc += 1
        elif h == H_DEC_A:
            sfr[_ACC] = (sfr[_ACC] - 1) & 0xFF
            pc += 1
        elif h == H_DEC_DIR:
            d = code[p1]
            w = _wr(iram, sfr, st, pins, watch, rxq, d, (_rd_latch(iram, sfr, st, pins, d, t) - 1) & 0xFF, t)
            pc += 2
        elif h == H_DEC_IR:
            ra = iram[(sfr[_PSW] & 0x18) + (op & 1)]
            iram[ra] = (iram[ra] - 1) & 0xFF
            pc += 1
        elif h == H_DEC_RN:
            ra = (sfr[_PSW] & 0x18) + (op & 7)
            iram[ra] = (iram[ra] - 1) & 0xFF
            pc += 1
        elif h == H_JB or h == H_JNB:
            bit = code[p1]
            rel = np.int64(code[p2])
            v = _rd(iram, sfr, st, pins, 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8, t)
            pc += 3
            if ((v >> (bit & 7)) & 1) == (1 if h == H_JB else 0):
                pc += rel - ((rel & 0x80) << 1)
        elif h == H_RET or h == H_RETI:
            sp = sfr[_SP]
            hi8 = np.int64(iram[sp])
            sp = (sp - 1) & 0xFF
            lo8 = np.int64(iram[sp])
            sfr[_SP] = (sp - 1) & 0xFF
            pc = hi8 * 256 + lo8
            if h == H_RETI:
                act = st[S_IRQ_ACTIVE]
                st[S_IRQ_ACTIVE] = act & 1 if act & 2 else 0
                st[S_IRQ_SKIP] = instr + 2    # counts after RETI itself and one more instruction
                irq_check = True
        elif h == H_RL:
            a = sfr[_ACC]
            sfr[_ACC] = ((a << 1) | (a >> 7)) & 0xFF
            pc += 1
        elif h == H_ADD_IMM:
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), np.int64(code[p1]), 0, sfr[_PSW])
            pc += 2
        elif h == H_ADD_DIR:
            b = _rd(iram, sfr, st, pins, code[p1], t)
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), b, 0, sfr[_PSW])
            pc += 2
        elif h == H_ADD_IR:
            b = np.int64(iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]])
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), b, 0, sfr[_PSW])
            pc += 1
        elif h == H_ADD_RN:
            b = np.int64(iram[(sfr[_PSW] & 0x18) + (op & 7)])
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), b, 0, sfr[_PSW])
            pc += 1
        elif h == H_RLC:
            a = sfr[_ACC]
            psw = sfr[_PSW]
            c = 1 if (psw & PSW_CY) else 0
            sfr[_PSW] = (psw | PSW_CY) if (a & 0x80) else (psw & ~PSW_CY & 0xFF)
            sfr[_ACC] = ((a << 1) | c) & 0xFF
            pc += 1
        elif h == H_ADDC_IMM:
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), np.int64(code[p1]), (psw >> 7) & 1, psw)
            pc += 2
        elif h == H_ADDC_DIR:
            b = _rd(iram, sfr, st, pins, code[p1], t)
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), b, (psw >> 7) & 1, psw)
            pc += 2
        elif h == H_ADDC_IR:
            b = np.int64(iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]])
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), b, (psw >> 7) & 1, psw)
            pc += 1
        elif h == H_ADDC_RN:
            b = np.int64(iram[(sfr[_PSW] & 0x18) + (op & 7)])
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _add(np.int64(sfr[_ACC]), b, (psw >> 7) & 1, psw)
            pc += 1
        elif h == H_JC or h == H_JNC or h == H_JZ or h == H_JNZ or h == H_SJMP:
            rel = np.int64(code[p1])
            pc += 2
            if h == H_JC:
                take = (sfr[_PSW] & PSW_CY) != 0
            elif h == H_JNC:
                take = (sfr[_PSW] & PSW_CY) == 0
            elif h == H_JZ:
                take = sfr[_ACC] == 0
            elif h == H_JNZ:
                take = sfr[_ACC] != 0
            else:
                take = True
            if take:
                pc += rel - ((rel & 0x80) << 1)
        elif h == H_ORL_DIR_A or h == H_ANL_DIR_A or h == H_XRL_DIR_A:
            d = code[p1]
            v = _rd_latch(iram, sfr, st, pins, d, t)
            a = sfr[_ACC]
            if h == H_ORL_DIR_A:
                v |= a
            elif h == H_ANL_DIR_A:
                v &= a
            else:
                v ^= a
            w = _wr(iram, sfr, st, pins, watch, rxq, d, v, t)
            pc += 2
        elif h == H_ORL_DIR_IMM or h == H_ANL_DIR_IMM or h == H_XRL_DIR_IMM:
            d = code[p1]
            v = _rd_latch(iram, sfr, st, pins, d, t)
            imm = code[p2]
            if h == H_ORL_DIR_IMM:
                v |= imm
            elif h == H_ANL_DIR_IMM:
                v &= imm
            else:
                v ^= imm
            w = _wr(iram, sfr, st, pins, watch, rxq, d, v, t)
            pc += 3
        elif h == H_ORL_IMM:
            sfr[_ACC] |= code[p1]
            pc += 2
        elif h == H_ORL_DIR:
            sfr[_ACC] |= _rd(iram, sfr, st, pins, code[p1], t)
            pc += 2
        elif h == H_ORL_IR:
            sfr[_ACC] |= iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]]
            pc += 1
        elif h == H_ORL_RN:
            sfr[_ACC] |= iram[(sfr[_PSW] & 0x18) + (op & 7)]
            pc += 1
        elif h == H_ANL_IMM:
            sfr[_ACC] &= code[p1]
            pc += 2
        elif h == H_ANL_DIR:
            sfr[_ACC] &= _rd(iram, sfr, st, pins, code[p1], t)
            pc += 2
        elif h == H_ANL_IR:
            sfr[_ACC] &= iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]]
            pc += 1
        elif h == H_ANL_RN:
            sfr[_ACC] &= iram[(sfr[_PSW] & 0x18) + (op & 7)]
            pc += 1
        elif h == H_XRL_IMM:
            sfr[_ACC] ^= code[p1]
            pc += 2
        elif h == H_XRL_DIR:
            sfr[_ACC] ^= _rd(iram, sfr, st, pins, code[p1], t)
            pc += 2
        elif h == H_XRL_IR:
            sfr[_ACC] ^= iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]]
            pc += 1
        elif h == H_XRL_RN:
            sfr[_ACC] ^= iram[(sfr[_PSW] & 0x18) + (op & 7)]
            pc += 1
        elif h == H_ORL_C_BIT or h == H_ANL_C_BIT or h == H_ORL_C_NBIT or h == H_ANL_C_NBIT:
            bit = code[p1]
            v = _rd(iram, sfr, st, pins, 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8, t)
            b1 = (v >> (bit & 7)) & 1
            if h == H_ORL_C_NBIT or h == H_ANL_C_NBIT:
                b1 ^= 1
            if h == H_ORL_C_BIT or h == H_ORL_C_NBIT:
                if b1:
                    sfr[_PSW] |= PSW_CY
            elif not b1:
                sfr[_PSW] &= ~PSW_CY & 0xFF
            pc += 2
        elif h == H_JMP_A_DPTR:
            pc = (np.int64(sfr[_DPH]) * 256 + sfr[_DPL] + sfr[_ACC]) & 0xFFFF
        elif h == H_MOV_A_IMM:
            sfr[_ACC] = code[p1]
            pc += 2
        elif h == H_MOV_DIR_IMM:
            w = _wr(iram, sfr, st, pins, watch, rxq, code[p1], code[p2], t)
            pc += 3
        elif h == H_MOV_IR_IMM:
            iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]] = code[p1]
            pc += 2
        elif h == H_MOV_RN_IMM:
            iram[(sfr[_PSW] & 0x18) + (op & 7)] = code[p1]
            pc += 2
        elif h == H_MOVC_PC:
            sfr[_ACC] = code[(pc + 1 + sfr[_ACC]) & 0xFFFF]
            pc += 1
        elif h == H_DIV:
            a = np.int64(sfr[_ACC])
            b = np.int64(sfr[_B])
            psw = sfr[_PSW] & 0x7B
            if b == 0:
                psw |= PSW_OV   # A and B are left unchanged
            else:
                sfr[_ACC] = a // b
                sfr[_B] = a % b
            sfr[_PSW] = psw
            pc += 1
        elif h == H_MOV_DIR_DIR:   # source byte first
            v = _rd(iram, sfr, st, pins, code[p1], t)
            w = _wr(iram, sfr, st, pins, watch, rxq, code[p2], v, t)
            pc += 3
        elif h == H_MOV_DIR_IR:
            v = iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]]
            w = _wr(iram, sfr, st, pins, watch, rxq, code[p1], v, t)
            pc += 2
        elif h == H_MOV_DIR_RN:
            v = iram[(sfr[_PSW] & 0x18) + (op & 7)]
            w = _wr(iram, sfr, st, pins, watch, rxq, code[p1], v, t)
            pc += 2
        elif h == H_MOV_DPTR:
            sfr[_DPH] = code[p1]
            sfr[_DPL] = code[p2]
            pc += 3
        elif h == H_MOV_BIT_C:   # read-modify-write
            bit = code[p1]
            m = 1 << (bit & 7)
            ba = 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8
            v = _rd_latch(iram, sfr, st, pins, ba, t)
            v = (v | m) if (sfr[_PSW] & PSW_CY) else (v & ~m & 0xFF)
            w = _wr(iram, sfr, st, pins, watch, rxq, ba, v, t)
            pc += 2
        elif h == H_MOVC_DPTR:
            sfr[_ACC] = code[(np.int64(sfr[_DPH]) * 256 + sfr[_DPL] + sfr[_ACC]) & 0xFFFF]
            pc += 1
        elif h == H_SUBB_IMM:
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _sub(np.int64(sfr[_ACC]), np.int64(code[p1]), (psw >> 7) & 1, psw)
            pc += 2
        elif h == H_SUBB_DIR:
            b = _rd(iram, sfr, st, pins, code[p1], t)
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _sub(np.int64(sfr[_ACC]), b, (psw >> 7) & 1, psw)
            pc += 2
        elif h == H_SUBB_IR:
            b = np.int64(iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]])
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _sub(np.int64(sfr[_ACC]), b, (psw >> 7) & 1, psw)
            pc += 1
        elif h == H_SUBB_RN:
            b = np.int64(iram[(sfr[_PSW] & 0x18) + (op & 7)])
            psw = sfr[_PSW]
            sfr[_ACC], sfr[_PSW] = _sub(np.int64(sfr[_ACC]), b, (psw >> 7) & 1, psw)
            pc += 1
        elif h == H_MOV_C_BIT:
            bit = code[p1]
            v = _rd(iram, sfr, st, pins, 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8, t)
            if (v >> (bit & 7)) & 1:
                sfr[_PSW] |= PSW_CY
            else:
                sfr[_PSW] &= ~PSW_CY & 0xFF
            pc += 2
        elif h == H_INC_DPTR:
            dp = (np.int64(sfr[_DPH]) * 256 + sfr[_DPL] + 1) & 0xFFFF
            sfr[_DPH] = dp >> 8
            sfr[_DPL] = dp & 0xFF
            pc += 1
        elif h == H_MUL:
            prod = np.int64(sfr[_ACC]) * np.int64(sfr[_B])
            sfr[_ACC] = prod & 0xFF
            sfr[_B] = prod >> 8
            sfr[_PSW] = (sfr[_PSW] & 0x7B) | (PSW_OV if prod > 0xFF else 0)
            pc += 1
        elif h == H_MOV_IR_DIR:
            ra = iram[(sfr[_PSW] & 0x18) + (op & 1)]
            iram[ra] = _rd(iram, sfr, st, pins, code[p1], t)
            pc += 2
        elif h == H_MOV_RN_DIR:
            iram[(sfr[_PSW] & 0x18) + (op & 7)] = _rd(iram, sfr, st, pins, code[p1], t)
            pc += 2
        elif h == H_CPL_BIT or h == H_CLR_BIT or h == H_SETB_BIT:   # read-modify-write
            bit = code[p1]
            ba = 0x20 + (bit >> 3) if bit < 0x80 else bit & 0xF8
            v = _rd_latch(iram, sfr, st, pins, ba, t)
            kind = 0 if h == H_CPL_BIT else (1 if h == H_CLR_BIT else 2)
            w = _wr(iram, sfr, st, pins, watch, rxq, ba, _bit_op(v, 1 << (bit & 7), kind), t)
            pc += 2
        elif h == H_CPL_C:
            sfr[_PSW] ^= PSW_CY
            pc += 1
        elif h == H_CJNE_A_IMM or h == H_CJNE_A_DIR or h == H_CJNE_IR_IMM or h == H_CJNE_RN_IMM:
            if h == H_CJNE_A_IMM:
                x = np.int64(sfr[_ACC])
                y = np.int64(code[p1])
            elif h == H_CJNE_A_DIR:
                y = _rd(iram, sfr, st, pins, code[p1], t)
                x = np.int64(sfr[_ACC])
            elif h == H_CJNE_IR_IMM:
                x = np.int64(iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]])
                y = np.int64(code[p1])
            else:
                x = np.int64(iram[(sfr[_PSW] & 0x18) + (op & 7)])
                y = np.int64(code[p1])
            rel = np.int64(code[p2])
            if x < y:
                sfr[_PSW] |= PSW_CY
            else:
                sfr[_PSW] &= ~PSW_CY & 0xFF
            pc += 3
            if x != y:
                pc += rel - ((rel & 0x80) << 1)
        elif h == H_PUSH:   # SP is incremented before the operand is read (PUSH SP pushes SP+1, as uCsim)
            sp = (sfr[_SP] + 1) & 0xFF
            sfr[_SP] = sp
            iram[sp] = _rd(iram, sfr, st, pins, code[p1], t)
            if sp > st[S_MAX_SP]:
                st[S_MAX_SP] = sp
            pc += 2
        elif h == H_CLR_C:
            sfr[_PSW] &= ~PSW_CY & 0xFF
            pc += 1
        elif h == H_SWAP:
            a = sfr[_ACC]
            sfr[_ACC] = ((a << 4) | (a >> 4)) & 0xFF
            pc += 1
        elif h == H_XCH_DIR:
            d = code[p1]
            a = sfr[_ACC]
            v = _rd(iram, sfr, st, pins, d, t)
            w = _wr(iram, sfr, st, pins, watch, rxq, d, a, t)
            if d != ACC:
                sfr[_ACC] = v
            pc += 2
        elif h == H_XCH_IR or h == H_XCH_RN:
            rb = sfr[_PSW] & 0x18
            ra = iram[rb + (op & 1)] if h == H_XCH_IR else rb + (op & 7)
            v = iram[ra]
            iram[ra] = sfr[_ACC]
            sfr[_ACC] = v
            pc += 1
        elif h == H_POP:
            sp = sfr[_SP]
            v = iram[sp]
            sfr[_SP] = (sp - 1) & 0xFF
            w = _wr(iram, sfr, st, pins, watch, rxq, code[p1], v, t)
            pc += 2
        elif h == H_SETB_C:
            sfr[_PSW] |= PSW_CY
            pc += 1
        elif h == H_DA:
            a = np.int64(sfr[_ACC])
            psw = sfr[_PSW]
            if (a & 0x0F) > 9 or (psw & PSW_AC):
                a += 0x06
                if a > 0xFF:
                    psw |= PSW_CY
                a &= 0xFF
            if (a >> 4) > 9 or (psw & PSW_CY):
                a += 0x60
                if a > 0xFF:
                    psw |= PSW_CY
                a &= 0xFF
            sfr[_PSW] = psw
            sfr[_ACC] = a
            pc += 1
        elif h == H_DJNZ_DIR:   # read-modify-write
            d = code[p1]
            rel = np.int64(code[p2])
            v = (_rd_latch(iram, sfr, st, pins, d, t) - 1) & 0xFF
            w = _wr(iram, sfr, st, pins, watch, rxq, d, v, t)
            pc += 3
            if v != 0:
                pc += rel - ((rel & 0x80) << 1)
        elif h == H_XCHD:
            ra = iram[(sfr[_PSW] & 0x18) + (op & 1)]
            v = iram[ra]
            a = sfr[_ACC]
            iram[ra] = (v & 0xF0) | (a & 0x0F)
            sfr[_ACC] = (a & 0xF0) | (v & 0x0F)
            pc += 1
        elif h == H_DJNZ_RN:
            ra = (sfr[_PSW] & 0x18) + (op & 7)
            v = (iram[ra] - 1) & 0xFF
            iram[ra] = v
            rel = np.int64(code[p1])
            pc += 2
            if v != 0:
                pc += rel - ((rel & 0x80) << 1)
        elif h == H_MOVX_A_DPTR:
            xa = np.int64(sfr[_DPH]) * 256 + sfr[_DPL]
            sfr[_ACC] = xram[xa] if xa < xsize else UNMAPPED_READ
            pc += 1
        elif h == H_MOVX_A_IR:   # high address byte from the P2 latch
            xa = np.int64(sfr[_P2]) * 256 + iram[(sfr[_PSW] & 0x18) + (op & 1)]
            sfr[_ACC] = xram[xa] if xa < xsize else UNMAPPED_READ
            pc += 1
        elif h == H_CLR_A:
            sfr[_ACC] = 0
            pc += 1
        elif h == H_MOV_A_DIR:
            sfr[_ACC] = _rd(iram, sfr, st, pins, code[p1], t)
            pc += 2
        elif h == H_MOV_A_IR:
            sfr[_ACC] = iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]]
            pc += 1
        elif h == H_MOV_A_RN:
            sfr[_ACC] = iram[(sfr[_PSW] & 0x18) + (op & 7)]
            pc += 1
        elif h == H_MOVX_DPTR_A:
            xa = np.int64(sfr[_DPH]) * 256 + sfr[_DPL]
            if xa < xsize:
                xram[xa] = sfr[_ACC]
            pc += 1
        elif h == H_MOVX_IR_A:
            xa = np.int64(sfr[_P2]) * 256 + iram[(sfr[_PSW] & 0x18) + (op & 1)]
            if xa < xsize:
                xram[xa] = sfr[_ACC]
            pc += 1
        elif h == H_CPL_A:
            sfr[_ACC] = ~sfr[_ACC] & 0xFF
            pc += 1
        elif h == H_MOV_DIR_A:
            w = _wr(iram, sfr, st, pins, watch, rxq, code[p1], sfr[_ACC], t)
            pc += 2
        elif h == H_MOV_IR_A:
            iram[iram[(sfr[_PSW] & 0x18) + (op & 1)]] = sfr[_ACC]
            pc += 1
        elif h == H_MOV_RN_A:
            iram[(sfr[_PSW] & 0x18) + (op & 7)] = sfr[_ACC]
            pc += 1
        else:   # the undefined opcode 0xA5
            st[S_ERROR_PC] = pc
            reason = STOP_ERROR
            break
        pc &= 0xFFFF
        cycles += cyc[op]
        instr += 1
        if w != 0:
            horizon = st[S_HORIZON]
            irq_check = True
            if st[S_IRQ_SKIP] == IRQ_SKIP_AFTER_THIS:
                st[S_IRQ_SKIP] = instr + 1
            if w & W_SLEEP:
                awake = False
            if w & W_PORT_STOP:
                reason = STOP_PORT
                break
    # parity is computed lazily: make the stored PSW.P right for everyone outside the loop
    sfr[_PSW] = (sfr[_PSW] & 0xFE) | PARITY[sfr[_ACC]]
    st[S_PC] = pc
    st[S_CYCLES] = cycles
    st[S_INSTR] = instr
    return reason


# ============================================================================================
# Python-side object
# ============================================================================================

IRQ_TIMING = {"datasheet": (2, 2, 1), "ucsim": (1, 1, 0)}   # entry cycles, flag lag, IE write blocks
RX_QUEUE_SIZE = 4096
TX_QUEUE_SIZE = 64


class Core:
    """An AT89C52: see docs/emulator.md (Core API)."""

    def __init__(self, code: bytes, xram_size: int = DEFAULT_XRAM_SIZE, clock_hz: int = 11_059_200,
                 irq_timing: str = "datasheet"):
        code = bytes(code)
        if len(code) > CODE_SIZE:
            raise ImageTooLarge(f"code image is {len(code)} bytes; the AT89C52 has {CODE_SIZE} bytes of flash")
        if irq_timing not in IRQ_TIMING:
            raise ValueError(f"irq_timing must be one of {sorted(IRQ_TIMING)}")
        self.code = np.full(CODE_SPACE, 0xFF, dtype=np.uint8)
        self.code[:len(code)] = np.frombuffer(code, dtype=np.uint8)
        self.clock_hz = clock_hz
        self.irq_timing = irq_timing
        self.iram = np.zeros(256, dtype=np.uint8)
        self.sfr = np.zeros(128, dtype=np.uint8)
        self.xram = np.zeros(xram_size, dtype=np.uint8)
        self.port_pins = np.full(4, 0xFF, dtype=np.uint8)
        self.watch_mask = np.zeros(4, dtype=np.uint8)
        self.st = np.zeros(N_STATE, dtype=np.int64)
        self._rxq = np.zeros((RX_QUEUE_SIZE, 2), dtype=np.int64)
        self._txq = np.zeros((TX_QUEUE_SIZE, 2), dtype=np.int64)
        self.power_on(0)

    # --- scalar state -------------------------------------------------------------------------
    @property
    def pc(self) -> int:
        return int(self.st[S_PC])

    @pc.setter
    def pc(self, value: int) -> None:
        self.st[S_PC] = value & 0xFFFF

    @property
    def cycles(self) -> int:
        return int(self.st[S_CYCLES])

    @property
    def instructions(self) -> int:
        return int(self.st[S_INSTR])

    @property
    def max_sp(self) -> int:
        return int(self.st[S_MAX_SP])

    @property
    def error_pc(self) -> int:
        return int(self.st[S_ERROR_PC])

    @property
    def idle(self) -> bool:
        return int(self.st[S_CPU_STATE]) == CPU_IDLE

    @property
    def powered_down(self) -> bool:
        return int(self.st[S_CPU_STATE]) == CPU_PD

    @property
    def idle_fast_forward(self) -> bool:
        """True (default): idle jumps to the next event; False: it steps one machine cycle at a time
        (the slow reference the fast-forward must agree with)."""
        return not self.st[S_IDLE_STEP]

    @idle_fast_forward.setter
    def idle_fast_forward(self, value: bool) -> None:
        self.st[S_IDLE_STEP] = 0 if value else 1

    @property
    def rx_lost(self) -> int:
        return int(self.st[S_RX_LOST])

    # --- power and reset ----------------------------------------------------------------------
    def power_on(self, seed: int = 0) -> None:
        """Cold start: RAM filled with seeded pseudo-random bytes (as SRAM powers up), SFR reset values,
        cycle and instruction counters at zero."""
        rng = np.random.default_rng(seed)
        self.iram[:] = rng.integers(0, 256, size=self.iram.size, dtype=np.uint8)
        self.xram[:] = rng.integers(0, 256, size=self.xram.size, dtype=np.uint8)
        idle_step = self.st[S_IDLE_STEP]
        self.st[:] = 0
        self.st[S_IDLE_STEP] = idle_step
        entry, lag, blocks = IRQ_TIMING[self.irq_timing]
        self.st[S_ENTRY_CYCLES] = entry
        self.st[S_FLAG_LAG] = lag
        self.st[S_IE_WRITE_BLOCKS] = blocks
        self._tx_pending: list[tuple[int, int]] = []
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
        for a in PORT_ADDRESSES:
            self.sfr[a - 0x80] = 0xFF
        self.sfr[SP - 0x80] = 0x07
        st = self.st
        st[S_PC] = 0
        st[S_CPU_STATE] = CPU_RUN
        st[S_IRQ_ACTIVE] = 0
        st[S_IRQ_SKIP] = 0
        st[S_TSYNC] = st[S_CYCLES]
        st[S_FLAG_HOLD] = 0
        st[S_TX_BUSY] = 0
        st[S_PINS_P1] = 0xFF & int(self.port_pins[1])
        st[S_PINS_P3] = 0xFF & int(self.port_pins[3])
        st[S_MAX_SP] = max(int(st[S_MAX_SP]), 0x07)

    # --- execution ----------------------------------------------------------------------------
    def run(self, max_instructions: int = NO_LIMIT, until_cycle: int = NO_LIMIT) -> int:
        """Execute; returns one of STOP_* (docs/emulator.md)."""
        return _run(self.code, self.iram, self.sfr, self.xram, self.port_pins, self.watch_mask, self.st,
                    CYCLES, HANDLER, self._rxq, self._txq, self.st[S_INSTR] + max_instructions
                    if max_instructions < NO_LIMIT else NO_LIMIT, until_cycle)

    # --- UART host side -----------------------------------------------------------------------
    def rx_push(self, byte: int, arrival_cycle: int) -> None:
        """Queue a byte from the host whose stop bit completes at arrival_cycle (non-decreasing)."""
        st = self.st
        head, tail = int(st[S_RX_HEAD]), int(st[S_RX_TAIL])
        if tail >= self._rxq.shape[0]:
            live = self._rxq[head:tail].copy()
            if head == 0:
                self._rxq = np.zeros((self._rxq.shape[0] * 2, 2), dtype=np.int64)
            self._rxq[: tail - head] = live
            st[S_RX_HEAD], st[S_RX_TAIL] = 0, tail - head
            tail -= head
        if tail > int(st[S_RX_HEAD]) and arrival_cycle < self._rxq[tail - 1, 1]:
            raise ValueError("rx_push arrival cycles must not decrease")
        self._rxq[tail, 0] = byte & 0xFF
        self._rxq[tail, 1] = arrival_cycle
        st[S_RX_TAIL] = tail + 1

    def tx_pop(self) -> list[tuple[int, int]]:
        """Bytes completed on TXD since the last call, as (byte, completion cycle)."""
        n = int(self.st[S_TX_COUNT])
        out = [(int(self._txq[i, 0]), int(self._txq[i, 1])) for i in range(n)]
        self.st[S_TX_COUNT] = 0
        return out

    def uart_bit_cycles(self) -> int:
        """Receive bit time in machine cycles (timer 1 with SMOD, or timer 2 with RCLK); 0 if off."""
        mode = int(self.sfr[SCON - 0x80]) >> 6
        if mode == 0:
            return 1
        if mode == 2:
            return (32 if self.sfr[PCON - 0x80] & PCON_SMOD else 64) // CLOCKS_PER_CYCLE
        use_t2 = bool(self.sfr[T2CON - 0x80] & T2_RCLK)
        return int(round(_bit_clocks(self.sfr, use_t2) / CLOCKS_PER_CYCLE))

    # --- helpers for tools and tests ----------------------------------------------------------
    def sync(self) -> None:
        """Bring the lazily updated timer registers up to the current cycle."""
        _sync(self.sfr, self.st, self.st[S_CYCLES])

    def read_sfr(self, address: int) -> int:
        """An SFR as the program would read it (timers synchronised, P = parity of ACC)."""
        self.sync()
        v = int(self.sfr[address - 0x80])
        if address == PSW:
            v = (v & 0xFE) | int(PARITY[self.sfr[ACC - 0x80]])
        return v
