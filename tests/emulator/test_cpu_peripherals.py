"""Timers 0/1/2, UART, interrupts, idle / power-down and ports of the core (no uCsim needed).

Cycle arithmetic used below: an instruction starting at cycle s touches SFRs at s+1 (the timer has
counted the instruction's first cycle), so `SETB TR0` at [s, s+1) starts counting in cycle s+1.
"""

from __future__ import annotations

import numpy as np
import pytest

from emulator.core import NO_LIMIT, STOP_CYCLE, STOP_LIMIT, STOP_PORT, STOP_POWERDOWN, STOP_TX, Core
from emulator.sfr import IE, PCON, RCAP2H, RCAP2L, SBUF, SCON, T2CON, TCON, TH0, TH1, TH2, TL0, TL1, TL2
from tests.support.cpu_asm import assemble

TF0, TF1, IE0 = 0x20, 0x80, 0x02
TF2, EXF2 = 0x80, 0x40
TI, RI = 0x02, 0x01


def make(src: str, **kw) -> Core:
    core = Core(assemble(src), **kw)
    core.clear_ram()
    return core


def at_cycle(core: Core, cycle: int) -> None:
    """Run to the first instruction boundary at or after `cycle`, ignoring TX stops."""
    while core.cycles < cycle:
        reason = core.run(NO_LIMIT, until_cycle=cycle)
        core.tx_pop()
        assert reason in (STOP_CYCLE, STOP_TX), reason


def trace_pcs(core: Core, n: int) -> list[tuple[int, int]]:
    """(pc, cycle) before each of the next n instructions."""
    out = []
    for _ in range(n):
        out.append((core.pc, core.cycles))
        core.run(1)
    return out


# ---------------------------------------------------------------------------------------------
# timers 0 and 1
# ---------------------------------------------------------------------------------------------

SETUP_T0 = "MOV TMOD,#{tmod}; MOV TL0,#{tl}; MOV TH0,#{th}; SETB TR0; loop: SJMP loop"   # counts from 7


def test_timer0_mode1_counts_every_cycle_and_overflows():
    core = make(SETUP_T0.format(tmod=0x01, tl=0xF0, th=0xFF))
    at_cycle(core, 21)          # boundaries 7, 9, ... ; value at c is 0xFFF0 + (c - 7)
    assert core.cycles == 21 and core.read_sfr(TL0) == 0xFE and not core.read_sfr(TCON) & TF0
    at_cycle(core, 23)          # the 16th increment (cycle 22) overflows
    assert core.read_sfr(TL0) == 0x00 and core.read_sfr(TH0) == 0x00 and core.read_sfr(TCON) & TF0
    at_cycle(core, 1007)
    assert core.read_sfr(TL0) == (1007 - 23) & 0xFF and core.read_sfr(TH0) == (1007 - 23) >> 8


def test_timer0_mode0_is_13_bit_with_5_bit_prescaler():
    core = make(SETUP_T0.format(tmod=0x00, tl=0xFD, th=0xFF))   # low 5 bits 11101: 3 increments to roll
    at_cycle(core, 9)
    assert core.read_sfr(TL0) == 0xFF and not core.read_sfr(TCON) & TF0   # upper TL bits kept so far
    at_cycle(core, 11)
    assert core.read_sfr(TL0) == 0x01 and core.read_sfr(TH0) == 0x00 and core.read_sfr(TCON) & TF0
    at_cycle(core, 11 + 32 * 5 + 2)
    assert core.read_sfr(TH0) == 5 and core.read_sfr(TL0) == 3


def test_timer0_mode2_auto_reload():
    core = make(SETUP_T0.format(tmod=0x02, tl=0xFE, th=0xF0))
    at_cycle(core, 9)
    assert core.read_sfr(TL0) == 0xF0 and core.read_sfr(TCON) & TF0     # overflowed at cycle 8: reload
    at_cycle(core, 9 + 16 * 3 + 4)
    assert core.read_sfr(TL0) == 0xF4 and core.read_sfr(TH0) == 0xF0


