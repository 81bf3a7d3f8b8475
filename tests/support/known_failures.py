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
}
