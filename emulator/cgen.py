"""The compiled set as C: every entry of a CompiledSet (declared with `entry=True`) and everything it calls,
translated by emulator/native.py's CTranslator from the same Python, compiled once by the system C compiler
into one shared object and called through ctypes (emulator/jit.py says when).

numba types a function from the arguments of its first call; C needs the types before anything runs, so a
set's entries' parameter types are declared by name when the back end is attached (`attach`; the
emulator's: `PARAMETER_TYPES`, emulator/core.py attaches them), and the translator carries them down every call: a parameter of an entry without a
declared type is a build error naming it. The object is cached under the hash of the set's sources (the
key of emulator/jit.py), the translator and this module, the compiler's identity and its flags, beside
numba's cache; it is built under a temporary name and moved into place in one step, so a process never loads
a half-written file, and older objects of the set in that directory are removed.

A call from Python writes its arguments into 64-bit slots and passes their address alone (ctypes converts
one argument, not thirty): an array as its address and first dimension, a record (numpy.void) as its
address, both only when the object is not the last call's (the Core passes the same arrays every time),
checked against the declared type then (dtype, dimensions, C order; a wrong one is a TypeError naming the
parameter, as numba's would be); a scalar as its value.
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import inspect
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from emulator.devices.eeprom24c256 import EEPROM_DTYPE, EEPROM_SIZE
from emulator.devices.stepper import STEPPER_DTYPE
from emulator.native import (
    FLOAT,
    INT,
    PASSED,
    PRELUDE,
    STATE,
    TUPLE_SIZE,
    ArrayType,
    CTranslator,
    NativeBuildError,
    NotTranslatable,
    RecordType,
    _compiler_identity,
    compiler,
    first_line,
)

PREFIX = "entries_c_"      # the objects' names: PREFIX + the key's first 16 hex digits + ".so"
EXPORT_PREFIX = "e_"       # an entry's exported C name: EXPORT_PREFIX + its export_name (emulator/jit.py)
RETURNS_SUFFIX = "_returns"   # ... and beside it, an int: 1 when it returns an integer, 0 when nothing
CFLAGS = ("-O2", "-ffp-contract=off", "-shared", "-fPIC", "-w")

_U8 = ArrayType("uint8_t", (PASSED,))
STEPPER = RecordType(STEPPER_DTYPE, "stepper")
EEPROM = RecordType(EEPROM_DTYPE, "eeprom")
# The emulator's entries' parameters, by name (the same name is the same thing in every entry)
PARAMETER_TYPES = {
    "code": _U8, "decoded": ArrayType("int64_t", (PASSED,)), "iram": _U8, "sfr": _U8, "xram": _U8, "pins": _U8,
    "watch": ArrayType("uint8_t", (PASSED, 4)), "state": ArrayType("int64_t", (PASSED,), record=STATE),
    "rxq": ArrayType("int64_t", (PASSED, 2)), "rxq_bit": ArrayType("double", (PASSED,)),
    "txq": ArrayType("int64_t", (PASSED, 3)),
    "steppers": ArrayType("", (PASSED,), record=STEPPER), "eeproms": ArrayType("", (PASSED,), record=EEPROM),
    "eeprom_memory": ArrayType("uint8_t", (PASSED, EEPROM_SIZE)), "mem": _U8,
    "st": STATE, "m": STEPPER, "e": EEPROM,
    "max_instr": INT, "until": INT, "tx_stop": INT, "cycle_base": INT, "device_until": INT, "native": INT,
    "t": INT, "cycle": INT, "value": INT, "pattern": INT, "scl": INT, "sda": INT,
    "sender_bit": FLOAT, "receiver_bit": FLOAT,
}
NUMPY_TYPES = {"uint8_t": np.uint8, "int64_t": np.int64, "double": np.float64}


class CBuildError(NativeBuildError):
    """The set cannot be built as C (no compiler, an entry without declared types, a construct the translator
    does not take, the compiler failed): one line, why."""


def entries(compiled_set) -> list:
    return [f for f in compiled_set.functions if f.entry]


def attach(compiled_set, types: dict = PARAMETER_TYPES) -> None:
    """Run the set's entries as C from now on (where a compiler is, or the object is built), their parameters
    of these types (by name)."""
    compiled_set.c_back_end = sys.modules[__name__]
    compiled_set.c_types = dict(types)


def parameter_types(compiled_set) -> dict:
    if compiled_set.c_types is None:
        raise CBuildError(f"{compiled_set.root}: no C back end attached (emulator/cgen.py attach())")
    return compiled_set.c_types


def signature(function, types: dict) -> list[tuple[str, object]]:
    """An entry's parameters and their declared types."""
    params = list(inspect.signature(function.py_func).parameters)
    missing = [p for p in params if p not in types]
    if missing:
        raise CBuildError(f"{function.__module__}.{function.__name__}: no declared C type for parameter "
                          f"{', '.join(missing)} (the types given to emulator/cgen.py's attach())")
    return [(p, types[p]) for p in params]


