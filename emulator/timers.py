"""Timers 0, 1 and 2 of the AT89C52, lazily synchronised (see emulator/core.py's timing model).

The registers are brought up to a cycle (`sync`) only when the program touches a timer SFR, when a pin
the timers depend on changes, or at the run loop's event horizon; `timer_horizon` says when the next
enabled overflow becomes visible to the interrupt system.
"""

from __future__ import annotations

import numpy as np

from emulator import sfr as SFR
from emulator.jit import compiled

T2_BAUD_INCREMENTS_PER_CYCLE = 6   # timer 2 as baud generator counts at Fosc/2
NO_LIMIT = 1 << 62                 # "never" as a cycle

@compiled(inline="always")
def _advance(count, n, modulus, reload):
    """Count n increments of a counter wrapping at modulus to reload.
    Returns (new count, overflows, increments up to and including the last overflow)."""
    first = modulus - count
    if n < first:
        return count + n, 0, 0
    period = modulus - reload
    rest = n - first
    if period == 1:
        # timer 1 as the 57600 baud generator (TH1 = 0xFF) overflows on every increment: no division
        return reload, 1 + rest, n
    ovf = 1 + rest // period
    return reload + rest % period, ovf, first + (ovf - 1) * period


@compiled(inline="always")
def _hold(sfr, st, t_end, last_j, per_cycle, ie_bit):
    """Datasheet profile: an overflow that happened too recently is not yet visible to the poll.

    Only an overflow whose interrupt is enabled can hold the poll: timer 1 as the baud generator
    (TH1 = 0xFF at 57600 baud) overflows every machine cycle with ET1 = 0, and holding for it would
    block every other interrupt forever."""
    if (sfr[SFR.I_IE] & SFR.IE_EA) == 0 or (sfr[SFR.I_IE] & ie_bit) == 0:
        return
    if last_j > 0:
        n_total_cycles_before = (last_j - 1) // per_cycle   # cycle offset of the overflowing increment
        visible = st.tsync + n_total_cycles_before + st.flag_lag
        if visible > t_end and visible > st.flag_hold:
            st.flag_hold = visible


@compiled(inline="always")
def timer01_step(sfr, st, which, n, t_end):
    """Advance timer 0 or 1 by n increments (already gated). Sets TF on overflow."""
    tmod = sfr[SFR.I_TMOD] >> (4 * which)
    mode = tmod & 3
    tl_i = SFR.I_TL0 + which
    th_i = SFR.I_TH0 + which
    tf = SFR.TCON_TF0 if which == 0 else SFR.TCON_TF1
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
        sfr[SFR.I_TCON] |= tf
        if which == 1:
            st.t1_overflows += ovf   # the UART's baud divider counts them
        _hold(sfr, st, t_end, last, 1, SFR.IE_ET0 if which == 0 else SFR.IE_ET1)


@compiled(inline="always")
def timer_runs(sfr, st, which):
    tcon = sfr[SFR.I_TCON]
    tr = SFR.TCON_TR0 if which == 0 else SFR.TCON_TR1
    if not (tcon & tr):
        return False
    tmod = sfr[SFR.I_TMOD] >> (4 * which)
    if tmod & 0x08:   # GATE: count only while INTx is high
        pin = SFR.P3_INT0 if which == 0 else SFR.P3_INT1
        if not (st.pins_p3 & pin):
            return False
    return True


@compiled(inline="always")
def t2_baud(t2con):
    return (t2con & (SFR.T2_RCLK | SFR.T2_TCLK)) != 0


@compiled(inline="always")
def timer2_step(sfr, st, n, t_end, per_cycle):
    t2con = sfr[SFR.I_T2CON]
    count = np.int64(sfr[SFR.I_TH2]) * 256 + sfr[SFR.I_TL2]
    if t2_baud(t2con) or not (t2con & SFR.T2_CPRL2):
        reload = np.int64(sfr[SFR.I_RCAP2H]) * 256 + sfr[SFR.I_RCAP2L]
    else:
        reload = 0
    new, ovf, last = _advance(count, n, 65536, reload)
    sfr[SFR.I_TL2] = new & 0xFF
    sfr[SFR.I_TH2] = new >> 8
    if ovf > 0 and t2_baud(t2con):
        st.t2_overflows += ovf
    elif ovf > 0:
        sfr[SFR.I_T2CON] |= SFR.T2_TF2
        _hold(sfr, st, t_end, last, per_cycle, SFR.IE_ET2)


