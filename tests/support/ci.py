"""On CI a test that needs SDCC or uCsim fails when the tool is missing instead of skipping: a CI image
without the toolchain must not pass by running nothing of the firmware (tests/conftest.py applies it)."""

from __future__ import annotations

import shutil
from collections.abc import Callable, Iterable, Mapping

# marker -> (the program it needs, what to install)
TOOLS = {"sdcc": ("sdcc", "SDCC (Debian package sdcc)"), "ucsim": ("s51", "uCsim (Debian package sdcc-ucsim)")}


def on_ci(env: Mapping[str, str]) -> bool:
    return env.get("CI", "").lower() == "true"


def missing_tools(markers: Iterable[str], which: Callable[[str], str | None] = shutil.which) -> list[str]:
    """What the test's markers need that is not on PATH."""
    return [TOOLS[m][1] for m in dict.fromkeys(markers) if m in TOOLS and which(TOOLS[m][0]) is None]


def ci_failure(markers: Iterable[str], env: Mapping[str, str],
               which: Callable[[str], str | None] = shutil.which) -> str | None:
    """The message a skipped test fails with on CI, or None (not on CI, or its tools are there)."""
    if not on_ci(env):
        return None
    missing = missing_tools(markers, which)
    if not missing:
        return None
    return f"CI=true and {', '.join(missing)} not installed: this test needs it and must not be skipped on CI"