def source(compiled_set) -> str:
    """The C of every entry of the set and of what they call, each entry exported as EXPORT_PREFIX +
    export_name taking its arguments in 64-bit slots (slots(): an array's address and first dimension, a
    record's address, an integer, a double's bits)."""
    types = parameter_types(compiled_set)
    translator = CTranslator()
    exports = []
    for function in entries(compiled_set):
        params = signature(function, types)
        try:
            cname = translator.function(function.py_func, tuple(t for _, t in params), inline=False)
        except NotTranslatable as exc:
            raise CBuildError(f"{function.__module__}.{function.__name__}: not translated: {exc}") from None
        if cname in translator.returns_tuple or (cname not in translator.void and translator.returns[cname] == FLOAT):
            raise CBuildError(f"{function.__module__}.{function.__name__}: returns a tuple or a float to Python "
                              f"(an entry's result is an integer or nothing)")
        result = "void" if cname in translator.void else "int64_t"
        inner, slot = [], 0
        for _, t in params:
            if isinstance(t, ArrayType):
                ctype = translator.record_ctype(t.record) if t.record is not None else t.ctype
                inner.append(f"({ctype} *)(intptr_t)a[{slot}], a[{slot + 1}]")
                slot += 2
            elif isinstance(t, RecordType):
                inner.append(f"({translator.record_ctype(t)} *)(intptr_t)a[{slot}]")
                slot += 1
            else:
                inner.append(f"((const double *)a)[{slot}]" if t == FLOAT else f"a[{slot}]")
                slot += 1
        call = f"{cname}({', '.join(inner)})"
        exports.append(f"{result} {EXPORT_PREFIX}{function.export_name}(const int64_t *a) "
                       f"{{ {'' if result == 'void' else 'return '}{call}; }}")
        exports.append(f"const int {EXPORT_PREFIX}{function.export_name}{RETURNS_SUFFIX} = {int(result != 'void')};")
    return "\n".join([
        "/* Generated by emulator/cgen.py from the compiled functions' Python: do not edit. */",
        "#include <stdint.h>",
        "#include <stdlib.h>",
        "#include <math.h>",
        PRELUDE,
        f"typedef struct {{ int64_t v[{TUPLE_SIZE}]; }} tuple_t;   /* a compiled function's tuple result */",
        *translator.structs.values(),
        *translator.tables.values(),
        *translator.functions.values(),
        *exports,
        ""])


def cache_key(compiled_set, cc: str) -> str:
    h = hashlib.sha256(compiled_set.key.encode() + b"\0")
    for module in (Path(__file__), Path(inspect.getfile(CTranslator))):
        h.update(module.read_bytes() + b"\0")
    h.update(_compiler_identity(cc) + b"\0" + " ".join(CFLAGS).encode())
    return h.hexdigest()


def library_path(compiled_set, cc: str) -> Path:
    return compiled_set.aot_directory() / f"{PREFIX}{cache_key(compiled_set, cc)[:16]}.so"


def build(compiled_set) -> tuple[Path, float | None]:
    """Build the set's object if it is missing or stale: (its path, seconds it took here, None: it was
    fresh)."""
    cc = compiler()
    if cc is None:
        raise CBuildError("no C compiler (cc or gcc) for the emulator's compiled code: install gcc "
                          "(Debian: build-essential)")
    path = library_path(compiled_set, cc)
    if path.is_file():
        return path, None
    t0 = time.perf_counter()
    text = source(compiled_set)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=path.parent, prefix=".entries-") as tmp:
            c_file = Path(tmp) / "entries.c"
            c_file.write_text(text)
            out = Path(tmp) / path.name
            proc = subprocess.run([cc, *CFLAGS, "-o", str(out), str(c_file), "-lm"], capture_output=True, text=True)
            if proc.returncode != 0:
                raise CBuildError(f"{cc} could not compile the emulator's compiled code: {first_line(proc.stderr)}")
            os.replace(out, path)          # in one step: another process never loads a half-written file
    except OSError as exc:
        raise CBuildError(f"{path.parent}: cannot write the compiled code ({exc.strerror or exc})") from exc
    for old in path.parent.glob(PREFIX + "*.so"):
        if old != path:
            with contextlib.suppress(OSError):
                old.unlink()
    return path, time.perf_counter() - t0