@compiled(entry=True)
def sync(sfr, st, t):
    """Bring timer 0/1/2 registers up to cycle t."""
    dt = t - st.tsync
    if dt <= 0:
        return
    tmod = sfr[SFR.I_TMOD]
    t0_mode3 = (tmod & 3) == 3
    if not (tmod & 0x04) and timer_runs(sfr, st, 0):
        timer01_step(sfr, st, 0, dt, t)
    if t0_mode3 and (sfr[SFR.I_TCON] & SFR.TCON_TR1):   # mode 3: TH0 is an 8-bit timer on TR1 and TF1
        new, ovf, last = _advance(np.int64(sfr[SFR.I_TH0]), dt, 256, 0)
        sfr[SFR.I_TH0] = new
        if ovf > 0:
            sfr[SFR.I_TCON] |= SFR.TCON_TF1
            _hold(sfr, st, t, last, 1, SFR.IE_ET1)
    if not (tmod & 0x40) and timer_runs(sfr, st, 1):
        timer01_step(sfr, st, 1, dt, t)
    t2con = sfr[SFR.I_T2CON]
    if (t2con & SFR.T2_TR2) and not (t2con & SFR.T2_CT2):
        if t2_baud(t2con):
            timer2_step(sfr, st, dt * T2_BAUD_INCREMENTS_PER_CYCLE, t, T2_BAUD_INCREMENTS_PER_CYCLE)
        else:
            timer2_step(sfr, st, dt, t, 1)
    st.tsync = t


@compiled
def first_overflow_increments(sfr, which):
    """Increments until timer 0/1 next overflows, from its current registers."""
    mode = (sfr[SFR.I_TMOD] >> (4 * which)) & 3
    tl = np.int64(sfr[SFR.I_TL0 + which])
    th = np.int64(sfr[SFR.I_TH0 + which])
    if mode == 1:
        return 65536 - (th * 256 + tl)
    if mode == 2 or mode == 3:
        return 256 - tl
    return 8192 - (th * 32 + (tl & 0x1F))


@compiled
def timer_horizon(sfr, st, h):
    """The earliest of h and the cycles at which an enabled timer overflow becomes visible to the poll."""
    ie = sfr[SFR.I_IE]
    if not (ie & SFR.IE_EA):
        return h
    base = st.tsync
    lag = st.flag_lag
    tmod = sfr[SFR.I_TMOD]
    if (ie & SFR.IE_ET0) and not (tmod & 0x04) and timer_runs(sfr, st, 0):
        h = min(h, base + first_overflow_increments(sfr, 0) - 1 + lag)
    if ie & SFR.IE_ET1:
        if (tmod & 3) == 3:
            if sfr[SFR.I_TCON] & SFR.TCON_TR1:
                h = min(h, base + 256 - np.int64(sfr[SFR.I_TH0]) - 1 + lag)
        elif not (tmod & 0x40) and (tmod & 0x30) != 0x30 and timer_runs(sfr, st, 1):
            h = min(h, base + first_overflow_increments(sfr, 1) - 1 + lag)
    t2con = sfr[SFR.I_T2CON]
    if (ie & SFR.IE_ET2) and (t2con & SFR.T2_TR2) and not (t2con & SFR.T2_CT2) and not t2_baud(t2con):
        count = np.int64(sfr[SFR.I_TH2]) * 256 + sfr[SFR.I_TL2]
        h = min(h, base + 65536 - count - 1 + lag)
    return h


@compiled
def overflow_cycle(sfr, st, which, r):
    """Cycle at which timer 1 (which = 1) or timer 2 as baud generator (which = 2) overflows for the r-th
    time (r >= 1) from its registers at st.tsync, if nothing is written meanwhile; NO_LIMIT if it does
    not count machine cycles (stopped, counter input, gated off, timer 1 in mode 3)."""
    if which == 1:
        tmod = sfr[SFR.I_TMOD] >> 4
        mode = tmod & 3
        if mode == 3 or (tmod & 0x04) or not timer_runs(sfr, st, 1):
            return NO_LIMIT
        if mode == 2:
            period = 256 - np.int64(sfr[SFR.I_TH1])
        elif mode == 1:
            period = np.int64(65536)
        else:
            period = np.int64(8192)
        return st.tsync + first_overflow_increments(sfr, 1) + (r - 1) * period
    t2con = sfr[SFR.I_T2CON]
    if not (t2con & SFR.T2_TR2) or (t2con & SFR.T2_CT2) or not t2_baud(t2con):
        return NO_LIMIT
    count = np.int64(sfr[SFR.I_TH2]) * 256 + sfr[SFR.I_TL2]
    period = 65536 - (np.int64(sfr[SFR.I_RCAP2H]) * 256 + sfr[SFR.I_RCAP2L])
    increments = 65536 - count + (r - 1) * period
    return st.tsync + (increments + T2_BAUD_INCREMENTS_PER_CYCLE - 1) // T2_BAUD_INCREMENTS_PER_CYCLE