def test_timer0_mode3_two_8_bit_timers():
    core = make("MOV TMOD,#03h; MOV TL0,#0FEh; MOV TH0,#0FDh; MOV TCON,#50h; loop: SJMP loop")
    # TR0 and TR1 both set by the write at cycle 7: TL0 counts on TR0 (TF0), TH0 on TR1 (TF1)
    at_cycle(core, 12)
    tcon = core.read_sfr(TCON)
    assert core.read_sfr(TL0) == 0x03 and core.read_sfr(TH0) == 0x02
    assert tcon & TF0 and tcon & TF1


def test_timer1_mode3_holds_and_mode2_reloads():
    core = make("MOV TMOD,#30h; MOV TL1,#10h; SETB TR1; loop: SJMP loop")
    at_cycle(core, 101)
    assert core.read_sfr(TL1) == 0x10
    core = make("MOV TMOD,#20h; MOV TL1,#0FFh; MOV TH1,#0FDh; SETB TR1; loop: SJMP loop")
    at_cycle(core, 7 + 1 + 3 * 10 + 1)      # first overflow at cycle 7, then every 3 cycles
    assert core.read_sfr(TL1) == 0xFE and core.read_sfr(TCON) & TF1


@pytest.mark.parametrize("form, result", [
    ("MOV A,TL0", lambda c: c.sfr[0x60]), ("ADD A,TL0", lambda c: c.sfr[0x60]), ("ORL A,TL0", lambda c: c.sfr[0x60]),
    ("XCH A,TL0", lambda c: c.sfr[0x60]), ("MOV R0,TL0", lambda c: c.iram[0]), ("MOV 30h,TL0", lambda c: c.iram[0x30]),
    ("PUSH TL0", lambda c: c.iram[8])])
def test_every_form_reading_a_timer_sees_its_count_at_the_read(form, result):
    """The timers are lazy: a read brings them up to its cycle (one cycle into the instruction) whatever
    the instruction's form (the predecoded words say which read a timer SFR: core.direct_read)."""
    src = "MOV TMOD,#02h; MOV TH0,#0; MOV TL0,#0; SETB TR0; NOP; NOP; NOP; NOP; " + form + "; loop: SJMP loop"
    reference = make(src)
    reference.run(8)                      # up to the reading instruction
    expected = reference.read_sfr(TL0) + 1
    core = make(src)
    core.run(9)                           # no sync from the host before the read
    assert int(result(core)) == expected


def test_gate_counts_only_while_int0_is_high():
    core = make(SETUP_T0.format(tmod=0x09, tl=0x00, th=0x00))
    core.port_pins[3] &= ~0x04 & 0xFF            # INT0 held low
    at_cycle(core, 107)
    assert core.read_sfr(TL0) == 0
    core.port_pins[3] |= 0x04
    at_cycle(core, 207)
    assert core.read_sfr(TL0) == 100


def test_counter_mode_counts_falling_edges_of_t0():
    core = make(SETUP_T0.format(tmod=0x05, tl=0x00, th=0x00))
    at_cycle(core, 9)
    for _ in range(5):
        core.port_pins[3] &= ~0x10 & 0xFF        # T0 pin 1 -> 0: one count
        at_cycle(core, core.cycles + 10)
        core.port_pins[3] |= 0x10                # 0 -> 1: none
        at_cycle(core, core.cycles + 10)
    assert core.read_sfr(TL0) == 5


# ---------------------------------------------------------------------------------------------
# timer 2
# ---------------------------------------------------------------------------------------------

T2_SETUP = ("MOV RCAP2L,#0F0h; MOV RCAP2H,#0FFh; MOV TL2,#0FEh; MOV TH2,#0FFh; MOV T2CON,#{t2con}; "
            "MOV SCON,#50h; loop: SJMP loop")   # T2CON written at [8,10): counts from cycle 9


