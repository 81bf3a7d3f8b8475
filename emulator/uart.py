"""The UART: frame timing from the baud source (timer 1 or timer 2), bytes completing on TXD and
arriving on RXD (host bytes queued with their arrival cycle in `rxq`, completed ones collected in `txq`).

A host byte may carry the bit time of the line that sent it (`rxq_bit`, 0 = unchecked): when its stop
bit completes it is checked against the firmware's receive bit time, and beyond `BAUD_TOLERANCE` it is
resampled as the receiver would see the sender's waveform (garbled, or lost on a false start bit).
"""

from __future__ import annotations

import numpy as np

from emulator import sfr as SFR
from emulator.cpustate import CLOCKS_PER_MACHINE_CYCLE as CLOCKS_PER_CYCLE
from emulator.interrupts import raise_hold
from emulator.jit import compiled
from emulator.timers import NO_LIMIT, overflow_cycle, sync

BITS_PER_TICK = 16               # the UART's divide-by-16 counter: baud-clock ticks per bit
BAUD_TOLERANCE = 0.03            # beyond this relative bit-time mismatch, bytes are resampled (corrupted)
DATA_BITS = 8
RX_BYTE, RX_ARRIVAL = 0, 1       # rxq columns
TX_BYTE, TX_DONE, TX_BIT = 0, 1, 2   # txq columns: byte, completion cycle, firmware bit time then
LOST = -1


@compiled
def bit_clocks(sfr, use_t2):
    """Oscillator clocks per bit in UART modes 1 and 3; 0 if the baud source does not run."""
    if use_t2:
        t2con = sfr[SFR.I_T2CON]
        if not (t2con & SFR.T2_TR2) or (t2con & SFR.T2_CT2):
            return 0
        rcap = np.int64(sfr[SFR.I_RCAP2H]) * 256 + sfr[SFR.I_RCAP2L]
        return 32 * (65536 - rcap)
    tcon = sfr[SFR.I_TCON]
    tmod = sfr[SFR.I_TMOD] >> 4
    if not (tcon & SFR.TCON_TR1) or (tmod & 0x04) or (tmod & 3) == 3:
        return 0
    mode = tmod & 3
    if mode == 2:
        period = 256 - np.int64(sfr[SFR.I_TH1])
    elif mode == 1:
        period = 65536
    else:
        period = 8192
    div = 16 if (sfr[SFR.I_PCON] & SFR.PCON_SMOD) else 32
    return period * div * CLOCKS_PER_CYCLE


@compiled
def frame_cycles(sfr, transmit):
    """Machine cycles of one UART frame in the current mode; 0 if the baud source is off."""
    mode = sfr[SFR.I_SCON] >> 6
    if mode == 0:
        return 8   # shift register: 8 bits at Fosc/12
    if mode == 2:
        bit = 32 if (sfr[SFR.I_PCON] & SFR.PCON_SMOD) else 64
        return (11 * bit + CLOCKS_PER_CYCLE - 1) // CLOCKS_PER_CYCLE
    t2con = sfr[SFR.I_T2CON]
    use_t2 = (t2con & (SFR.T2_TCLK if transmit else SFR.T2_RCLK)) != 0
    bit = bit_clocks(sfr, use_t2)
    if bit == 0:
        return 0
    bits = 10 if mode == 1 else 11
    return (bits * bit + CLOCKS_PER_CYCLE - 1) // CLOCKS_PER_CYCLE


@compiled(entry=True)
def receive_bit_cycles(sfr):
    """Receive bit time in machine cycles (timer 1 with SMOD, or timer 2 with RCLK); 0 if off."""
    mode = sfr[SFR.I_SCON] >> 6
    if mode == 0:
        return 1
    if mode == 2:
        return (32 if sfr[SFR.I_PCON] & SFR.PCON_SMOD else 64) // CLOCKS_PER_CYCLE
    use_t2 = (sfr[SFR.I_T2CON] & SFR.T2_RCLK) != 0
    return np.int64(round(bit_clocks(sfr, use_t2) / CLOCKS_PER_CYCLE))


