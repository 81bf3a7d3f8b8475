"""SIGTERM and SIGHUP end a command as Ctrl-C (SIGINT) does: the run's log is closed and readable, the
emulated EEPROM file kept, and `rig` exits 128 + the signal's number (130, 143, 129) with one line.

While a command runs, the three signals raise ``Interrupted`` (a KeyboardInterrupt, so every path that
cleans up after Ctrl-C cleans up after them too: rig/run/runner.py closes the log and keeps the EEPROM
file). Only the first one does: a second signal during that cleanup is noted and ignored, so the log is
not cut in the middle of its closing (SIGKILL still ends the process at once).
"""

from __future__ import annotations

import signal
from collections.abc import Iterator
from contextlib import contextmanager

HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Interrupted(KeyboardInterrupt):
    """The command was stopped by a signal (its number in ``signum``)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def exit_code(e: KeyboardInterrupt) -> int:
    return 128 + (e.signum if isinstance(e, Interrupted) else signal.SIGINT)


def name(e: KeyboardInterrupt) -> str:
    return signal.Signals(e.signum).name if isinstance(e, Interrupted) else "SIGINT"


@contextmanager
def interruptible() -> Iterator[None]:
    """While the block runs, SIGINT, SIGTERM and SIGHUP raise Interrupted (once); the handlers before
    are put back after it (a test calling rig's main in process keeps its own)."""
    raised = False

    def handler(signum, _frame):
        nonlocal raised
        if raised:
            return
        raised = True
        raise Interrupted(signum)

    try:
        before = {s: signal.signal(s, handler) for s in HANDLED}
    except ValueError:   # not the main thread: signals are the main thread's business
        yield
        return
    try:
        yield
    finally:
        for s, h in before.items():
            signal.signal(s, h)