def test_timer2_auto_reload():
    core = make(T2_SETUP.format(t2con=0x04))
    at_cycle(core, 12)
    # increments in cycles 9 (FFFF) and 10 (overflow -> reload FFF0), 11 (FFF1)
    assert (core.read_sfr(TH2), core.read_sfr(TL2)) == (0xFF, 0xF1)
    assert core.read_sfr(T2CON) & TF2


def test_timer2_capture_on_t2ex_falling_edge():
    core = make("MOV TL2,#00h; MOV TH2,#00h; MOV T2CON,#0Dh; loop: SJMP loop")   # capture, EXEN2, TR2
    at_cycle(core, 104)              # counting from cycle 5
    assert core.cycles == 104 and not core.read_sfr(T2CON) & EXF2
    core.port_pins[1] &= ~0x02 & 0xFF   # T2EX falls: capture now
    at_cycle(core, 110)
    assert core.read_sfr(T2CON) & EXF2
    assert (core.read_sfr(RCAP2H), core.read_sfr(RCAP2L)) == (0, 99)
    assert core.read_sfr(TL2) == 105


def test_timer2_counter_mode_counts_t2_pin_edges():
    core = make("MOV TL2,#0FEh; MOV TH2,#0FFh; MOV T2CON,#06h; loop: SJMP loop")   # C/T2, TR2
    at_cycle(core, 10)                  # timer 2 configured before the first edge
    for _ in range(3):
        core.port_pins[1] &= ~0x01 & 0xFF
        at_cycle(core, core.cycles + 6)
        core.port_pins[1] |= 0x01
        at_cycle(core, core.cycles + 6)
    assert (core.read_sfr(TH2), core.read_sfr(TL2)) == (0x00, 0x01)   # FFFE + 3, wrapped once
    assert core.read_sfr(T2CON) & TF2


def test_timer2_baud_generator_sets_no_tf2():
    core = make(T2_SETUP.format(t2con=0x34))   # RCLK, TCLK, TR2
    at_cycle(core, 1000)
    assert not core.read_sfr(T2CON) & TF2
    assert core.uart_bit_cycles() == round(32 * 16 / 12)   # 32 * (65536 - 0xFFF0) clocks = 42.67 cycles


# ---------------------------------------------------------------------------------------------
# UART
# ---------------------------------------------------------------------------------------------

UART_T1 = ("MOV TMOD,#20h; MOV TH1,#0FDh; MOV TL1,#0FDh; SETB TR1; MOV SCON,#50h; {pcon}{pad}"
           "MOV SBUF,#41h; loop: SJMP loop")
T1_STARTS = 2 + 2 + 2 + 1     # SETB TR1 at [6, 7): timer 1 counts from cycle 7, overflows every 3 cycles


@pytest.mark.parametrize("smod,bit", [(False, 96), (True, 48)])
def test_uart_tx_is_clocked_by_the_free_running_baud_divider(smod, bit):
    # datasheet: the divide-by-16 counter runs from timer 1's overflows (halved with SMOD = 0) whatever the
    # program does; the start bit begins at its first roll-over after the write and the stop bit ends ten
    # roll-overs later. Writes at every phase of one bit time all complete on that grid.
    pcon = "MOV PCON,#80h; " if smod else ""
    done = set()
    for pad in range(0, bit + 2, 5):
        core = make(UART_T1.format(pcon=pcon, pad="NOP; " * pad))
        write_at = T1_STARTS + 2 + (2 if smod else 0) + pad + 1    # MOV SBUF writes 1 cycle in
        assert core.run(NO_LIMIT) == STOP_TX
        assert core.uart_bit_cycles() == bit
        ((byte, cycle),) = core.tx_pop()
        assert byte == 0x41
        assert (cycle - T1_STARTS) % bit == 0, "not on a roll-over of the divider"
        assert 10 * bit < cycle - write_at <= 11 * bit
        assert core.read_sfr(SCON) & TI
        assert core.cycles - cycle < 2       # stops at the end of that instruction
        done.add(cycle - write_at)
    assert len(done) > bit // 10             # the delay after the write depends on the divider's phase


