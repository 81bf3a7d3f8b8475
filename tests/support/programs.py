"""Hand-written 8051 programs the emulator's tests share (assembled by tests/support/cpu_asm.py)."""

from __future__ import annotations

from tests.support.cpu_asm import assemble

# Timer 0 in mode 1 reloaded in its ISR (every 2000 cycles and the few its ISR stops it for; low priority),
# timer 2 auto-reloading (every 4096 cycles from RCAP2 = 0F000h; high priority, PT2), main sending bytes
# 0..15 polled with JBC TI at 9600 Bd from timer 1 in mode 2 (TH1 = 0FDh, SMOD = 0), then (with `idle`)
# idling twice until an interrupt wakes it (PCON.IDL), and again. The events interleave: overflows inside the
# other ISR, TI while an ISR runs, idle woken by either interrupt.
TIMERS_UART = """
    ORG 0
    LJMP main
    ORG 0Bh
    LJMP t0_isr
    ORG 2Bh
    CLR TF2
    INC 31h
    RETI
t0_isr:
    CLR TR0
    MOV TL0,#30h
    MOV TH0,#0F8h
    SETB TR0
    INC 30h
    RETI
    ORG 40h
main:
    MOV SP,#50h
    MOV TMOD,#21h
    MOV TH1,#0FDh
    MOV TL1,#0FDh
    MOV SCON,#50h
    MOV RCAP2L,#00h
    MOV RCAP2H,#0F0h
    MOV IP,#20h
    MOV IE,#0A2h
    MOV T2CON,#04h
    MOV TCON,#50h
    MOV R0,#0
loop:
    MOV SBUF,R0
wait:
    JBC TI,sent
    SJMP wait
sent:
    INC R0
    CJNE R0,#10h,loop
    MOV R0,#0
    REST
    REST
    SJMP loop
"""


def timers_uart_program(idle: bool) -> bytes:
    """TIMERS_UART; with `idle`, the rest between bursts is PCON.IDL (ORL PCON,#01h), else three NOPs in
    its place (the same addresses)."""
    rest = "ORL PCON,#01h" if idle else "NOP\n    NOP\n    NOP"
    return assemble(TIMERS_UART.replace("REST", rest))
