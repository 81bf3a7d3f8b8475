"""The emulator's compiled functions: one decorator (`@compiled`), a numba cache that cannot go stale, and the
entries run as C (emulator/cgen.py) where a C compiler is, so that a process starts without numba.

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

Start-up and the double compile. Even with a warm cache, numba costs a process about 1.5 s before the first
instruction runs (its import, its compiler's target initialisation), and a fresh machine compiles the whole
set once to find the signatures. So `@compiled` gives a `CompiledFunction` and numba is imported only when one
is first called (or its dispatcher asked for); the functions Python code calls are declared
`@compiled(entry=True)`, and where a C compiler exists emulator/cgen.py (attached to the set by
emulator/core.py: `cgen.attach`) translates them and everything they
call into C (emulator/native.py's translator, the same Python), compiles that once into one shared object
keyed by the same sources (plus the translator and the compiler) and a call from Python runs it through
ctypes: numba is not imported. Without a compiler (and no fresh object), with EMULATOR_AOT=0, or for a
function that is not an entry, numba runs everything, as before: `materialize()` makes the dispatchers and
puts them in place of the CompiledFunction objects in this package's modules, so that numba, which reads a
caller's globals when it compiles it, sees dispatchers (and inlines the `inline="always"` ones).
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Iterable
from pathlib import Path

STAMP_NAME = "compiled-sources.sha256"   # in each cache directory: the key its cache files were made under
AOT_ENV = "EMULATOR_AOT"                 # "0": never the C entries (emulator/cgen.py): numba for everything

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


class StaleCacheError(RuntimeError):
    """A cache directory holds code compiled from other sources and its files cannot be removed."""


def aot_allowed() -> bool:
    """False when the environment says EMULATOR_AOT=0 (numba for everything, the C entries never)."""
    return os.environ.get(AOT_ENV, "1") != "0"


class CompiledFunction:
    """What `@compiled` makes of a function: called from Python, it runs the C entries' code for it when there
    is one (entries only: emulator/cgen.py), numba's otherwise. Other attributes (`signatures`,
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
        """Its name in the C entries' object (a C identifier, unique in the package)."""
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
    """The compiled functions of one package, cached under the hash of `modules` (relative to `root`); once a
    C back end is attached (emulator/cgen.py's `attach`, with the entries' parameter types), its entries may
    run as C."""

    def __init__(self, root: Path, modules: Iterable[str]):
        self.root = Path(root).resolve()
        self.modules = tuple(modules)
        self.c_back_end = None            # the module that runs the entries as C (emulator/cgen.py), or None
        self.c_types: dict | None = None  # the entries' parameter types for it
        self.functions: list[CompiledFunction] = []
        self.intrinsics: list[LazyIntrinsic] = []
        self._key: str | None = None
        self._checked: set[str] = set()
        self._njit = None                 # numba.njit once materialize() has run
        self._c_entries = False           # not looked for yet; then emulator/cgen.py's CEntries or None

    @property
    def key(self) -> str:
        """sha256 over the modules' names and text (read once per process)."""
        if self._key is None:
            h = hashlib.sha256()
            for name in self.modules:
                h.update(name.encode() + b"\0" + (self.root / name).read_bytes() + b"\0")
            self._key = h.hexdigest()
        return self._key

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
        """What a call of `function` from Python runs: the C entries' caller for an entry while numba is not in
        and the C entries are there, numba's dispatcher otherwise."""
        if function.entry and not self.materialized:
            found = self.c_entries()
            if found is not None and function.export_name in found.callers:
                return found.callers[function.export_name]
        return function.dispatcher

    # ----- the C entries -----
    def aot_directory(self) -> Path:
        """Where the compiled objects (the C entries, the native engine's images) are built and looked for:
        beside numba's cache of this package (NUMBA_CACHE_DIR/<package>-aot, or the package's __pycache__
        when writable, else the user's cache)."""
        base = os.environ.get("NUMBA_CACHE_DIR")
        if base:
            return Path(base) / f"{self.root.name}-aot"
        in_tree = self.root / "__pycache__"
        if os.access(in_tree if in_tree.exists() else self.root, os.W_OK):
            return in_tree
        cache_home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        return Path(cache_home) / f"{self.root.name}-aot"

    def c_entries(self):
        """The entries as C (the attached back end, emulator/cgen.py: built on first use where a C compiler
        is), loaded once; None when disabled (EMULATOR_AOT=0), when no back end is attached, or when there is
        no fresh object and it cannot be built here (no compiler, or the build failed: said in one line)."""
        if self._c_entries is False:
            self._c_entries = None
            back_end = self.c_back_end
            if back_end is not None and aot_allowed():
                try:
                    self._c_entries = back_end.load(self)
                except back_end.CBuildError as exc:
                    print(f"note: {exc}; the emulator runs on numba", file=sys.stderr)
        return self._c_entries

    def engine(self) -> str:
        """Which compiled code a new process of this environment runs (for benchmarks and tools)."""
        if not aot_allowed():
            return f"numba ({AOT_ENV}=0)"
        back_end = self.c_back_end
        if back_end is None:
            return "numba (no C back end attached: emulator/cgen.py)"
        cc = back_end.compiler()
        if cc is None:
            return "numba (no C compiler)"
        path = back_end.library_path(self, cc)
        return f"C entries {path}" if path.is_file() else f"C entries (to build: {path})"

    def _numba_stamp(self) -> str:
        """What a numba cache directory's files were made under: the sources' key and the numba and llvmlite
        that compiled them (numba's own index checks neither llvmlite nor the callees' sources, and an older
        llvmlite cannot read a newer one's bitcode: two virtual environments of one checkout share the
        package's __pycache__)."""
        import llvmlite
        import numba

        return f"{self.key} numba {numba.__version__} llvmlite {llvmlite.__version__}"

    def _make_fresh(self, cache_path: str) -> None:
        """Before the first function of a cache directory can be loaded: drop its files if they were
        compiled from other sources or by another numba or llvmlite, and stamp it (_numba_stamp)."""
        if cache_path in self._checked:
            return
        self._checked.add(cache_path)
        directory = Path(cache_path)
        stamp = directory / STAMP_NAME
        made_by = self._numba_stamp()
        try:
            if stamp.read_text() == made_by:
                return
        except OSError:
            pass
        try:
            for path in list(directory.glob("*.nbi")) + list(directory.glob("*.nbc")):
                path.unlink(missing_ok=True)
            directory.mkdir(parents=True, exist_ok=True)
            partial = directory / f"{STAMP_NAME}.{os.getpid()}"
            partial.write_text(made_by)
            os.replace(partial, stamp)     # never a half-written stamp for another process
        except OSError as e:
            raise StaleCacheError(f"{directory}: numba cache compiled from other sources, cannot clear it "
                                  f"({e})") from e


compiled = CompiledSet(Path(__file__).resolve().parent, COMPILED_MODULES)   # (emulator/core.py attaches C)
