"""The AT89C52 board's fixed figures the rig relies on, written once (tests/firmware/test_contract.py compares them
with firmware/include/ and the emulator)."""

CLOCK_HZ = 11_059_200  # crystal (pins.h CLOCK_HZ): the UART baud divisors assume it
CLOCKS_PER_MACHINE_CYCLE = 12
CODE_SIZE = 8192  # on-chip flash
UART_RX_RING = 64  # uart.h: the firmware's receive and transmit rings (bytes)
UART_TX_RING = 64
STEP_BUDGET_S = 0.003  # the paper's real-time bound on one learning step
STEP_BUDGET_CYCLES = int(STEP_BUDGET_S * CLOCK_HZ / CLOCKS_PER_MACHINE_CYCLE)  # 2764 machine cycles
