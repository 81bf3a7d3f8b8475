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
        49975,
        "issue 21 item 6: tests/support/programs.py's TIMERS_UART without idle (timer 0 mode 1 reloaded in its "
        "ISR, timer 2 auto-reload at high priority, TI polled with JBC at 9600 Bd from timer 1 mode 2): at "
        "cycle 99667 the emulator's JBC TI finds TI set (its byte's TI at 99668, 160 timer-1 overflows after "
        "the SBUF write at 99190) while uCsim's loops on to about cycle 99713; every earlier byte agrees. Not "
        "JBC's bit read phase (uCsim reads JBC's bit before its first tick, JNB's after: a later read for JBC "
        "makes the earlier bytes depart); the cause is not found"),
}