def test_uart_ti_rises_at_the_start_of_the_stop_bit():
    core = make(UART_T1.format(pcon="", pad=""))
    assert core.run(NO_LIMIT) == STOP_TX
    ((_, frame_end),) = core.tx_pop()
    core = make(UART_T1.format(pcon="", pad=""))
    at_cycle(core, frame_end - 96 - 2)
    assert not core.read_sfr(SCON) & TI
    at_cycle(core, frame_end - 96 + 2)
    assert core.read_sfr(SCON) & TI and core.tx_pop() == []   # the stop bit is still on the line


def test_uart_tx_written_on_ti_goes_back_to_back():
    # TI at the start of the stop bit: a byte written on TI starts at the roll-over that ends the previous
    # stop bit, so polled transmission keeps the line busy (10 bit times a byte, no idle bit)
    src = ("MOV TMOD,#20h; MOV TH1,#0FDh; MOV TL1,#0FDh; SETB TR1; MOV SCON,#50h; MOV R7,#5; "
           "next: MOV SBUF,R7; w: JNB TI,w; CLR TI; DJNZ R7,next; loop: SJMP loop")
    core = make(src)
    got = []
    while len(got) < 5:
        core.run(NO_LIMIT, until_cycle=20_000)
        got += core.tx_pop()
    assert [b for b, _ in got] == [5, 4, 3, 2, 1]
    assert [b - a for (_, a), (_, b) in zip(got, got[1:], strict=False)] == [10 * 96] * 4


def test_uart_tx_divider_restarts_at_the_write_in_ucsim_profile():
    # uCsim 0.6.4 counts 16 timer-1 overflows per bit from the SBUF write, with SMOD = 0 too
    for pad in range(4):
        core = make(UART_T1.format(pcon="", pad="NOP; " * pad), irq_timing="ucsim")
        write_at = T1_STARTS + 2 + pad + 1
        assert core.run(NO_LIMIT) == STOP_TX
        ((_, cycle),) = core.tx_pop()
        first_overflow = write_at + (3 - (write_at - T1_STARTS) % 3)
        assert cycle == first_overflow + 159 * 3


def test_uart_tx_with_timer2_baud():
    core = make("MOV RCAP2L,#0FAh; MOV RCAP2H,#0FFh; MOV T2CON,#34h; MOV SCON,#50h; MOV SBUF,#55h; "
                "loop: SJMP loop")
    assert core.uart_bit_cycles() == 1          # reset: mode 0, shift clock at one bit per cycle
    assert core.run(NO_LIMIT) == STOP_TX
    assert core.uart_bit_cycles() == 16         # 57600 Bd at 11.0592 MHz
    (byte, cycle), = core.tx_pop()
    # timer 2 counts 6 per cycle from cycle 5 (MOV T2CON at [4, 6) writes 1 cycle in), from 0: its first
    # overflow after 65536 increments, then one per cycle (reload 0xFFFA); a bit every 16 overflows.
    first = 5 + (65536 + 5) // 6                         # cycle of the first overflow
    write_at = 2 + 2 + 2 + 2 + 1
    assert write_at < first
    assert byte == 0x55 and cycle == first + (16 * 11 - 1)   # 11th roll-over: overflow 176


def test_uart_rx_delivery_and_overrun():
    core = make("MOV SCON,#50h; loop: SJMP loop")
    core.rx_push(0x31, 500)
    core.rx_push(0x32, 900)                     # RI still set: lost
    at_cycle(core, 497)
    assert core.cycles == 498 and not core.read_sfr(SCON) & RI
    at_cycle(core, 502)
    assert core.read_sfr(SCON) & RI and core.read_sfr(SBUF) == 0x31
    at_cycle(core, 1000)
    assert core.read_sfr(SBUF) == 0x31 and core.rx_lost == 1


