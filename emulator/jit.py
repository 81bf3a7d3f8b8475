"""The emulator's compiled functions: one decorator (`@compiled`), and a numba cache that cannot go stale.

numba's cache (`cache=True`) checks only the source file of the function it loads (its modification time
and size). But a compiled function carries the machine code of every function it calls and the value of
every global it reads, whatever module they come from: the run loop in core.py holds the code of uart.py,
timers.py, interrupts.py and the devices, and the constants of sfr.py, opcodes.py, cpustate.py, pins.py.
An edit of uart.py alone would leave core._run's cached machine code as it was, and the next run would
execute the old UART. So every compiled function of the emulator is keyed by one hash over all the
modules of COMPILED_MODULES (their text, not their time stamps): when the hash stamped in a numba cache
directory differs, that directory's cache files (numba's `.nbi` index and `.nbc` data files) are removed
before any of them is loaded, and numba compiles afresh and saves under the new stamp. Wherever numba
puts the cache (`__pycache__`, NUMBA_CACHE_DIR, the user-wide fallback), the directory comes from numba
(`dispatcher.stats.cache_path`) and holds only this package's files. tests/test_jit.py checks that every
module the compiled code draws from is in the list, and that an edit of a callee's module reaches its
caller's cached code.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

from numba import njit

STAMP_NAME = "compiled-sources.sha256"   # in each cache directory: the key its cache files were made under

# Every module whose functions or constants the compiled code uses (paths relative to the package),
# this one included (it decides the compile options).
COMPILED_MODULES = (
    "jit.py",
    "sfr.py",
    "pins.py",
    "cpustate.py",
    "opcodes.py",
    "interrupts.py",
    "timers.py",
    "uart.py",
    "core.py",
    "devices/base.py",
    "devices/bus.py",
    "devices/eeprom24c256.py",
    "devices/stepper.py",
)


class StaleCacheError(RuntimeError):
    """A cache directory holds code compiled from other sources and its files cannot be removed."""


class CompiledSet:
    """The compiled functions of one package, cached under the hash of `modules` (relative to `root`)."""

    def __init__(self, root: Path, modules: Iterable[str]):
        self.root = Path(root)
        self.modules = tuple(modules)
        self._key: str | None = None
        self._checked: set[str] = set()

    @property
    def key(self) -> str:
        """sha256 over the modules' names and text (read once per process)."""
        if self._key is None:
            h = hashlib.sha256()
            for name in self.modules:
                h.update(name.encode() + b"\0" + (self.root / name).read_bytes() + b"\0")
            self._key = h.hexdigest()
        return self._key

    def __call__(self, fn=None, *, inline: str = "never"):
        """`@compiled` or `@compiled(inline="always")`: numba nopython, cached, no reference counting (the
        compiled code handles only numpy arrays and scalars)."""
        if fn is None:
            return lambda f: self(f, inline=inline)
        dispatcher = njit(cache=True, _nrt=False, inline=inline)(fn)
        self._make_fresh(dispatcher.stats.cache_path)
        return dispatcher

    def _make_fresh(self, cache_path: str) -> None:
        """Before the first function of a cache directory can be loaded: drop its files if they were
        compiled from other sources, and stamp it with the current key."""
        if cache_path in self._checked:
            return
        self._checked.add(cache_path)
        directory = Path(cache_path)
        stamp = directory / STAMP_NAME
        try:
            if stamp.read_text() == self.key:
                return
        except OSError:
            pass
        try:
            for path in list(directory.glob("*.nbi")) + list(directory.glob("*.nbc")):
                path.unlink(missing_ok=True)
            directory.mkdir(parents=True, exist_ok=True)
            partial = directory / f"{STAMP_NAME}.{os.getpid()}"
            partial.write_text(self.key)
            os.replace(partial, stamp)     # never a half-written stamp for another process
        except OSError as e:
            raise StaleCacheError(f"{directory}: numba cache compiled from other sources, cannot clear it "
                                  f"({e})") from e


compiled = CompiledSet(Path(__file__).resolve().parent, COMPILED_MODULES)
