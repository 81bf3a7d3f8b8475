"""Requirements the project does not meet yet, each with its reason and the issue that tracks it.

One place, used strictly: a test that meets one of these expects exactly these failures, so a new
failure still fails it, and when a requirement starts to hold the test fails too ("XPASS(strict)" or
"no longer fails") until its entry here is removed.
"""

# The scenarios' expectation names (rig/world/scenario.py) that are known to fail, with why.
KNOWN_FAILING_EXPECTATIONS: dict[str, str] = {}

# Differential programs against uCsim (tests/emulator/test_cpu_ucsim.py) that depart from it today: the
# instruction count (uCsim's `step`) of the first departure, with why.
KNOWN_UCSIM_DEPARTURES: dict[str, tuple[int, str]] = {
    "jbc_ti_timer0_timer2_9600": (
        34925,
        "issue 21 item 6: tests/support/programs.py's TIMERS_UART without idle (timer 0 mode 1 reloaded in its "
        "ISR, timer 2 auto-reload at high priority, TI polled with JBC at 9600 Bd from timer 1 mode 2, uCsim's "
        "timing): the emulator's byte has TI at cycle 69650 (160 timer-1 overflows after its SBUF write) and "
        "its JBC TI starting at 69649 finds it set, while uCsim's does not; timer 2 overflows at 69653 and "
        "uCsim vectors to it one instruction earlier than the emulator (after its SJMP, the emulator after "
        "INC R0 and CJNE). Not JBC's bit read phase: uCsim's JBC reads its bit before its first tick, JNB "
        "after it (its s51.src/jmp.cc), but a JBC that sees TI 2 cycles later makes the bytes before this "
        "one depart, and 1 cycle later still sees this one. The cause is not found"),
}