def test_uart_rx_queue_grows_and_keeps_order():
    src = "MOV SCON,#50h; wait: JNB RI,wait; MOV A,SBUF; MOVX @DPTR,A; INC DPTR; CLR RI; SJMP wait"
    core = make(src)
    data = bytes((i * 7) & 0xFF for i in range(6000))
    for i, b in enumerate(data):
        core.rx_push(b, 100 + 200 * i)
    at_cycle(core, 100 + 200 * len(data) + 50)
    assert core.xram[:len(data)].tobytes() == data and core.rx_lost == 0


def test_uart_rx_needs_ren():
    core = make("MOV SCON,#40h; loop: SJMP loop")
    core.rx_push(0x31, 100)
    at_cycle(core, 200)
    assert not core.read_sfr(SCON) & RI and core.rx_lost == 1


def test_uart_echo_program_in_mode1():
    src = """
        MOV TMOD,#20h; MOV TH1,#0FFh; MOV TL1,#0FFh; MOV PCON,#80h; SETB TR1; MOV SCON,#50h
    wait: JNB RI,wait
        CLR RI; MOV A,SBUF; INC A; MOV SBUF,A
    txw: JNB TI,txw
        CLR TI; SJMP wait
    """
    core = make(src)
    bit = 16          # TH1=FF, SMOD=1: 57600 Bd
    for i, b in enumerate(b"abc"):
        core.rx_push(b, 1000 + 200 * i)
    got = []
    while len(got) < 3:
        core.run(NO_LIMIT, until_cycle=5000)
        got += core.tx_pop()
    assert core.uart_bit_cycles() == bit
    assert bytes(b for b, _ in got) == b"bcd"
    assert all(10 * bit <= c - (1000 + 200 * i) <= 11 * bit + 12 for i, (_, c) in enumerate(got))


# ---------------------------------------------------------------------------------------------
# interrupts
# ---------------------------------------------------------------------------------------------

ISR_PROGRAM = """
    LJMP main
    ORG 03h
    INC R4; RETI
    ORG 0Bh
    INC R7; RETI
    ORG 1Bh
    INC R6; RETI
    ORG 30h
main: {setup}
loop: NOP; NOP; NOP; NOP; SJMP loop
"""


def first_entry(core: Core, vector: int, limit: int = 200) -> int:
    for _ in range(limit):
        if core.pc == vector:
            return core.cycles
        core.run(1)
    raise AssertionError(f"vector {vector:#x} not reached")


@pytest.mark.parametrize("timing,entry", [("datasheet", 2 + 8 + 4), ("ucsim", 2 + 8 + 2)])
def test_timer_interrupt_latency(timing, entry):
    # LJMP (2) + 4 MOVs (8) ... SETB TR0 at [10, 11): first increment in cycle 11 overflows (TL0 = FF).
    # datasheet: flag polled in cycle 12 (last cycle of the NOP at [12,13)), LCALL [13,15) -> 15 = 11+4.
    # uCsim: taken after the NOP containing the overflow, 1-cycle vectoring -> 13 = 11+2.
    setup = "MOV TMOD,#02h; MOV TH0,#00h; MOV TL0,#0FFh; MOV IE,#82h; SETB TR0"
    core = make(ISR_PROGRAM.format(setup=setup), irq_timing=timing)
    assert first_entry(core, 0x0B) == entry + 1
    assert core.max_sp == 0x09