@compiled(entry=True)
def resample(value, sender_bit, receiver_bit):
    """What a receiver with bit time `receiver_bit` reads from an 8N1 frame sent with `sender_bit`.

    The receiver samples the middle of each of its bit cells, counted from the falling edge of the start
    bit; after the sender's stop bit the line is idle (1). LOST when the start-bit sample is 1 (the
    receiver rejects a false start and the byte is lost)."""
    if _level(value, 0.5 * receiver_bit, sender_bit) != 0:
        return LOST
    out = 0
    for i in range(DATA_BITS):
        out |= _level(value, (i + 1.5) * receiver_bit, sender_bit) << i
    return out


@compiled(inline="always")
def _level(value, t, sender_bit):
    cell = int(t // sender_bit)     # 0: start bit, 1..8: data bits, then stop bit and idle line
    if cell == 0:
        return 0
    if cell <= DATA_BITS:
        return (value >> (cell - 1)) & 1
    return 1


@compiled
def start_tx(sfr, st, v, t):
    """A write to SBUF at cycle t starts a transmission (never completes if the baud source is off).

    Modes 0 and 2 run at a fixed rate from the write (TI and the host's byte at the frame's end). In
    modes 1 and 3 (AT89C52 datasheet) the bits are clocked by the divide-by-16 counter that free-runs
    from the baud source's overflows (timer 1: one count every second overflow with SMOD = 0, every
    overflow with SMOD = 1; timer 2 with TCLK: every overflow): the start bit begins at the counter's
    first roll-over after the write, TI rises at the roll-over that begins the stop bit, and the host has
    the byte one roll-over later, at the end of the stop bit (so an SBUF write on TI sends back to back).
    With st.uart_restart (uCsim 0.6.4) the counter restarts at the write, counts 16 overflows per bit
    whatever SMOD is, and TI rises at the end of the frame."""
    st.tx_byte = v
    st.tx_busy = 1
    mode = sfr[SFR.I_SCON] >> 6
    if mode == 0 or mode == 2:
        st.tx_source = 0
        st.tx_stop_bit = 0
        st.tx_done = t + frame_cycles(sfr, True)
        return
    sync(sfr, st, t)
    bits = 10 if mode == 1 else 11     # start, 8 data (, TB8), stop
    if sfr[SFR.I_T2CON] & SFR.T2_TCLK:
        st.tx_source = 2
        per_bit = BITS_PER_TICK
    else:
        st.tx_source = 1
        per_bit = BITS_PER_TICK if (st.uart_restart or (sfr[SFR.I_PCON] & SFR.PCON_SMOD)) else 2 * BITS_PER_TICK
    done = _overflows(st, st.tx_source)
    if st.uart_restart:
        st.tx_overflows = done + bits * per_bit
        st.tx_stop_bit = 0
    else:
        st.tx_overflows = (done // per_bit + bits) * per_bit   # start bit at the next roll-over, TI at the stop bit's
        st.tx_stop_bit = per_bit
    st.tx_done = NO_LIMIT
    tx_reckon(sfr, st)


@compiled(inline="always")
def _overflows(st, source):
    return st.t1_overflows if source == 1 else st.t2_overflows


@compiled
def tx_reckon(sfr, st):
    """The cycles of the byte on TXD (TI) and of the stop bit still on the line (the host's byte) from the
    baud source's registers at st.tsync, after any write that may change its rate. A roll-over already
    counted by the timers keeps its cycle."""
    if st.tx_busy and st.tx_source != 0:
        left = st.tx_overflows - _overflows(st, st.tx_source)
        if left > 0:
            st.tx_done = overflow_cycle(sfr, st, st.tx_source, left)
    if st.line_busy and st.line_source != 0:
        left = st.line_overflows - _overflows(st, st.line_source)
        if left > 0:
            st.line_done = overflow_cycle(sfr, st, st.line_source, left)


@compiled(inline="always")
def baud_source_changed(sfr, st):
    """A write that may change the baud source's rate or its running (a timer SFR, or a pin a timer is
    gated or clocked by): while a byte or its stop bit is clocked by the baud source, re-predict their
    cycles. Only there: the prediction does not change while the timers just count."""
    if (st.tx_busy and st.tx_source != 0) or (st.line_busy and st.line_source != 0):
        tx_reckon(sfr, st)


@compiled(inline="always")
def uart_horizon(st, rxq, h):
    """The earliest of h, the completion of the byte on TXD and the arrival of the next host byte."""
    if st.tx_busy and st.tx_done < h:
        h = st.tx_done
    if st.line_busy and st.line_done < h:
        h = st.line_done
    if st.rx_head < st.rx_tail:
        h = min(h, rxq[st.rx_head, 1])
    return h


@compiled
def tx_queue(sfr, st, txq):
    """The stop bit of the byte on the line ended (st.line_done): hand it to the host (the tx queue, with
    the firmware's bit time)."""
    st.line_busy = 0
    k = st.tx_count
    if k < txq.shape[0]:
        txq[k, 0] = st.line_byte
        txq[k, 1] = st.line_done
        txq[k, 2] = receive_bit_cycles(sfr)
        st.tx_count = k + 1


@compiled
def tx_finish(sfr, st, now):
    """The byte on TXD raised TI at st.tx_done (<= now); its stop bit ends tx_stop_bit overflows later
    (at once in modes 0 and 2 and in uCsim's timing). An SCON access inside an instruction finishes it
    first, so that the instruction sees TI (SFR accesses happen one cycle into the instruction, as the
    timers'). The previous byte's stop bit must have ended (line_busy clear)."""
    st.tx_busy = 0
    sfr[SFR.I_SCON] |= SFR.SCON_TI
    raise_hold(st, st.tx_done - 1, now)
    st.line_busy = 1
    st.line_byte = st.tx_byte
    st.line_done = st.tx_done
    st.line_source = 0
    if st.tx_stop_bit > 0:
        st.line_source = st.tx_source
        st.line_overflows = st.tx_overflows + st.tx_stop_bit
        st.line_done = NO_LIMIT
        tx_reckon(sfr, st)


@compiled
def uart_events(sfr, st, rxq, rxq_bit, txq, now):
    """TI of the byte on TXD, the end of the stop bit on the line (the host has the byte) and the host bytes
    due by `now`. True if a byte reached the host."""
    completed = False
    if st.tx_busy and st.tx_done <= now:
        if st.line_busy:
            tx_queue(sfr, st, txq)   # the previous stop bit first (only when the baud rate changed mid-frame)
        tx_finish(sfr, st, now)
    if st.line_busy and st.line_done <= now:
        tx_queue(sfr, st, txq)
        completed = True
    while st.rx_head < st.rx_tail and rxq[st.rx_head, 1] <= now:
        byte = rxq[st.rx_head, 0]
        arrival = rxq[st.rx_head, 1]
        line_bit = rxq_bit[st.rx_head]
        st.rx_head += 1
        if line_bit > 0:
            firmware_bit = receive_bit_cycles(sfr) if (sfr[SFR.I_SCON] >> 6) != 0 else 0
            if firmware_bit <= 0:        # no asynchronous receiver running: the byte is lost
                st.rx_rejected += 1
                continue
            if abs(firmware_bit - line_bit) > BAUD_TOLERANCE * line_bit:
                byte = resample(byte, line_bit, np.float64(firmware_bit))
                if byte == LOST:
                    st.rx_rejected += 1
                    continue
        scon = sfr[SFR.I_SCON]
        if (scon & SFR.SCON_REN) and not (scon & SFR.SCON_RI):
            sfr[SFR.I_SBUF] = byte
            sfr[SFR.I_SCON] = scon | SFR.SCON_RI | SFR.SCON_RB8   # RB8 = the stop bit (always 1 from the host)
            raise_hold(st, arrival - 1, now)
        else:
            st.rx_lost += 1
    return completed