def _address(value, name: str, t) -> tuple[int, int]:
    """(address, first dimension) of an array, (address, 0) of a record, checked against its type."""
    if isinstance(t, RecordType):
        if not isinstance(value, np.void) or value.dtype != t.dtype:
            raise TypeError(f"{name}: a {t.name} record (numpy.void of its dtype) is needed, not {type(value).__name__}")
        return value.__array_interface__["data"][0], 0
    dtype = t.record.dtype if t.record is not None else np.dtype(NUMPY_TYPES[t.ctype])
    if (not isinstance(value, np.ndarray) or value.dtype != dtype or value.ndim != len(t.dims)
            or not value.flags.c_contiguous
            or any(d not in (PASSED, n) for d, n in zip(t.dims[1:], value.shape[1:], strict=True))):
        got = f"{value.dtype} {value.shape}" if isinstance(value, np.ndarray) else type(value).__name__
        raise TypeError(f"{name}: a C-ordered {dtype} array of {len(t.dims)} dimensions is needed, not {got}")
    return value.ctypes.data, value.shape[0]


def _caller(function, params: list, c_function):
    """A Python function with the entry's parameters that calls its C export with the address of its argument
    slots (made once per entry, its conversions written out). The slots of an array or a record are written
    when the object is not the one of the last call (the Core passes the same arrays every time); the
    object is kept meanwhile, so its memory stays where the slots say. The library is a ctypes.PyDLL: the
    call holds the GIL, as numba's code does, so no other thread rewrites the slots under it."""
    n = sum(2 if isinstance(t, ArrayType) else 1 for _, t in params)
    slots = np.zeros(max(n, 1), dtype=np.int64)
    q = memoryview(slots).cast("B").cast("q")
    d = memoryview(slots).cast("B").cast("d")
    last = [None] * len(params)

    def bind(i: int, slot: int, value, name: str, t) -> None:
        address, size = _address(value, name, t)
        q[slot] = address
        if isinstance(t, ArrayType):
            q[slot + 1] = size
        last[i] = value

    lines, slot = [], 0
    for i, (p, t) in enumerate(params):
        if isinstance(t, (ArrayType, RecordType)):
            lines.append(f"    if {p} is not last[{i}]: bind({i}, {slot}, {p}, {p!r}, t{i})")
            slot += 2 if isinstance(t, ArrayType) else 1
        else:
            lines.append(f"    {'d' if t == FLOAT else 'q'}[{slot}] = {p}")
            slot += 1
    names = [p for p, _ in params]
    text = (f"def {function.__name__}({', '.join(names)}):\n" + "".join(line + "\n" for line in lines)
            + "    return c(address)\n")
    c_function.argtypes = [ctypes.c_int64]
    namespace = {"c": c_function, "address": slots.ctypes.data, "q": q, "d": d, "last": last, "bind": bind,
                 "slots": slots, **{f"t{i}": t for i, (_, t) in enumerate(params)}}
    exec(compile(text, f"<C entry {function.__module__}.{function.__name__}>", "exec"), namespace)
    caller = namespace[function.__name__]
    caller.__doc__, caller.__wrapped__ = function.__doc__, function.py_func
    return caller


class CEntries:
    """The loaded object: `callers[export_name]` is what a Python call of that entry runs."""

    def __init__(self, compiled_set, path: Path, built_s: float | None):
        self.path, self.built_s = path, built_s
        self.library = ctypes.PyDLL(str(path))
        types = parameter_types(compiled_set)
        self.callers = {}
        for function in entries(compiled_set):
            c_function = getattr(self.library, EXPORT_PREFIX + function.export_name)
            # an entry without a result gives None to Python, as numba's does (an int64 otherwise: source())
            returns = ctypes.c_int.in_dll(self.library, EXPORT_PREFIX + function.export_name + RETURNS_SUFFIX)
            c_function.restype = ctypes.c_int64 if returns.value else None
            self.callers[function.export_name] = _caller(function, signature(function, types), c_function)


def load(compiled_set, build_missing: bool = True) -> CEntries | None:
    """The set's entries as C (built now when missing and `build_missing`); None when there is no fresh
    object and it cannot be built here."""
    cc = compiler()
    if cc is None:
        return None
    path = library_path(compiled_set, cc)
    built = None
    if not path.is_file():
        if not build_missing:
            return None
        path, built = build(compiled_set)
    try:
        return CEntries(compiled_set, path, built)
    except OSError:
        if built is not None:
            raise CBuildError(f"{path}: the compiled code does not load") from None
        path.unlink(missing_ok=True)    # truncated, or built for another machine: build it again
        return load(compiled_set, build_missing)