def test_high_priority_first_and_reti_lets_one_instruction_run():
    setup = "MOV TMOD,#22h; MOV TH0,#0; MOV TH1,#0; MOV TL0,#0FFh; MOV TL1,#0FFh; MOV IP,#08h; MOV IE,#8Ah; MOV TCON,#50h"
    core = make(ISR_PROGRAM.format(setup=setup))
    pcs = [pc for pc, _ in trace_pcs(core, 20)]
    i = pcs.index(0x1B)                      # T1 (high priority) first though both overflowed together
    assert 0x0B not in pcs[:i]
    j = pcs.index(0x0B)
    # after T1's RETI exactly one main instruction runs before T0 is taken
    assert j == i + 3
    assert pcs[i + 2] not in (0x0B, 0x1B, 0x1C, 0x1D)


def test_same_level_does_not_preempt_but_high_does():
    src = """
        LJMP main
        ORG 0Bh
        LJMP t0isr
        ORG 1Bh
        INC R6; RETI
        ORG 30h
    main: MOV TMOD,#22h; MOV TH1,#0; MOV TL1,#0; MOV IE,#8Ah; MOV IP,#{ip}; SETB TR1; SETB TF0
    loop: SJMP loop
    t0isr: MOV R0,#200
    spin: DJNZ R0,spin
        MOV A,R6; MOV R5,A; RETI
    """
    low = make(src.format(ip="00h"))
    at_cycle(low, 700)
    assert low.iram[5] == 0             # T1 (same level) waited for T0's RETI
    high = make(src.format(ip="08h"))
    at_cycle(high, 700)
    assert high.iram[5] >= 1            # T1 (high) interrupted the T0 handler


IE_WRITES = {   # program -> R3 (R1 when the handler ran: 1 if INC R1 ran first) in datasheet, ucsim timing
    # a byte write to IE: the datasheet delays by one instruction, and so does uCsim (its IE write hook)
    "SETB TF0; MOV IE,#82h; INC R1; INC R2; SJMP $; ORG 0Bh; MOV A,R1; MOV R3,A; RETI": (1, 1),
    "SETB TF0; MOV IE,#02h; ORL IE,#80h; INC R1; INC R2; SJMP $; ORG 0Bh; MOV A,R1; MOV R3,A; RETI": (1, 1),
    # a bit write to IE (SETB ET0) or a write to IP: the datasheet delays, uCsim does not
    "SETB TF0; MOV IE,#80h; SETB ET0; INC R1; INC R2; SJMP $; ORG 0Bh; MOV A,R1; MOV R3,A; RETI": (1, 0),
    "SETB TF0; SETB ET0; MOV IP,#02h; SETB EA; INC R1; INC R2; SJMP $; ORG 0Bh; MOV A,R1; MOV R3,A; RETI": (1, 0),
}


@pytest.mark.parametrize("src", sorted(IE_WRITES))
def test_ie_write_delays_interrupt_one_instruction_as_each_timing_says(src):
    # (tests/emulator/test_cpu_ucsim.py runs the same programs in uCsim)
    for timing, expected in zip(("datasheet", "ucsim"), IE_WRITES[src], strict=True):
        core = make(src, irq_timing=timing)
        core.run(9)
        assert core.iram[3] == expected, timing


def test_software_set_flag_latency():
    # datasheet: TF0 set by SETB in cycle 1 is polled in cycle 2, the last cycle of INC R1 -> R1 == 1 in
    # the handler; uCsim takes it right after the SETB.
    src = "MOV IE,#82h; SETB TF0; INC R1; INC R2; SJMP $; ORG 0Bh; MOV A,R1; MOV R3,A; RETI"
    for timing, expected in (("datasheet", 1), ("ucsim", 0)):
        core = make(src, irq_timing=timing)
        core.run(7)
        assert core.iram[3] == expected, timing


def test_serial_interrupt_on_received_byte():
    src = "LJMP main; ORG 23h; MOV R5,SBUF; CLR RI; RETI; ORG 30h; main: MOV SCON,#50h; MOV IE,#90h; SJMP $"
    core = make(src)
    core.rx_push(0x99, 1001)
    at_cycle(core, 1100)
    assert core.iram[5] == 0x99 and not core.read_sfr(SCON) & RI


