"""Interrupts: which source is taken (priority levels, natural order) and the hardware LCALL to its vector.

Flags raised in cycle k become visible to the poll `st.flag_lag` cycles later (datasheet: sampled, then
polled in the next cycle); `raise_hold` keeps the poll away until then.
"""

from __future__ import annotations

import numpy as np

from emulator import sfr as SFR
from emulator.cpustate import CPU_IDLE, CPU_RUN
from emulator.jit import compiled

VECTORS = np.array([0x03, 0x0B, 0x13, 0x1B, 0x23, 0x2B], dtype=np.int64)  # INT0 T0 INT1 T1 serial T2


@compiled
def raise_hold(st, raised_in, now):
    """An interrupt flag was raised in cycle `raised_in`: the interrupt system can see it only
    st.flag_lag cycles later."""
    visible = raised_in + st.flag_lag
    if visible > now and visible > st.flag_hold:
        st.flag_hold = visible


@compiled(inline="always")
def push_return_address(iram, sfr, st, pc):
    """Push a 16-bit PC, low byte first (LCALL, ACALL, interrupt vectoring)."""
    sp = (sfr[SFR.I_SP] + 1) & 0xFF
    iram[sp] = pc & 0xFF
    sp = (sp + 1) & 0xFF
    iram[sp] = (pc >> 8) & 0xFF
    sfr[SFR.I_SP] = sp
    if sp > st.max_sp:
        st.max_sp = sp


@compiled
def pick_interrupt(sfr, st):
    """Index (0..5) of the interrupt to take now, or -1."""
    ie = sfr[SFR.I_IE]
    if not (ie & SFR.IE_EA):
        return -1
    tcon = sfr[SFR.I_TCON]
    scon = sfr[SFR.I_SCON]
    t2con = sfr[SFR.I_T2CON]
    # one bit per source in vector order, masked by its IE enable bit (same positions)
    pending = ((0x01 if tcon & SFR.TCON_IE0 else 0) | (0x02 if tcon & SFR.TCON_TF0 else 0)
               | (0x04 if tcon & SFR.TCON_IE1 else 0) | (0x08 if tcon & SFR.TCON_TF1 else 0)
               | (0x10 if scon & (SFR.SCON_RI | SFR.SCON_TI) else 0)
               | (0x20 if t2con & (SFR.T2_TF2 | SFR.T2_EXF2) else 0)) & ie & 0x3F
    if pending == 0:
        return -1
    active = st.irq_active
    if active & 2:
        return -1
    high = pending & sfr[SFR.I_IP]
    # in service at low priority: only a high-priority source; none in service: a high-priority source
    # first (datasheet), or the first pending one in vector order (uCsim, st.irq_in_order), which a
    # high-priority source then interrupts before the low one's first instruction
    if active & 1 or (high and not st.irq_in_order):
        sel = high
    else:
        sel = pending
    for k in range(6):
        if sel & (1 << k):
            return k
    return -1


@compiled(inline="always")
def wake_from_idle(sfr, st):
    """An interrupt ends idle: the CPU runs again and PCON.IDL reads 0."""
    st.cpu_state = CPU_RUN
    sfr[SFR.I_PCON] &= ~SFR.PCON_IDL & 0xFF


@compiled
def enter_interrupt(iram, sfr, st, pc, k):
    """Vector to interrupt k: clear the flags the hardware clears, push PC, raise the level."""
    tcon = sfr[SFR.I_TCON]
    if k == 1:
        tcon &= ~SFR.TCON_TF0 & 0xFF
    elif k == 3:
        tcon &= ~SFR.TCON_TF1 & 0xFF
    elif k == 0 and (tcon & SFR.TCON_IT0):
        tcon &= ~SFR.TCON_IE0 & 0xFF
    elif k == 2 and (tcon & SFR.TCON_IT1):
        tcon &= ~SFR.TCON_IE1 & 0xFF
    sfr[SFR.I_TCON] = tcon
    if st.cpu_state == CPU_IDLE:
        wake_from_idle(sfr, st)
    push_return_address(iram, sfr, st, pc)
    st.irq_active |= 2 if (sfr[SFR.I_IP] >> k) & 1 else 1
    return VECTORS[k]
