"""The UART: frame timing from the baud source (timer 1 or timer 2), bytes completing on TXD and
arriving on RXD (host bytes queued with their arrival cycle in `rxq`, completed ones collected in `txq`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from emulator.cpustate import CLOCKS_PER_MACHINE_CYCLE as CLOCKS_PER_CYCLE
from emulator.interrupts import raise_hold
from emulator.sfr import (
    I_PCON,
    I_RCAP2H,
    I_RCAP2L,
    I_SBUF,
    I_SCON,
    I_T2CON,
    I_TCON,
    I_TH1,
    I_TMOD,
    PCON_SMOD,
    SCON_RB8,
    SCON_REN,
    SCON_RI,
    SCON_TI,
    T2_CT2,
    T2_RCLK,
    T2_TCLK,
    T2_TR2,
    TCON_TR1,
)

NO_LIMIT = 1 << 62               # "never" as a cycle


@njit(cache=True, _nrt=False)
def bit_clocks(sfr, use_t2):
    """Oscillator clocks per bit in UART modes 1 and 3; 0 if the baud source does not run."""
    if use_t2:
        t2con = sfr[I_T2CON]
        if not (t2con & T2_TR2) or (t2con & T2_CT2):
            return 0
        rcap = np.int64(sfr[I_RCAP2H]) * 256 + sfr[I_RCAP2L]
        return 32 * (65536 - rcap)
    tcon = sfr[I_TCON]
    tmod = sfr[I_TMOD] >> 4
    if not (tcon & TCON_TR1) or (tmod & 0x04) or (tmod & 3) == 3:
        return 0
    mode = tmod & 3
    if mode == 2:
        period = 256 - np.int64(sfr[I_TH1])
    elif mode == 1:
        period = 65536
    else:
        period = 8192
    div = 16 if (sfr[I_PCON] & PCON_SMOD) else 32
    return period * div * CLOCKS_PER_CYCLE


@njit(cache=True, _nrt=False)
def frame_cycles(sfr, transmit):
    """Machine cycles of one UART frame in the current mode; 0 if the baud source is off."""
    mode = sfr[I_SCON] >> 6
    if mode == 0:
        return 8   # shift register: 8 bits at Fosc/12
    if mode == 2:
        bit = 32 if (sfr[I_PCON] & PCON_SMOD) else 64
        return (11 * bit + CLOCKS_PER_CYCLE - 1) // CLOCKS_PER_CYCLE
    t2con = sfr[I_T2CON]
    use_t2 = (t2con & (T2_TCLK if transmit else T2_RCLK)) != 0
    bit = bit_clocks(sfr, use_t2)
    if bit == 0:
        return 0
    bits = 10 if mode == 1 else 11
    return (bits * bit + CLOCKS_PER_CYCLE - 1) // CLOCKS_PER_CYCLE


@njit(cache=True, _nrt=False)
def start_tx(sfr, st, v, t):
    """A write to SBUF at cycle t: the byte completes one frame later (never if the baud source is off)."""
    frame = frame_cycles(sfr, True)
    st.tx_byte = v
    st.tx_busy = 1
    st.tx_done = t + frame if frame > 0 else NO_LIMIT


@njit(cache=True, _nrt=False, inline="always")
def uart_horizon(st, rxq, h):
    """The earliest of h, the completion of the byte on TXD and the arrival of the next host byte."""
    if st.tx_busy and st.tx_done < h:
        h = st.tx_done
    if st.rx_head < st.rx_tail:
        h = min(h, rxq[st.rx_head, 1])
    return h


@njit(cache=True, _nrt=False)
def uart_events(sfr, st, rxq, txq, now):
    """Complete the byte on TXD and deliver the host bytes due by `now`. True if a byte completed on TXD."""
    completed = False
    if st.tx_busy and st.tx_done <= now:
        st.tx_busy = 0
        sfr[I_SCON] |= SCON_TI
        raise_hold(st, st.tx_done - 1, now)
        k = st.tx_count
        if k < txq.shape[0]:
            txq[k, 0] = st.tx_byte
            txq[k, 1] = st.tx_done
            st.tx_count = k + 1
        completed = True
    while st.rx_head < st.rx_tail and rxq[st.rx_head, 1] <= now:
        byte = rxq[st.rx_head, 0]
        arrival = rxq[st.rx_head, 1]
        st.rx_head += 1
        scon = sfr[I_SCON]
        if (scon & SCON_REN) and not (scon & SCON_RI):
            sfr[I_SBUF] = byte
            sfr[I_SCON] = scon | SCON_RI | SCON_RB8   # RB8 = the stop bit (always 1 from the host)
            raise_hold(st, arrival - 1, now)
        else:
            st.rx_lost += 1
    return completed