def test_external_interrupt_edge_and_level():
    core = make(ISR_PROGRAM.format(setup="SETB IT0; MOV IE,#81h"))
    at_cycle(core, 100)
    assert core.iram[4] == 0
    core.port_pins[3] &= ~0x04 & 0xFF       # falling edge on INT0
    at_cycle(core, 200)
    assert core.iram[4] == 1                # once per edge
    core.port_pins[3] |= 0x04
    core.port_pins[3] &= ~0x04 & 0xFF
    at_cycle(core, 300)
    assert core.iram[4] == 1                # pins are sampled at run() calls: high-and-low-again is no edge
    core.port_pins[3] |= 0x04
    at_cycle(core, 310)
    core.port_pins[3] &= ~0x04 & 0xFF
    at_cycle(core, 400)
    assert core.iram[4] == 2
    level = make(ISR_PROGRAM.format(setup="MOV IE,#81h"))
    level.port_pins[3] &= ~0x04 & 0xFF       # held low: taken again and again
    at_cycle(level, 200)
    assert level.iram[4] > 5 and level.read_sfr(TCON) & IE0


# ---------------------------------------------------------------------------------------------
# idle and power-down
# ---------------------------------------------------------------------------------------------

IDLE_PROGRAM = """
    LJMP main
    ORG 0Bh
    INC R7; RETI
    ORG 23h
    JNB RI,tx; CLR RI; MOV A,SBUF; MOV R5,A; RETI
tx: CLR TI; RETI
    ORG 40h
main: MOV TMOD,#22h; MOV TH0,#06h; MOV TH1,#0FDh; MOV TL1,#0FDh; MOV SCON,#50h; MOV TCON,#50h
    MOV IE,#92h
sleep: ORL PCON,#01h
    INC R6
    SJMP sleep
"""


def snapshot(core: Core) -> tuple:
    core.sync()
    return (core.pc, core.cycles, core.instructions, core.iram.tobytes(), core.sfr.tobytes())


