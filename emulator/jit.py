"""The emulator's compiled functions: one decorator (`@compiled`), a numba cache that cannot go stale, and an
ahead-of-time compiled module that starts without numba.

numba's cache (`cache=True`) checks only the source file of the function it loads (its modification time
and size). But a compiled function carries the machine code of every function it calls and the value of
every global it reads, whatever module they come from: the run loop in cpu.py holds the code of uart.py,
timers.py, interrupts.py and the devices, and the constants of sfr.py, opcodes.py, cpustate.py, pins.py.
An edit of uart.py alone would leave cpu._run's cached machine code as it was, and the next run would
execute the old UART. So every compiled function of the emulator is keyed by one hash over all the
modules of COMPILED_MODULES (their text, not their time stamps): when the hash stamped in a numba cache
directory differs, that directory's cache files (numba's `.nbi` index and `.nbc` data files) are removed
before any of them is loaded, and numba compiles afresh and saves under the new stamp. Wherever numba
puts the cache (`__pycache__`, NUMBA_CACHE_DIR, the user-wide fallback), the directory comes from numba
(`dispatcher.stats.cache_path`) and holds only this package's files. tests/test_jit.py checks that every
module the compiled code draws from is in the list, and that an edit of a callee's module reaches its
caller's cached code.

Start-up. Even with a warm cache, numba costs a process about 1.5 s before the first instruction runs: its
import, then its compiler's target initialisation when the first cached function loads. So `@compiled`
gives a `CompiledFunction` and numba is imported only when one is first called (or its dispatcher asked
for); the functions Python code calls are declared `@compiled(entry=True)`, and emulator/aot.py builds them,
with numba's own AOT compiler (numba.pycc), into one extension module keyed like the cache (the same
sources, plus the numba, llvmlite, numpy and Python it was built with). A fresh module is loaded instead
of numba: the same machine code from the same compiler, without the compiler. A missing, stale or
unloadable module, or EMULATOR_AOT=0, leaves everything to numba, as before. The first call of any
function that is not in the module brings numba in for the whole set: `materialize()` makes the
dispatchers and puts them in place of the CompiledFunction objects in this package's modules, so that numba,
which reads a caller's globals when it compiles it, sees dispatchers (and inlines the `inline="always"`
ones).
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import sys
from collections.abc import Iterable
from pathlib import Path

STAMP_NAME = "compiled-sources.sha256"   # in each cache directory: the key its cache files were made under
AOT_ENV = "EMULATOR_AOT"                 # "0": never load the ahead-of-time module (numba for everything)
AOT_PREFIX = "entries_aot_"              # the module's name: AOT_PREFIX + its key's first 16 hex digits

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
    "cpu.py",
    "devices/base.py",
    "devices/bus.py",
    "devices/eeprom24c256.py",
    "devices/stepper.py",
    "devices/wiring.py",
)
# What the machine code also depends on: these packages' version files (numpy: the C API the module is
# built against)
TOOLCHAIN_FILES = (("numba", "_version.py"), ("llvmlite", "_version.py"), ("numpy", "version.py"))


class StaleCacheError(RuntimeError):
    """A cache directory holds code compiled from other sources and its files cannot be removed."""


def aot_allowed() -> bool:
    """False when the environment says EMULATOR_AOT=0 (numba for everything)."""
    return os.environ.get(AOT_ENV, "1") != "0"


class CompiledFunction:
    """What `@compiled` makes of a function: called from Python, it runs the ahead-of-time module's machine
    code for it when there is one (entries only), numba's otherwise. Other attributes (`signatures`,
    `stats`, ...) are the numba dispatcher's."""

    def __init__(self, owner: CompiledSet, fn, inline: str, entry: bool):
        self.owner, self.py_func, self.inline, self.entry = owner, fn, inline, entry
        self.dispatcher_ = None
        self._call = self._first_call
        self.__name__, self.__qualname__ = fn.__name__, fn.__qualname__
        self.__module__, self.__doc__, self.__wrapped__ = fn.__module__, fn.__doc__, fn

    def __call__(self, *args):
        return self._call(*args)

    def _first_call(self, *args):
        self._call = self.owner.implementation(self)
        return self._call(*args)

    @property
    def export_name(self) -> str:
        """Its name in the ahead-of-time module (a C identifier, unique in the package)."""
        return f"{self.__module__.replace('.', '_')}__{self.__name__}"

    @property
    def dispatcher(self):
        """numba's dispatcher for it (numba is brought in for the whole set)."""
        self.owner.materialize()
        return self.dispatcher_

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __repr__(self) -> str:
        return f"<compiled {self.__module__}.{self.__qualname__}>"


class LazyIntrinsic:
    """A numba intrinsic made only when numba is brought in (`CompiledSet.intrinsic`): `make()` imports numba
    and returns it; `materialize()` puts it in place of this object in the package's modules."""

    def __init__(self, owner: CompiledSet, make):
        self.owner, self.make, self.__name__ = owner, make, make.__name__
        self.made = None

    def __call__(self, *args):
        raise TypeError(f"{self.__name__} is a numba intrinsic: it is called from compiled code only")