def test_idle_fast_forward_matches_stepping_idle_cycles():
    fast, slow = make(IDLE_PROGRAM), make(IDLE_PROGRAM)
    slow.idle_fast_forward = False
    for c in (fast, slow):
        c.rx_push(0x42, 30_011)
    for stop in (999, 5_000, 30_000, 30_500, 100_003):
        assert fast.run(NO_LIMIT, until_cycle=stop) == slow.run(NO_LIMIT, until_cycle=stop) == STOP_CYCLE
        assert snapshot(fast) == snapshot(slow)
    assert fast.iram[7] == ((100_003 - 20) // 250) & 0xFF     # one tick per 250 cycles (R7 wraps)
    assert fast.iram[5] == 0x42               # woken by the received byte
    assert fast.instructions < 100_003 // 250 * 6   # asleep between ticks: few instructions ran


def test_idle_fast_forward_sleeps_between_ticks_for_long_emulated_spans():
    """54 s of emulated time, 200 000 ticks: the CPU wakes once per tick and runs exactly the tick's
    instructions (no instruction executes while idle), and the span ends at the cycle asked for. What the
    fast-forward saves in host time is measured by bench/idle_fast_forward.py, not asserted here."""
    core = make(IDLE_PROGRAM)
    assert core.run(NO_LIMIT, until_cycle=1_000) == STOP_CYCLE   # set up, asleep between two ticks
    start_cycles, start_instructions, ticks_before = core.cycles, core.instructions, int(core.iram[6])
    assert core.idle
    until = 50_000_000
    assert core.run(NO_LIMIT, until_cycle=until) == STOP_CYCLE
    ticks = (until - 20) // 250 - (start_cycles - 20) // 250   # timer 0 overflows every 250 cycles
    assert core.iram[7] == ((until - 20) // 250) & 0xFF
    assert core.iram[6] == (ticks_before + ticks) & 0xFF       # one wake-up (INC R6) per tick
    # per tick: INC R7, RETI (the handler), INC R6, SJMP, ORL PCON (back to sleep)
    assert core.instructions - start_instructions == 5 * ticks
    assert until <= core.cycles < until + 4 and core.idle


def test_power_down_stops_until_reset():
    core = make("MOV R0,#1; SETB EA; SETB EX0; SETB IT0; ORL PCON,#02h; MOV R0,#2")
    assert core.run(NO_LIMIT) == STOP_POWERDOWN
    assert core.powered_down and core.iram[0] == 1
    assert core.run(NO_LIMIT) == STOP_POWERDOWN and core.iram[0] == 1
    core.port_pins[3] &= ~0x04 & 0xFF      # an INT0 edge does not end power-down on the AT89C52
    assert core.run(NO_LIMIT) == STOP_POWERDOWN and core.iram[0] == 1 and core.pc == 11
    core.reset()
    assert core.run(1) == STOP_LIMIT and not core.powered_down


def test_idle_with_nothing_to_wake_runs_to_until_cycle():
    core = make("ORL PCON,#01h; INC R0")
    assert core.run(NO_LIMIT, until_cycle=1_000_000) == STOP_CYCLE
    assert core.idle and core.cycles == 1_000_000 and core.iram[0] == 0
    assert core.run(NO_LIMIT) == STOP_CYCLE and core.cycles == 1_000_000   # no limit: returns at once


# ---------------------------------------------------------------------------------------------
# ports
# ---------------------------------------------------------------------------------------------

def test_port_reads_pins_rmw_reads_latch():
    core = make("MOV A,P1; MOV R0,A; ORL P1,#00h; ANL P1,#0F0h; MOV C,P1.7; MOV 20h.0,C; CPL P1.0; "
                "MOV A,P1; MOV R1,A; INC P1; DJNZ P1,next; next: SETB P1.3")
    core.port_pins[1] = 0x0F             # a device pulls P1.4..P1.7 low
    core.run(9)
    assert core.iram[0] == 0x0F          # MOV A,P1 reads the pins
    assert core.iram[0x20] & 1 == 0      # MOV C,P1.7 reads the pin (latch 1, pin 0)
    assert core.iram[1] == 0x01          # latch F1 & pins 0F
    assert int(core.sfr[0x10]) == 0xF1   # ORL/ANL/CPL worked on the latch, not on the pins
    core.run(3)
    assert int(core.sfr[0x10]) == 0xF9   # INC/DJNZ/SETB: latch F1 -> F2 -> F1 -> F9


def test_watch_mask_stops_after_the_writing_instruction():
    core = make("MOV P1,#0FEh; MOV P1,#0FEh; MOV P1,#0BEh; MOV P1,#0BFh; SJMP $")
    core.watch_mask[1] = 0x01
    assert core.run(NO_LIMIT, until_cycle=100) == STOP_PORT
    assert core.instructions == 1 and int(core.sfr[0x10]) == 0xFE
    assert core.run(NO_LIMIT, until_cycle=100) == STOP_PORT      # bit 6 change is not watched
    assert core.instructions == 4
    assert core.run(NO_LIMIT, until_cycle=100) == STOP_CYCLE


def test_no_interrupt_when_ea_clear_and_ie_bits():
    core = make(ISR_PROGRAM.format(setup="MOV TMOD,#02h; MOV IE,#02h; SETB TR0"))
    at_cycle(core, 2000)
    assert core.iram[7] == 0
    assert int(core.sfr[IE - 0x80]) == 0x02
    assert np.all(core.sfr[[TH1 - 0x80, TL1 - 0x80]] == 0)
    assert core.read_sfr(PCON) == 0