class CompiledSet:
    """The compiled functions of one package, cached under the hash of `modules` (relative to `root`);
    with `aot=True`, its entries may come from an ahead-of-time module built by emulator/aot.py."""

    def __init__(self, root: Path, modules: Iterable[str], aot: bool = False):
        self.root = Path(root).resolve()
        self.modules = tuple(modules)
        self.aot = aot
        self.functions: list[CompiledFunction] = []
        self.intrinsics: list[LazyIntrinsic] = []
        self._key: str | None = None
        self._aot_key: str | None = None
        self._checked: set[str] = set()
        self._njit = None                 # numba.njit once materialize() has run
        self._aot_module = False          # not looked for yet; then the module or None

    @property
    def key(self) -> str:
        """sha256 over the modules' names and text (read once per process)."""
        if self._key is None:
            h = hashlib.sha256()
            for name in self.modules:
                h.update(name.encode() + b"\0" + (self.root / name).read_bytes() + b"\0")
            self._key = h.hexdigest()
        return self._key

    @property
    def aot_key(self) -> str:
        """The key, the compiler's and numpy's version files and the Python ABI: what the ahead-of-time
        module's machine code was made from."""
        if self._aot_key is None:
            h = hashlib.sha256(self.key.encode() + b"\0" + sys.implementation.cache_tag.encode() + b"\0"
                               + importlib.machinery.EXTENSION_SUFFIXES[0].encode() + b"\0")
            for package, name in TOOLCHAIN_FILES:
                spec = importlib.util.find_spec(package)
                if spec is None or not spec.submodule_search_locations:
                    raise ModuleNotFoundError(f"{package} is not installed")
                h.update(Path(spec.submodule_search_locations[0], name).read_bytes() + b"\0")
            self._aot_key = h.hexdigest()
        return self._aot_key

    def __call__(self, fn=None, *, inline: str = "never", entry: bool = False):
        """`@compiled`, `@compiled(inline="always")` or `@compiled(entry=True)` (Python code calls it):
        numba nopython, cached, no reference counting (the compiled code handles only numpy arrays and
        scalars)."""
        if fn is None:
            return lambda f: self(f, inline=inline, entry=entry)
        function = CompiledFunction(self, fn, inline, entry)
        self.functions.append(function)
        if self.materialized:            # numba is in already: the module's global is the dispatcher
            self._make_dispatcher(function)
            return function.dispatcher_
        return function

    def intrinsic(self, make) -> LazyIntrinsic:
        """A numba intrinsic for the compiled functions: `make()` (which may import numba) returns it."""
        lazy = LazyIntrinsic(self, make)
        self.intrinsics.append(lazy)
        if self.materialized:            # numba is in already: the module's global is the intrinsic
            lazy.made = make()
            return lazy.made
        return lazy

    @property
    def materialized(self) -> bool:
        """True once numba has been brought in (dispatchers made, in place of the functions)."""
        return self._njit is not None

    def materialize(self) -> None:
        """Import numba, make every function's dispatcher and put the dispatchers in place of the
        CompiledFunction objects in the package's modules (numba reads a caller's globals when it compiles
        it)."""
        if self.materialized:
            return
        from numba import njit

        self._njit = njit
        for function in self.functions:
            self._make_dispatcher(function)
        for lazy in self.intrinsics:
            lazy.made = lazy.make()
        prefix = str(self.root) + os.sep
        for module in list(sys.modules.values()):
            path = getattr(module, "__file__", None)
            if not path or not os.path.realpath(path).startswith(prefix):
                continue
            namespace = vars(module)
            for name, value in list(namespace.items()):
                if isinstance(value, CompiledFunction) and value.owner is self:
                    namespace[name] = value.dispatcher_
                elif isinstance(value, LazyIntrinsic) and value.owner is self:
                    namespace[name] = value.made

    def _make_dispatcher(self, function: CompiledFunction) -> None:
        dispatcher = self._njit(cache=True, _nrt=False, inline=function.inline)(function.py_func)
        self._make_fresh(dispatcher.stats.cache_path)
        function.dispatcher_ = dispatcher

    def implementation(self, function: CompiledFunction):
        """What a call of `function` from Python runs: the ahead-of-time module's function for an entry
        while numba is not in and the module is fresh, numba's dispatcher otherwise."""
        if function.entry and not self.materialized:
            module = self.aot_module()
            if module is not None:
                found = getattr(module, function.export_name, None)
                if found is not None:
                    return found
        return function.dispatcher

    # ----- the ahead-of-time module -----
    def aot_directory(self) -> Path:
        """Where the module is built and looked for: beside numba's cache of this package
        (NUMBA_CACHE_DIR/<package>-aot, or the package's __pycache__ when writable, else the user's cache)."""
        base = os.environ.get("NUMBA_CACHE_DIR")
        if base:
            return Path(base) / f"{self.root.name}-aot"
        in_tree = self.root / "__pycache__"
        if os.access(in_tree if in_tree.exists() else self.root, os.W_OK):
            return in_tree
        cache_home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        return Path(cache_home) / f"{self.root.name}-aot"

    def aot_name(self) -> str:
        return AOT_PREFIX + self.aot_key[:16]

    def aot_path(self) -> Path:
        return self.aot_directory() / (self.aot_name() + importlib.machinery.EXTENSION_SUFFIXES[0])

    def aot_module(self):
        """The fresh ahead-of-time module, loaded once; None when it is disabled, missing or unloadable."""
        if self._aot_module is False:
            self._aot_module = None
            if self.aot and aot_allowed():
                try:
                    path = self.aot_path()
                    if path.is_file():
                        spec = importlib.util.spec_from_file_location(self.aot_name(), path)
                        module = importlib.util.module_from_spec(spec)
                        spec.loader.exec_module(module)
                        self._aot_module = module
                except (ImportError, OSError):
                    self._aot_module = None      # built for another numpy or platform: numba instead
        return self._aot_module

    def engine(self) -> str:
        """Which compiled code a new process of this environment runs (for benchmarks and tools)."""
        if not aot_allowed():
            return f"numba ({AOT_ENV}=0)"
        path = self.aot_path()
        return f"ahead-of-time module {path}" if path.is_file() else "numba (no fresh ahead-of-time module)"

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


compiled = CompiledSet(Path(__file__).resolve().parent, COMPILED_MODULES, aot=True)
