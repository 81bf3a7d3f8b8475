"""The native engine: the firmware image translated to C, from the run loop's own handler bodies.

An AT89C52 runs from flash, so the instruction at each address of the image never changes: each one can be
turned once into straight-line C with its opcode and operand bytes as constants (the C compiler folds the
operand decodings, the register bank aside, and the SFR kinds of direct operands) and without a dispatch
between consecutive instructions. The C is not a second instruction set: `translate_image` takes each
handler's body from emulator/cpu.py's `_run` (the `h == H.<name>` cases) and the inline helpers they call,
and `CTranslator` turns that Python subset into C statement by statement. A handler the translator does not
take (it stops the loop, changes the loop's own checks: RETI; or uses a construct outside the subset) is
left to the interpreter, as is every instruction word that reads a timer SFR or SCON (the read's side
effect comes first, out of line: cpu.READ_SYNC, READ_SCON).

How the interpreter and the native code share the work (docs/emulator.md, "The native engine"): the
interpreter's `_run` stays the master. At the point where it would execute an instruction on its fast path,
it calls the native runner with the state arrays. The runner then does what `_run`'s loop does: it executes
translated instructions while cycles < st.fast_until and instr < st.max_instr (the event horizon, a pending
interrupt poll and the limits in one compare: machine cycles, not instructions, are counted); where the
interpreter would run its checks it runs their translation (the same `cpu._checks`) and goes on at the PC
they give; a special SFR write (timers, SCON/SBUF, IE/IP, PCON, port latches nothing watches) is done at its
instruction's cycle right where it happens. It returns to `_run` only at the run's end (a STOP_* reason), for
a port latch write that a stop rule or a board device watches (NATIVE_WRITE: `_run` does it, the devices see
it at its cycle), or at an instruction it does not translate (NATIVE_EXECUTE). So an event, an interrupt or
a watched port write falls between the same two instructions on both engines.

The image is cut into regions (a C function each) along the program's functions, packed in address order up
to 256 instructions, each with its own copy of the small leaf functions its calls reach; a jump inside a
region is a `goto`, one out of it a sibling call. The shared object is cached by the hash of the image, the
translator and every module the loop draws from (emulator/jit.py's COMPILED_MODULES) and the compiler's
identity, beside numba's cache; it is built with the system C compiler (CFLAGS below: -O1) and loaded with
ctypes.
"""

from __future__ import annotations

import ast
import contextlib
import ctypes
import functools
import hashlib
import inspect
import os
import re
import shutil
import subprocess
import tempfile
import textwrap
import types
from pathlib import Path
from typing import NamedTuple

import numpy as np

from emulator import cpu
from emulator.cpustate import FIELD_INDEX, STATE_DTYPE
from emulator.engines import DEFAULT_ENGINE, ENGINE_ENV, ENGINES, add_engine_option, default_engine  # noqa: F401 (the names' home is emulator/engines.py)
from emulator.jit import compiled
from emulator.opcodes import TABLE, H, operand_offsets

DIRECTORY_ENV = "EMULATOR_NATIVE_DIR"   # where the translated images are cached (default: beside numba's cache)
NATIVE_PREFIX = "native_"          # the shared objects' names: NATIVE_PREFIX + key's first 16 hex digits
CACHE_FILES = 48                   # translations kept per cache directory (the least recently used go first)
RUNNER = "native_run"              # the C entry point
# The arrays the translated code takes, by the names the compiled functions give them: (C element type, columns
# of a two-dimensional array or 0, written). An array whose size the code reads (`x.shape[0]`: xram, the queues)
# comes with its row count `<name>_len`. (restrict: the arrays never overlap, so the C compiler keeps ACC, PSW and
# the like in registers across the stores to the others.)
ARRAYS = {"code": ("uint8_t", 0, False), "iram": ("uint8_t", 0, True), "sfr": ("uint8_t", 0, True),
          "xram": ("uint8_t", 0, True), "pins": ("uint8_t", 0, False), "st": ("int64_t", 0, True),
          "watch": ("uint8_t", 4, False), "rxq": ("int64_t", 2, False), "rxq_bit": ("double", 0, False),
          "txq": ("int64_t", 3, True)}
SIZED_ARRAYS = ("xram", "rxq", "txq")
LOOP_LOCALS = ("pc", "w", "op", "b1", "b2", "instr")   # _run's variables the handler bodies use (set per instruction)
C_KEYWORDS = {"auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
              "extern", "float", "for", "goto", "if", "int", "long", "register", "return", "short", "signed",
              "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while"}
TUPLE_SIZE = 4           # the largest tuple a compiled function returns
INT, FLOAT = "i", "f"    # the two kinds of scalar: int64 (every integer, as numba widens them) and float64

# Python's semantics where C's differ, for the operations the compiled code uses (numba implements Python's):
# floor division and modulo of integers, float floor division (CPython's float_floor_div, as numba's
# real_divmod), min.
PRELUDE = r"""
/* (operands that fit 32 bits unsigned, as the timers' counts do, divide in 32 bits: several times faster) */
static inline int64_t py_idiv(int64_t a, int64_t b) {
    if (((uint64_t)a | (uint64_t)b) < (UINT64_C(1) << 32)) return (int64_t)((uint32_t)a / (uint32_t)b);
    int64_t q = a / b; return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q;
}
static inline int64_t py_imod(int64_t a, int64_t b) {
    if (((uint64_t)a | (uint64_t)b) < (UINT64_C(1) << 32)) return (int64_t)((uint32_t)a % (uint32_t)b);
    int64_t r = a % b; return (r != 0 && ((r < 0) != (b < 0))) ? r + b : r;
}
static inline int64_t py_imin(int64_t a, int64_t b) { return b < a ? b : a; }
static inline double py_fmin(double a, double b) { return b < a ? b : a; }
static inline double py_fdiv_floor(double vx, double wx) {
    double mod = fmod(vx, wx), div = (vx - mod) / wx, floordiv;
    if (mod != 0.0 && ((wx < 0) != (mod < 0))) div -= 1.0;
    if (div != 0.0) { floordiv = floor(div); if (div - floordiv > 0.5) floordiv += 1.0; }
    else floordiv = copysign(0.0, vx / wx);
    return floordiv;
}
"""


class NotTranslatable(Exception):
    """A construct outside the Python subset the translator takes (the handler stays interpreted)."""


class NativeBuildError(RuntimeError):
    """The native engine cannot be built here (no C compiler, the compiler failed): one line, why."""


# ----- the handler bodies -----

def handler_bodies(source: str | None = None) -> dict[int, list[ast.stmt]]:
    """Each handler's body in _run, by handler number (the `if/elif h == H.<name>:` cases)."""
    tree = ast.parse(source if source is not None else Path(cpu.__file__).read_text())
    run = next(n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "_run")
    bodies: dict[int, list[ast.stmt]] = {}
    for node in ast.walk(run):
        if isinstance(node, ast.If):
            t = node.test
            if (isinstance(t, ast.Compare) and isinstance(t.left, ast.Name) and t.left.id == "h"
                    and len(t.ops) == 1 and isinstance(t.ops[0], ast.Eq)
                    and isinstance(t.comparators[0], ast.Attribute)
                    and isinstance(t.comparators[0].value, ast.Name) and t.comparators[0].value.id == "H"):
                bodies[getattr(H, t.comparators[0].attr)] = node.body
    return bodies


def _assigned_names(body: list[ast.stmt]) -> set[str]:
    out = set()
    for node in ast.walk(ast.Module(body=body, type_ignores=[])):
        targets = []
        if isinstance(node, ast.Assign):
            targets = node.targets
        elif isinstance(node, (ast.AugAssign, ast.For)):
            targets = [node.target]
        for t in targets:
            for n in ast.walk(t):
                if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store):
                    out.add(n.id)
    return out


def _writes_attribute(body: list[ast.stmt], owner: str, names: tuple[str, ...]) -> bool:
    for node in ast.walk(ast.Module(body=body, type_ignores=[])):
        targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AugAssign) else []
        for t in targets:
            if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == owner and t.attr in names:
                return True
    return False


def stays_interpreted(body: list[ast.stmt]) -> str | None:
    """Why a handler is left to the interpreter whatever its operands, or None: it leaves the loop (break)."""
    if any(isinstance(n, ast.Break) for n in ast.walk(ast.Module(body=body, type_ignores=[]))):
        return "it stops the run loop"
    return None


def changes_checks(body: list[ast.stmt]) -> bool:
    """Whether a handler changes the run loop's own checks (st.fast_until, st.irq_check: RETI): the runner
    reads its budget again from the state record right after it."""
    return _writes_attribute(body, "st", ("fast_until", "irq_check", "irq_skip", "max_instr"))


# ----- Python subset to C -----

def _c_name(name: str) -> str:
    return f"{name}_" if name in C_KEYWORDS else name


def _literal(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    if isinstance(value, (float, np.floating)):
        text = repr(float(value))
        if not np.isfinite(value):
            raise NotTranslatable(f"constant {text}")
        return text if any(c in text for c in ".en") else text + ".0"
    v = int(value)
    return f"INT64_C({v})" if not -(1 << 31) <= v < 1 << 31 else str(v)


class ArrayType(NamedTuple):
    """A C-contiguous numpy array: its element's C type, each dimension's size (PASSED: the first, given at
    run time as `<name>_len`; UNKNOWN: not known, never read), whether the code may write it, and its
    elements' record (a structured dtype's RecordType) if it is an array of records."""
    ctype: str
    dims: tuple
    written: bool = True
    record: object = None


class RecordType(NamedTuple):
    """One record of a structured numpy dtype, named `name` in C (a packed struct with the dtype's layout; the
    CPU's state record, whose fields are all int64, stays an int64_t array indexed by FIELD_INDEX)."""
    dtype: np.dtype
    name: str


PASSED, UNKNOWN = None, -1          # an ArrayType dimension given at run time / not known
STATE = RecordType(STATE_DTYPE, "state")
ELEMENT_TYPES = {"i1": "int8_t", "u1": "uint8_t", "i2": "int16_t", "u2": "uint16_t", "i4": "int32_t",
                 "u4": "uint32_t", "i8": "int64_t", "u8": "uint64_t", "f8": "double", "b1": "uint8_t"}


def element_ctype(dtype: np.dtype) -> str:
    key = f"{dtype.kind}{dtype.itemsize}"
    if key not in ELEMENT_TYPES:
        raise NotTranslatable(f"element type {dtype}")
    return ELEMENT_TYPES[key]


def default_types() -> dict:
    """The types of the names the image's translation uses (ARRAYS, st), when no caller gave them."""
    out: dict = {}
    for name, (ctype, columns, written) in ARRAYS.items():
        dims = (PASSED if name in SIZED_ARRAYS else UNKNOWN,) + ((columns,) if columns else ())
        out[name] = ArrayType(ctype, dims, written)
    out["st"] = STATE          # (an int64_t array indexed by FIELD_INDEX, as before)
    return out


DEFAULT_TYPES = default_types()


class Scope:
    """What a body's names are: the module's globals, the locals (which of them are floats, truth values,
    arrays or records)."""

    def __init__(self, namespace: dict, local: set[str], floats: set[str] = frozenset(), types: dict | None = None,
                 bools: set[str] = frozenset()):
        self.ns, self.local, self.floats, self.bools = namespace, local, set(floats), set(bools)
        self.types = dict(types or {})

    def type_of(self, name: str):
        """An array's or a record's type, or None (a scalar)."""
        if name not in self.local:
            return None
        if name in self.types:
            return self.types[name]
        return DEFAULT_TYPES.get(name)


def _boolean(node: ast.expr, scope: Scope | None = None) -> bool:
    """Whether an expression's value is a truth value (0 / 1) whatever its operands."""
    return (isinstance(node, (ast.Compare, ast.BoolOp)) or (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not))
            or (isinstance(node, ast.Constant) and isinstance(node.value, bool))
            or (scope is not None and isinstance(node, ast.Name) and node.id in scope.bools))


def _switch_cases(node: ast.If) -> tuple[ast.expr, list, list | None] | None:
    """An if/elif chain whose every test is `x == <constant>` on the same name x: (x, [(value node, body)],
    the final else body or None); None for any other if."""
    cases, subject, default = [], None, None
    while True:
        t = node.test
        if not (isinstance(t, ast.Compare) and len(t.ops) == 1 and isinstance(t.ops[0], ast.Eq)
                and isinstance(t.left, ast.Name) and isinstance(t.comparators[0], (ast.Attribute, ast.Constant))):
            return None
        if subject is None:
            subject = t.left.id
        elif t.left.id != subject:
            return None
        cases.append((t.comparators[0], node.body))
        if len(node.orelse) == 1 and isinstance(node.orelse[0], ast.If):
            node = node.orelse[0]
            continue
        default = node.orelse or None
        return (ast.Name(id=subject, ctx=ast.Load()), cases, default)


SWITCH_CASES = 4      # an if/elif chain of `x == constant` tests this long or longer becomes a C switch
# The numba intrinsics of the compiled code, by their global's name, as C (the arguments' C texts)
INTRINSICS = {
    "_call_native": lambda args: (f"((int64_t (*)({', '.join(['int64_t'] * (len(args) - 1))}))({args[0]}))"
                                  f"({', '.join(args[1:])})"),
}


class CTranslator:
    """Python (the compiled code's subset: int arithmetic on int64 and uint8 arrays, float64 where the UART's
    baud check needs it, records of structured arrays, if/else, while and for-range loops, calls of compiled
    functions, tuple results) to C. Every integer is an int64_t, every float a double; array elements are
    read widened and stored truncated to the array's type, as numba's code does."""

    def __init__(self):
        self.tables: dict[str, str] = {}          # C declarations of the numpy constant arrays used
        self.structs: dict[str, str] = {}         # C declarations of the records' structs
        self.functions: dict[str, str] = {}       # C definitions of the helpers, in dependency order
        self.returns_tuple: dict[str, int] = {}   # the helpers that return a tuple: its size
        self.returns: dict[str, str] = {}         # each helper's result kind (INT, FLOAT)
        self.void: set[str] = set()               # the helpers that return nothing
        self.signatures: dict[str, tuple] = {}    # each helper's parameter types (as translated)
        self._in_progress: set[str] = set()
        self._table_names: dict[int, str] = {}
        self._keep: list[np.ndarray] = []
        self._loops: list[dict] = []              # the enclosing loops of the statement being translated
        self._labels = 0                          # the loops' labels made so far

    # --- names and constants
    def _global(self, name: str, namespace: dict):
        if name not in namespace:
            raise NotTranslatable(f"name {name} (not a global of its module)")
        return namespace[name]

    def _constant(self, value, what: str) -> str:
        if isinstance(value, (bool, int, float, np.integer, np.floating, np.bool_)):
            return _literal(value)
        if isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype.kind in "iub":
            return self._table(what, value)
        raise NotTranslatable(f"{what}: a {type(value).__name__}")

    def _table(self, name: str, array: np.ndarray) -> str:
        """A numpy constant array as a static C array (one per array object, named after the global)."""
        if id(array) in self._table_names:
            return self._table_names[id(array)]
        cname = f"T{len(self._table_names)}_{name.replace('.', '_')}"
        ctype = f"{'u' if array.dtype.kind in 'ub' else ''}int{8 * array.dtype.itemsize}_t"
        values = ", ".join(str(int(v)) for v in array)
        self.tables[cname] = f"static const {ctype} {cname}[{array.size}] = {{{values}}};"
        self._table_names[id(array)] = cname
        self._keep.append(array)       # (the id stays this array's while translating)
        return cname

    # --- records
    def record_ctype(self, record: RecordType) -> str:
        """The C type a pointer to the record points to (its struct declared on first use)."""
        if record.dtype == STATE_DTYPE:
            return "int64_t"
        cname = f"rec_{record.name}"
        if cname not in self.structs:
            fields, offset = [], 0
            for name in record.dtype.names:
                dtype, at = record.dtype.fields[name][:2]
                if at != offset:
                    raise NotTranslatable(f"record {record.name}: field {name} at {at}, not {offset}")
                base = dtype.base if dtype.subdtype else dtype
                size = int(np.prod(dtype.shape)) if dtype.subdtype else 0
                fields.append(f"    {element_ctype(base)} {_c_name(name)}{f'[{size}]' if size else ''};")
                offset += dtype.itemsize
            self.structs[cname] = "\n".join([
                "typedef struct __attribute__((packed)) {", *fields, f"}} {cname};",
                f"_Static_assert(sizeof({cname}) == {record.dtype.itemsize}, \"{record.name}: numpy's layout\");"])
        return cname

    def field(self, node: ast.Attribute, scope: Scope) -> tuple[str, object]:
        """A record field as a C lvalue (or, for a subarray field, its pointer) and its type (None: a scalar
        of the field's kind, else the field's ArrayType)."""
        record = self.vtype(node.value, scope)
        if not isinstance(record, RecordType):
            raise NotTranslatable(f"attribute {ast.unparse(node)}")
        pointer = self.pointer(node.value, scope)
        if record.dtype == STATE_DTYPE:
            if node.attr not in FIELD_INDEX:
                raise NotTranslatable(f"state field {node.attr}")
            return f"{pointer}[{FIELD_INDEX[node.attr]}]", None
        if record.dtype.names is None or node.attr not in record.dtype.names:
            raise NotTranslatable(f"{record.name} field {node.attr}")
        dtype = record.dtype.fields[node.attr][0]
        self.record_ctype(record)
        text = f"({pointer})->{_c_name(node.attr)}"
        if dtype.subdtype:
            return text, ArrayType(element_ctype(dtype.base), tuple(int(d) for d in dtype.shape))
        return text, None

    def _field_kind(self, node: ast.Attribute, scope: Scope) -> str:
        record = self.vtype(node.value, scope)
        if isinstance(record, RecordType) and record.dtype.names and node.attr in record.dtype.names:
            return FLOAT if record.dtype.fields[node.attr][0].kind == "f" else INT
        return INT

    # --- arrays and records as values
    def vtype(self, node: ast.expr, scope: Scope):
        """The ArrayType or RecordType of an expression whose value is an array or a record; None for a
        scalar."""
        if isinstance(node, ast.Name):
            return scope.type_of(node.id)
        if isinstance(node, ast.Attribute):
            owner = self.vtype(node.value, scope)
            if isinstance(owner, RecordType):
                return self.field(node, scope)[1]
            return None
        if isinstance(node, ast.Subscript):
            array = self.vtype(node.value, scope)
            if not isinstance(array, ArrayType):
                return None
            n = len(node.slice.elts) if isinstance(node.slice, ast.Tuple) else 1
            if isinstance(node.slice, ast.Slice):
                return None
            if n < len(array.dims):
                return ArrayType(array.ctype, array.dims[n:], array.written, array.record)
            if array.record is not None:
                return array.record
            return None
        return None

    def pointer(self, node: ast.expr, scope: Scope) -> str:
        """The C pointer of an array- or record-valued expression."""
        t = self.vtype(node, scope)
        if t is None:
            raise NotTranslatable(f"{ast.unparse(node)} is not an array")
        if isinstance(node, ast.Name):
            return _c_name(node.id)
        if isinstance(node, ast.Attribute):
            return self.field(node, scope)[0]
        if isinstance(node, ast.Subscript):
            array = self.vtype(node.value, scope)
            index = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            stride = 1
            if isinstance(t, ArrayType):
                stride = self._static_size(t.dims, node)
            elif t.dtype == STATE_DTYPE:
                stride = len(STATE_DTYPE.names)
            return f"({self.pointer(node.value, scope)} + {self.flat_index(index, array.dims, scope, node, stride)})"
        raise NotTranslatable(f"array {ast.unparse(node)}")

    @staticmethod
    def _static_size(dims: tuple, node) -> int:
        size = 1
        for d in dims:
            if d is PASSED or d == UNKNOWN:
                raise NotTranslatable(f"{ast.unparse(node)}: a dimension of unknown size inside")
            size *= d
        return size

    def flat_index(self, index: list, dims: tuple, scope: Scope, node, stride: int = 1) -> str:
        """The C index of element `index` (its first len(index) subscripts) of a C-contiguous array."""
        terms = []
        for k, i in enumerate(index):
            step = self._static_size(dims[k + 1:len(index)], node) * stride if k + 1 < len(index) else stride
            if isinstance(i, ast.Slice):
                raise NotTranslatable(f"slice {ast.unparse(node)}")
            text = self.expr(i, scope)
            terms.append(text if len(index) == 1 and step == 1 else f"({text})" if step == 1 else f"({text}) * {step}")
        return " + ".join(terms)

    def length(self, node: ast.expr, scope: Scope, k: int = 0) -> str:
        """The size of an array's dimension k as C."""
        t = self.vtype(node, scope)
        if not isinstance(t, ArrayType) or k >= len(t.dims):
            raise NotTranslatable(f"shape of {ast.unparse(node)}")
        d = t.dims[k]
        if d is PASSED:
            if k != 0 or not isinstance(node, ast.Name):
                raise NotTranslatable(f"shape of {ast.unparse(node)}")
            return f"{_c_name(node.id)}_len"
        if d == UNKNOWN:
            raise NotTranslatable(f"shape of {ast.unparse(node)} (not known)")
        return str(d)

    # --- kinds
    def kind(self, node: ast.expr, scope: Scope) -> str:
        """INT or FLOAT: the kind of an expression's value (numba's typing of it, for this subset)."""
        if isinstance(node, ast.Constant):
            return FLOAT if isinstance(node.value, float) else INT
        if isinstance(node, ast.Name):
            if node.id in scope.local:
                return FLOAT if node.id in scope.floats else INT
            value = scope.ns.get(node.id)
            return FLOAT if isinstance(value, (float, np.floating)) else INT
        if isinstance(node, ast.Attribute):
            if isinstance(self.vtype(node.value, scope), RecordType):
                return self._field_kind(node, scope)
            if isinstance(node.value, ast.Name) and node.value.id not in scope.local:
                owner = scope.ns.get(node.value.id)
                if isinstance(getattr(owner, node.attr, None), (float, np.floating)):
                    return FLOAT
            return INT
        if isinstance(node, ast.Subscript):
            array = self.vtype(node.value, scope)
            if isinstance(array, ArrayType):
                return FLOAT if array.ctype == "double" else INT
            return INT
        if isinstance(node, ast.BinOp):
            if isinstance(node.op, ast.Div):
                return FLOAT
            return FLOAT if FLOAT in (self.kind(node.left, scope), self.kind(node.right, scope)) else INT
        if isinstance(node, ast.UnaryOp):
            return INT if isinstance(node.op, (ast.Not, ast.Invert)) else self.kind(node.operand, scope)
        if isinstance(node, ast.IfExp):
            return FLOAT if FLOAT in (self.kind(node.body, scope), self.kind(node.orelse, scope)) else INT
        if isinstance(node, ast.Call):
            f = node.func
            if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "np":
                return FLOAT if f.attr == "float64" else INT
            if isinstance(f, ast.Name) and f.id in ("abs", "min") and f.id not in scope.ns:
                return FLOAT if FLOAT in (self.kind(a, scope) for a in node.args) else INT
            if isinstance(f, ast.Name) and f.id in ("int", "round", "bool"):
                return INT
            if isinstance(f, ast.Name) and f.id in INTRINSICS:
                return INT
            cname = self.call(node, scope).split("(", 1)[0]
            return self.returns.get(cname, INT)
        return INT

    def argument_type(self, node: ast.expr, scope: Scope):
        """What a call passes for an argument: its ArrayType (the first dimension given at run time when its
        size is known), its RecordType, or its kind."""
        t = self.vtype(node, scope)
        if isinstance(t, ArrayType):
            return t if t.dims[0] == UNKNOWN else t._replace(dims=(PASSED,) + t.dims[1:])
        if t is not None:
            return t
        return self.kind(node, scope)

    # --- expressions
    def expr(self, node: ast.expr, scope: Scope) -> str:
        if isinstance(node, ast.Constant):
            if isinstance(node.value, (bool, int, float)):
                return _literal(node.value)
            raise NotTranslatable(f"constant {node.value!r}")
        if isinstance(node, ast.Name):
            if node.id in scope.local:
                return _c_name(node.id)
            return self._constant(self._global(node.id, scope.ns), node.id)
        if isinstance(node, ast.Attribute):
            if (node.attr == "data" and isinstance(node.value, ast.Attribute) and node.value.attr == "ctypes"
                    and isinstance(self.vtype(node.value.value, scope), ArrayType)):
                return f"((int64_t)(intptr_t)({self.pointer(node.value.value, scope)}))"
            if isinstance(self.vtype(node.value, scope), RecordType):
                text, t = self.field(node, scope)
                if t is not None:
                    raise NotTranslatable(f"array {ast.unparse(node)} as a value")
                return text
            if isinstance(node.value, ast.Name) and node.value.id not in scope.local:
                owner = self._global(node.value.id, scope.ns)
                if isinstance(owner, (types.ModuleType, types.SimpleNamespace)):
                    return self._constant(getattr(owner, node.attr), f"{node.value.id}.{node.attr}")
            raise NotTranslatable(f"attribute {ast.unparse(node)}")
        if isinstance(node, ast.Subscript):
            if (isinstance(node.value, ast.Attribute) and node.value.attr == "shape"
                    and isinstance(node.slice, ast.Constant) and isinstance(node.slice.value, int)):
                return self.length(node.value.value, scope, node.slice.value)
            if self.vtype(node, scope) is not None:
                raise NotTranslatable(f"array {ast.unparse(node)} as a value")
            ctype = "double" if self.kind(node, scope) == FLOAT else "int64_t"
            return f"(({ctype}){self.element(node, scope)})"
        if isinstance(node, ast.BinOp):
            return self.binop(node, scope)
        if isinstance(node, ast.UnaryOp):
            ops = {ast.Not: "!", ast.Invert: "~", ast.USub: "-"}
            if type(node.op) not in ops or (self.kind(node.operand, scope) == FLOAT and not isinstance(node.op, ast.USub)):
                raise NotTranslatable(f"operator {ast.unparse(node)}")
            return f"({ops[type(node.op)]}{self.expr(node.operand, scope)})"
        if isinstance(node, ast.Compare):
            ops = {ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}
            if any(type(op) not in ops for op in node.ops):
                raise NotTranslatable(f"comparison {ast.unparse(node)}")
            if len(node.ops) != 1:
                # a chain a < b < c: each operand once, as Python (the middle ones are pure expressions here)
                values = [node.left, *node.comparators]
                parts = [f"({self.expr(x, scope)} {ops[type(op)]} {self.expr(y, scope)})"
                         for x, op, y in zip(values, node.ops, values[1:], strict=False)]
                return f"((int64_t)({' && '.join(parts)}))"
            return f"((int64_t)({self.expr(node.left, scope)} {ops[type(node.ops[0])]} " \
                   f"{self.expr(node.comparators[0], scope)}))"
        if isinstance(node, ast.BoolOp):
            # Python's `and`/`or` give an operand, C's 0 / 1: the same only where every operand is a truth value
            if not all(_boolean(v, scope) for v in node.values):
                raise NotTranslatable(f"{ast.unparse(node)} as a value")
            return self.test(node, scope)
        if isinstance(node, ast.IfExp):
            return f"({self.test(node.test, scope)} ? {self.expr(node.body, scope)} : {self.expr(node.orelse, scope)})"
        if isinstance(node, ast.Call):
            return self.call(node, scope)
        raise NotTranslatable(f"expression {ast.unparse(node)}")

    def test(self, node: ast.expr, scope: Scope) -> str:
        """An expression as a truth value (an if's, a while's test)."""
        if isinstance(node, ast.BoolOp):
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "((int64_t)(" + op.join(self.test(v, scope) for v in node.values) + "))"
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not):
            return f"(!{self.test(node.operand, scope)})"
        return self.expr(node, scope)

    def binop(self, node: ast.BinOp, scope: Scope) -> str:
        left, right = self.expr(node.left, scope), self.expr(node.right, scope)
        floats = FLOAT in (self.kind(node.left, scope), self.kind(node.right, scope))
        if isinstance(node.op, ast.Div):
            return f"((double)({left}) / (double)({right}))"
        if floats:
            if isinstance(node.op, ast.FloorDiv):
                return f"py_fdiv_floor({left}, {right})"
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*"}
            if type(node.op) not in ops:
                raise NotTranslatable(f"float operator {ast.unparse(node)}")
            return f"({left} {ops[type(node.op)]} {right})"
        if isinstance(node.op, ast.FloorDiv):
            return f"py_idiv({left}, {right})"
        if isinstance(node.op, ast.Mod):
            return f"py_imod({left}, {right})"
        ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.BitAnd: "&", ast.BitOr: "|", ast.BitXor: "^",
               ast.LShift: "<<", ast.RShift: ">>"}
        if type(node.op) not in ops:
            raise NotTranslatable(f"operator {ast.unparse(node)}")
        return f"({left} {ops[type(node.op)]} {right})"

    def element(self, node: ast.Subscript, scope: Scope) -> str:
        """An array element as a C lvalue: `a[i]`, or `a[i * columns + j]` for a two-dimensional one."""
        array = self.vtype(node.value, scope)
        if isinstance(array, ArrayType):
            index = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
            if len(index) != len(array.dims) or array.record is not None:
                raise NotTranslatable(f"index {ast.unparse(node)}")
            return f"{self.pointer(node.value, scope)}[{self.flat_index(index, array.dims, scope, node)}]"
        if isinstance(node.value, ast.Name) and node.value.id in scope.local:
            raise NotTranslatable(f"index {ast.unparse(node)} (not an array)")
        if isinstance(node.slice, ast.Tuple):
            raise NotTranslatable(f"index {ast.unparse(node)}")
        return f"{self.expr(node.value, scope)}[{self.expr(node.slice, scope)}]"

    def call(self, node: ast.Call, scope: Scope) -> str:
        f = node.func
        if node.keywords:
            raise NotTranslatable(f"keyword arguments in {ast.unparse(node)}")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "np":
            (arg,) = node.args
            casts = {"int64": "(int64_t)", "uint16": "(int64_t)(uint16_t)", "uint8": "(int64_t)(uint8_t)",
                     "float64": "(double)"}
            if f.attr not in casts:
                raise NotTranslatable(f"np.{f.attr}")
            if f.attr != "float64" and f.attr != "int64" and self.kind(arg, scope) == FLOAT:
                raise NotTranslatable(f"np.{f.attr} of a float")
            return f"({casts[f.attr]}{self.expr(arg, scope)})"
        if not isinstance(f, ast.Name) or f.id in scope.local:
            raise NotTranslatable(f"call {ast.unparse(node)}")
        if f.id not in scope.ns:
            return self.builtin(f.id, node.args, scope)
        target = self._global(f.id, scope.ns)
        if f.id in INTRINSICS and getattr(target, "py_func", None) is None:
            return INTRINSICS[f.id]([self.expr(a, scope) for a in node.args])
        py_func = getattr(target, "py_func", None)
        if py_func is None:
            raise NotTranslatable(f"call of {f.id}")
        kinds = tuple(self.argument_type(a, scope) for a in node.args)
        cname = self.function(py_func, kinds, _inline(target))
        args = []
        for a, k in zip(node.args, kinds, strict=True):
            if isinstance(k, ArrayType):
                args.append(self.pointer(a, scope) + (f", {self.length(a, scope)}" if k.dims[0] is PASSED else ""))
            elif isinstance(k, RecordType):
                args.append(self.pointer(a, scope))
            else:
                args.append(self.expr(a, scope))
        return f"{cname}({', '.join(args)})"

    def builtin(self, name: str, args: list[ast.expr], scope: Scope) -> str:
        kinds = [self.kind(a, scope) for a in args]
        values = [self.expr(a, scope) for a in args]
        if name == "abs" and len(args) == 1:
            return f"fabs({values[0]})" if kinds[0] == FLOAT else f"llabs({values[0]})"
        if name == "min" and len(args) == 2:
            if FLOAT in kinds:
                return f"py_fmin((double)({values[0]}), (double)({values[1]}))"
            return f"py_imin({values[0]}, {values[1]})"
        if name == "round" and len(args) == 1:
            # Python's round of a float: to the nearest, ties to even (numba: llvm.rint), an integer
            return f"((int64_t)rint({values[0]}))" if kinds[0] == FLOAT else values[0]
        if name == "int" and len(args) == 1:
            return f"((int64_t)({values[0]}))"      # toward zero, as Python's int() of a float
        if name == "bool" and len(args) == 1:
            return f"((int64_t)(({values[0]}) != 0))"
        raise NotTranslatable(f"call of {name}")

    # --- functions
    def function(self, py_func, kinds: tuple = (), inline: bool = True) -> str:
        """The C name of a helper for arguments of these kinds (INT, FLOAT, an ArrayType or RecordType),
        translating it (and what it calls) on first use. Inline helpers (numba's inline="always") stay
        inline; the others are functions of their own."""
        suffix = "" if FLOAT not in kinds else "_" + "".join(k if isinstance(k, str) else "a" for k in kinds)
        cname = f"f_{py_func.__module__.replace('.', '_')}_{py_func.__name__}{suffix}"
        if cname in self.functions or cname in self._in_progress:
            if cname in self._in_progress:
                raise NotTranslatable(f"recursion through {py_func.__name__}")
            if self.signatures.get(cname, kinds) != kinds:
                raise NotTranslatable(f"{py_func.__name__} called with other argument types")
            return cname
        self._in_progress.add(cname)
        loops, self._loops = self._loops, []
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(py_func)))
            fdef = tree.body[0]
            if not isinstance(fdef, ast.FunctionDef):
                raise NotTranslatable(f"{py_func.__name__} is not a def")
            params = [a.arg for a in fdef.args.args]
            if len(kinds) != len(params):
                raise NotTranslatable(f"{py_func.__name__} called with {len(kinds)} arguments")
            self.signatures[cname] = kinds
            local = set(params) | _assigned_names(fdef.body)
            given = {p: k for p, k in zip(params, kinds, strict=True) if not isinstance(k, str)}
            scalars = {p for p, k in zip(params, kinds, strict=True) if isinstance(k, str)}
            types_ = {**given, **{p: None for p in scalars}}
            scope = Scope(py_func.__globals__, local, {p for p, k in zip(params, kinds, strict=True) if k == FLOAT},
                          types_)
            self._local_types(fdef.body, scope, set(params))
            self._float_locals(fdef.body, scope)
            self._bool_locals(fdef.body, scope)
            returns = [n for n in ast.walk(fdef) if isinstance(n, ast.Return) and n.value is not None]
            sizes = {len(n.value.elts) for n in returns if isinstance(n.value, ast.Tuple)}
            pair = bool(sizes)
            value = bool(returns)
            result = FLOAT if any(not isinstance(n.value, ast.Tuple) and self.kind(n.value, scope) == FLOAT
                                  for n in returns) else INT
            self.returns[cname] = result
            if not value:
                self.void.add(cname)
            lines = self.block(fdef.body, scope, 1)
            decls = sorted(local - set(params))
            ret = "tuple_t" if pair else ("double" if result == FLOAT else "int64_t") if value else "void"
            sig = ", ".join(self._parameter(p, k) for p, k in zip(params, kinds, strict=True))
            body = []
            pointers = [d for d in decls if scope.types.get(d) is not None]
            for d in pointers:
                t = scope.types[d]
                ctype = self.record_ctype(t) if isinstance(t, RecordType) else t.ctype
                body.append(f"    {ctype} *{_c_name(d)};")
            for ctype, names in (("int64_t", [d for d in decls if d not in scope.floats and d not in pointers]),
                                 ("double", [d for d in decls if d in scope.floats])):
                if names:
                    body.append(f"    {ctype} {', '.join(_c_name(d) for d in names)};")
            body += lines
            if value and not pair:
                body.append("    return 0;")
            attribute = "static inline __attribute__((always_inline))" if inline else "static"
            self.functions[cname] = f"{attribute} {ret} {cname}({sig}) {{\n" + "\n".join(body) + "\n}"
            if pair:
                if len(sizes) != 1:
                    raise NotTranslatable(f"{py_func.__name__} returns tuples of sizes {sorted(sizes)}")
                self.returns_tuple[cname] = sizes.pop()
        finally:
            self._in_progress.discard(cname)
            self._loops = loops
        return cname

    def _parameter(self, p: str, kind) -> str:
        if isinstance(kind, ArrayType):
            const = "" if kind.written else "const "
            ctype = self.record_ctype(kind.record) if kind.record is not None else kind.ctype
            return f"{const}{ctype} *restrict {p}" + (f", int64_t {p}_len" if kind.dims[0] is PASSED else "")
        if isinstance(kind, RecordType):
            if kind.dtype == STATE_DTYPE:
                return f"int64_t *restrict {p}"
            return f"{self.record_ctype(kind)} *{p}"
        return f"{'double' if kind == FLOAT else 'int64_t'} {_c_name(p)}"

    def _local_types(self, body: list[ast.stmt], scope: Scope, params: set[str]) -> None:
        """The locals assigned an array or a record (`st = state[0]`, `e = eeproms[i]`): their types."""
        for node in ast.walk(ast.Module(body=body, type_ignores=[])):
            if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                name = node.targets[0].id
                if name in params:
                    continue
                t = self.vtype(node.value, scope)
                if t is not None:
                    if isinstance(t, ArrayType) and t.dims[0] is PASSED:
                        raise NotTranslatable(f"local array {name}")
                    if scope.types.get(name, t) != t:
                        raise NotTranslatable(f"{name} assigned values of two types")
                    scope.types[name] = t
        for name in scope.local - params:
            scope.types.setdefault(name, None)

    def _float_locals(self, body: list[ast.stmt], scope: Scope) -> None:
        """The locals numba types as float64: any assigned a float (until nothing changes)."""
        while True:
            before = len(scope.floats)
            for node in ast.walk(ast.Module(body=body, type_ignores=[])):
                if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
                    if self.kind(node.value, scope) == FLOAT:
                        scope.floats.add(node.targets[0].id)
                elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Name):
                    if self.kind(node.value, scope) == FLOAT:
                        scope.floats.add(node.target.id)
            if len(scope.floats) == before:
                return

    @staticmethod
    def _bool_locals(body: list[ast.stmt], scope: Scope) -> None:
        """The locals only ever assigned truth values (`driven = False`, `driven = driven or x != y`)."""
        assigned: dict[str, list[ast.expr]] = {}
        for node in ast.walk(ast.Module(body=body, type_ignores=[])):
            if isinstance(node, ast.Assign):
                for t in node.targets:
                    if isinstance(t, ast.Name):
                        assigned.setdefault(t.id, []).append(node.value)
            elif isinstance(node, (ast.AugAssign, ast.For)):
                if isinstance(node.target, ast.Name):
                    assigned.setdefault(node.target.id, []).append(None)
        candidates = {n for n in assigned if n in scope.local and n not in scope.floats}
        while True:
            trial = Scope(scope.ns, scope.local, scope.floats, scope.types, candidates)
            keep = {n for n in candidates if all(v is not None and _boolean(v, trial) for v in assigned[n])}
            if keep == candidates:
                scope.bools = keep
                return
            candidates = keep

    # --- statements
    def block(self, body: list[ast.stmt], scope: Scope, depth: int) -> list[str]:
        out = []
        for stmt in body:
            out += self.statement(stmt, scope, depth)
        return out

    def _loop(self, head: list[str], node, scope: Scope, depth: int) -> list[str]:
        """A loop's C: its head lines, its body, and the label its breaks from inside a switch go to."""
        pad = "    " * depth
        self._labels += 1
        loop = {"label": f"end{self._labels}_", "switches": 0, "used": False}
        self._loops.append(loop)
        try:
            out = head + self.block(node.body, scope, depth + 1) + [f"{pad}}}"]
        finally:
            self._loops.pop()
        if loop["used"]:
            out.append(f"{pad}{loop['label']}:;")
        return out

    def statement(self, node: ast.stmt, scope: Scope, depth: int) -> list[str]:
        pad = "    " * depth
        if isinstance(node, ast.Expr):
            if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
                return []      # a docstring
            return [f"{pad}{self.expr(node.value, scope)};"]
        if isinstance(node, ast.Pass):
            return [f"{pad};"]
        if isinstance(node, ast.Break):
            if self._loops and self._loops[-1]["switches"]:
                self._loops[-1]["used"] = True          # C's break would leave the switch, not the loop
                return [f"{pad}goto {self._loops[-1]['label']};"]
            return [f"{pad}break;"]
        if isinstance(node, ast.Continue):
            return [f"{pad}continue;"]
        if isinstance(node, ast.Return):
            if node.value is None:
                return [f"{pad}return;"]
            if isinstance(node.value, ast.Tuple):
                if len(node.value.elts) > TUPLE_SIZE or any(self.kind(v, scope) == FLOAT for v in node.value.elts):
                    raise NotTranslatable(f"result {ast.unparse(node.value)}")
                values = ", ".join(self.expr(v, scope) for v in node.value.elts)
                return [f"{pad}return (tuple_t){{{{{values}}}}};"]
            return [f"{pad}return {self.expr(node.value, scope)};"]
        if isinstance(node, ast.If):
            chain = _switch_cases(node)
            if chain is not None and len(chain[1]) >= SWITCH_CASES and self.kind(chain[0], scope) == INT:
                return self.switch(chain, scope, depth)
            out = [f"{pad}if ({self.test(node.test, scope)}) {{"] + self.block(node.body, scope, depth + 1)
            if node.orelse:
                out += [f"{pad}}} else {{"] + self.block(node.orelse, scope, depth + 1)
            return out + [f"{pad}}}"]
        if isinstance(node, ast.While):
            if node.orelse:
                raise NotTranslatable("while ... else")
            return self._loop([f"{pad}while ({self.test(node.test, scope)}) {{"], node, scope, depth)
        if isinstance(node, ast.For):
            return self.for_range(node, scope, depth)
        if isinstance(node, ast.AugAssign):
            binop = ast.BinOp(left=_load(node.target), op=node.op, right=node.value)
            return self.store(node.target, self.expr(binop, scope), scope, pad)
        if isinstance(node, ast.Assign):
            target = node.targets[0]
            if len(node.targets) != 1:
                # a = b = value: the value once, then each target from the left, as Python
                if any(isinstance(t, ast.Tuple) for t in node.targets):
                    raise NotTranslatable(f"chained assignment {ast.unparse(node)}")
                ctype = "double" if self.kind(node.value, scope) == FLOAT else "int64_t"
                out = [f"{pad}{{", f"{pad}    {ctype} v_ = {self.expr(node.value, scope)};"]
                for t in node.targets:
                    out += self.store(t, "v_", scope, pad + "    ")
                return out + [f"{pad}}}"]
            if isinstance(target, ast.Tuple):
                return self.tuple_assign(target, node.value, scope, pad)
            if isinstance(target, ast.Name) and scope.types.get(target.id) is not None:
                return [f"{pad}{_c_name(target.id)} = {self.pointer(node.value, scope)};"]
            return self.store(target, self.expr(node.value, scope), scope, pad)
        raise NotTranslatable(f"statement {ast.unparse(node).splitlines()[0]}")

    def switch(self, chain, scope: Scope, depth: int) -> list[str]:
        """An if/elif chain of `x == constant` tests as a C switch (its cases distinct constants)."""
        pad = "    " * depth
        subject, cases, default = chain
        out = [f"{pad}switch ({self.expr(subject, scope)}) {{"]
        seen = set()
        if self._loops:
            self._loops[-1]["switches"] += 1
        try:
            for value, body in cases:
                label = self.expr(value, scope)
                if label in seen:
                    raise NotTranslatable(f"case {ast.unparse(value)} twice")
                seen.add(label)
                out += [f"{pad}case {label}: {{"] + self.block(body, scope, depth + 1) + [f"{pad}    break;", f"{pad}}}"]
            if default:
                out += [f"{pad}default: {{"] + self.block(default, scope, depth + 1) + [f"{pad}    break;", f"{pad}}}"]
        finally:
            if self._loops:
                self._loops[-1]["switches"] -= 1
        return out + [f"{pad}}}"]

    def for_range(self, node: ast.For, scope: Scope, depth: int) -> list[str]:
        """`for i in range(stop)` / `range(start, stop)`: the bounds evaluated once, as Python does, and the
        loop variable keeping its last value after the loop."""
        pad = "    " * depth
        it = node.iter
        if (node.orelse or not isinstance(node.target, ast.Name) or not isinstance(it, ast.Call)
                or not isinstance(it.func, ast.Name) or it.func.id != "range" or it.func.id in scope.ns
                or not 1 <= len(it.args) <= 2 or it.keywords):
            raise NotTranslatable(f"loop {ast.unparse(node).splitlines()[0]}")
        start, stop = ("0", self.expr(it.args[0], scope)) if len(it.args) == 1 else \
            (self.expr(it.args[0], scope), self.expr(it.args[1], scope))
        var = _c_name(node.target.id)
        k = f"k{depth}_"
        head = [f"{pad}for (int64_t {k} = {start}, e{depth}_ = {stop}; {k} < e{depth}_; {k}++) {{",
                f"{pad}    {var} = {k};"]
        return self._loop(head, node, scope, depth)

    def store(self, target: ast.expr, value: str, scope: Scope, pad: str) -> list[str]:
        if isinstance(target, ast.Name):
            if target.id not in scope.local:
                raise NotTranslatable(f"assignment to global {target.id}")
            return [f"{pad}{_c_name(target.id)} = {value};"]
        if isinstance(target, ast.Subscript):
            array = self.vtype(target.value, scope)
            if not isinstance(array, ArrayType) or array.record is not None:
                raise NotTranslatable(f"store to {ast.unparse(target)}")
            if not array.written:
                raise NotTranslatable(f"store to read-only {ast.unparse(target.value)}")
            if isinstance(target.slice, ast.Slice):
                # a[:] = value: every element (a one-dimensional array of known size)
                s = target.slice
                if s.lower is not None or s.upper is not None or s.step is not None or len(array.dims) != 1:
                    raise NotTranslatable(f"store to {ast.unparse(target)}")
                n = self.length(target.value, scope)
                return [f"{pad}for (int64_t i_ = 0; i_ < {n}; i_++) "
                        f"{self.pointer(target.value, scope)}[i_] = ({array.ctype})({value});"]
            return [f"{pad}{self.element(target, scope)} = ({array.ctype})({value});"]
        if isinstance(target, ast.Attribute) and isinstance(self.vtype(target.value, scope), RecordType):
            text, t = self.field(target, scope)
            if t is not None:
                raise NotTranslatable(f"store to array {ast.unparse(target)}")
            record = self.vtype(target.value, scope)
            if record.dtype == STATE_DTYPE:
                return [f"{pad}{text} = {value};"]
            ctype = element_ctype(record.dtype.fields[target.attr][0])
            return [f"{pad}{text} = ({ctype})({value});"]
        raise NotTranslatable(f"store to {ast.unparse(target)}")

    def tuple_assign(self, target: ast.Tuple, value: ast.expr, scope: Scope, pad: str) -> list[str]:
        n = len(target.elts)
        if isinstance(value, ast.Tuple) and len(value.elts) == n:
            values = [self.expr(v, scope) for v in value.elts]
            ctypes_ = ["double" if self.kind(v, scope) == FLOAT else "int64_t" for v in value.elts]
            out = [f"{pad}{{"] + [f"{pad}    {c} t{i}_ = {v};" for i, (c, v) in enumerate(zip(ctypes_, values, strict=True))]
            for i, t in enumerate(target.elts):
                out += self.store(t, f"t{i}_", scope, pad + "    ")
            return out + [f"{pad}}}"]
        if isinstance(value, ast.Call):
            call = self.expr(value, scope)
            if self.returns_tuple.get(call.split("(", 1)[0]) != n:
                raise NotTranslatable(f"{ast.unparse(value)} gives no {n} values")
            out = [f"{pad}{{", f"{pad}    tuple_t t_ = {call};"]
            for i, t in enumerate(target.elts):
                out += self.store(t, f"t_.v[{i}]", scope, pad + "    ")
            return out + [f"{pad}}}"]
        raise NotTranslatable(f"assignment {ast.unparse(target)} = {ast.unparse(value)}")


def _inline(compiled_function) -> bool:
    """Whether a compiled function is inline (numba's inline="always"): before numba is in, the project's
    CompiledFunction; after, numba's dispatcher."""
    inline = getattr(compiled_function, "inline", None)
    if inline is None:
        inline = getattr(compiled_function, "targetoptions", {}).get("inline", "never")
    return inline == "always"


def _load(target: ast.expr) -> ast.expr:
    node = ast.parse(ast.unparse(target), mode="eval").body
    return node


# ----- the image -----

def _static_targets(code: np.ndarray, pc: int) -> list[int]:
    """Where the instruction at pc may go besides the next address, when its operands say so (the branch
    targets of rel, addr11, addr16 operands): only a hint for the C compiler, the runner dispatches on the
    PC the handler set."""
    op = int(code[pc])
    ins = TABLE[op]
    nxt = (pc + ins.length) & 0xFFFF
    out = []
    for kind, pos in zip(ins.operands, operand_offsets(ins), strict=True):
        byte = int(code[(pc + pos) & 0xFFFF])
        if kind == "rel":
            out.append((nxt + byte - ((byte & 0x80) << 1)) & 0xFFFF)
        elif kind == "addr11":
            out.append((nxt & 0xF800) | ((op & 0xE0) << 3) | byte)
        elif kind == "addr16":
            out.append(byte << 8 | int(code[(pc + pos + 1) & 0xFFFF]))
    return out


def reachable(code: np.ndarray, image_size: int) -> list[int]:
    """The instruction addresses of the image reachable from the reset and interrupt vectors along the
    static control flow (fall-through, branch and call targets, the return address of each call), plus
    every address a linear sweep of the image decodes, so that code reached only through JMP @A+DPTR or a
    return into the middle of a run is found too. Any address is correct to translate (flash never
    changes); these are the ones worth it."""
    seen: set[int] = set()
    todo = [0x0000] + [int(v) for v in (0x03, 0x0B, 0x13, 0x1B, 0x23, 0x2B)]
    a = 0
    while a < image_size:          # the linear sweep
        todo.append(a)
        ins = TABLE[int(code[a])]
        a += ins.length if ins is not None else 1
    while todo:
        pc = todo.pop()
        while 0 <= pc < image_size and pc not in seen:
            seen.add(pc)
            ins = TABLE[int(code[pc])]
            if ins is None:
                break
            todo += [t for t in _static_targets(code, pc) if t < image_size]
            if ins.mnemonic in ("RET", "RETI", "AJMP", "LJMP", "SJMP", "JMP"):
                break
            pc += ins.length
    return sorted(seen)


REGION_INSTRUCTIONS = 256    # at most, per C function
LEAVE_REGION = -1            # a region's result: the PC went out of it (the runner goes on from there)


def _functions(labels: list[int], code) -> list[list[int]]:
    """The translated addresses cut into the program's functions: from each call target (or vector) to the
    next."""
    starts = {0x0000, 0x0003, 0x000B, 0x0013, 0x001B, 0x0023, 0x002B}
    for pc in labels:
        if TABLE[int(code[pc])].mnemonic in ("LCALL", "ACALL"):
            starts.update(_static_targets(code, pc))
    functions: list[list[int]] = []
    for pc in labels:
        if not functions or pc in starts:
            functions.append([])
        functions[-1].append(pc)
    return functions


def _regions(functions: list[list[int]]) -> list[list[int]]:
    """The functions packed into regions: consecutive ones in one region while it stays within
    REGION_INSTRUCTIONS (a function's loops stay inside one region; a call between two functions of a region
    is a goto, its return a compare and a goto), a function longer than that cut after each
    REGION_INSTRUCTIONS."""
    regions: list[list[int]] = []
    for function in functions:
        if not regions or len(regions[-1]) + len(function) > REGION_INSTRUCTIONS:
            regions.append([])
        for pc in function:
            if len(regions[-1]) >= REGION_INSTRUCTIONS:
                regions.append([])
            regions[-1].append(pc)
    return regions


LEAF_COPY = 32   # at most, the instructions of a leaf function copied into each region that calls it


def _with_leaf_copies(region: list[int], functions: dict[int, list[int]], code) -> list[int]:
    """A region's addresses and those of the small leaf functions (no call inside) its calls reach in other
    regions: each region gets its own copy of them (flash never changes: any address may be translated in
    several places), so the call and its return are jumps inside the region, not a call of another region."""
    members = set(region)
    for pc in region:
        if TABLE[int(code[pc])].mnemonic in ("LCALL", "ACALL"):
            for t in _static_targets(code, pc):
                callee = functions.get(t)
                if (callee and t not in members and len(callee) <= LEAF_COPY
                        and not any(TABLE[int(code[a])].mnemonic in ("LCALL", "ACALL") for a in callee)):
                    members.update(callee)
    return sorted(members)


def _return_addresses(code, labels: list[int]) -> dict[int, list[int]]:
    """For each call target, the return addresses of the calls to it (where its RETs go)."""
    out: dict[int, list[int]] = {}
    for pc in labels:
        ins = TABLE[int(code[pc])]
        if ins.mnemonic in ("LCALL", "ACALL"):
            for t in _static_targets(code, pc):
                out.setdefault(t, []).append((pc + ins.length) & 0xFFFF)
    return out


class Handler:
    """One handler's C (its body translated) and what it does to the run: sets the PC, may leave a special
    SFR write due (w), changes the run loop's checks (RETI: the checks come right after it)."""

    def __init__(self, lines: list[str], sets_pc: bool, sets_w: bool, checks_after: bool):
        self.lines, self.sets_pc, self.sets_w, self.checks_after = lines, sets_pc, sets_w, checks_after

    @property
    def ends_run(self) -> bool:
        return self.sets_pc or self.checks_after


RETURN_HINTS = 8   # at most, the return addresses a RET is compared with before the dispatch


def _region_function(k: int, region: list[int], entry: int, handlers: dict, code, decoded,
                     calls: dict[str, str], region_of: dict[int, int], returns: dict[int, list[int]],
                     function_of: dict[int, int]) -> str:
    """Region k's C function: its instructions in runs (straight-line code up to a jump), the runner's
    dispatch. Entered at an instruction (a jump's target, the runner's PC), a run goes on without a test
    per instruction when all its remaining instructions start within the budget (cycles < fast_until,
    instr < max_instr); else it goes on one instruction at a time, each tested, and returns for the checks
    where the interpreter would run them (CHECKS_DUE). With m->force the first instruction runs untested
    (the checks just said: execute it)."""
    read_call, write_call, checks_call = calls["read"], calls["write"], calls["checks"]
    words = [int(decoded[pc]) for pc in region]
    cycles_of = [(e >> cpu.DISPATCH_CYCLES_SHIFT) & 0xFF for e in words]
    next_of = [(pc + ((e >> cpu.DISPATCH_LENGTH_SHIFT) & 0xFF)) & 0xFFFF for pc, e in zip(region, words, strict=True)]
    ends_run = [handlers[e & 0xFF].ends_run or i + 1 == len(region) or next_of[i] != region[i + 1]
                for i, e in enumerate(words)]
    # from each instruction to the end of its run: the cycles before the run's last instruction starts, and
    # the instructions after this one
    before_last, after = [0] * len(region), [0] * len(region)
    for i in reversed(range(len(region))):
        if not ends_run[i]:
            before_last[i] = cycles_of[i] + before_last[i + 1]
            after[i] = 1 + after[i + 1]
    inside = set(region)
    body: list[str] = []
    for i, pc in enumerate(region):
        e = words[i]
        handler = handlers[e & 0xFF]
        n, nxt = cycles_of[i], next_of[i]
        op, b1, b2 = ((e >> s) & 0xFF for s in (cpu.DECODED_OPCODE_SHIFT, cpu.DECODED_B1_SHIFT,
                                                 cpu.DECODED_B2_SHIFT))
        ins = TABLE[op]
        body += [f"L_{pc:04X}:  /* {ins.mnemonic} {','.join(ins.operands)} */",
                 f"    if (cycles + {before_last[i]} >= fast_until || instr + {after[i]} >= max_instr) {{",
                 f"        if (cycles >= fast_until || instr >= max_instr) {{ pc = {pc}; goto checks; }}",
                 "        stepping = 1;",
                 "    } else stepping = 0;",
                 f"B_{pc:04X}:",
                 "    {",
                 f"        const int64_t op = {op}, b1 = {b1}, b2 = {b2};",
                 "        (void)op; (void)b1; (void)b2;"]
        reads = e >> cpu.DECODED_READ_SHIFT
        if reads:
            # the read's side effect first, on the counters in the state record (as the interpreter)
            body += [f"        {{ const int64_t reads = {reads};",
                     f"          st[F_PC] = {pc}; st[F_CYCLES] = cycles; st[F_INSTR] = instr; {read_call}; }}"]
        body.append(f"        pc = {pc + ((e >> cpu.DISPATCH_LENGTH_SHIFT) & 0xFF)};   /* the loop's PC advance (masked below) */")
        if handler.sets_w:
            body.append("        w = 0;")
        body += handler.lines
        body += ["        pc &= 0xFFFF;", f"        cycles += {n};", "        instr += 1;"]
        if handler.sets_w and not (handler.sets_pc or handler.checks_after):
            # the special write here, then on at the next instruction (its label tests the new budget)
            body += ["        if (w != 0) {",
                     f"            last = {n};",
                     "            st[F_PC] = pc; st[F_CYCLES] = cycles; st[F_INSTR] = instr;",
                     f"            {{ const int64_t t = cycles - last + 1; if (!{write_call}) goto stop; }}",
                     "            pc = st[F_PC]; cycles = st[F_CYCLES]; fast_until = st[F_FAST_UNTIL];",
                     "            max_instr = st[F_MAX_INSTR];",
                     f"            if (pc == {nxt}) goto L_{nxt:04X};" if nxt in inside else "",
                     "            goto dispatch;",
                     "        }"]
        elif handler.sets_w:
            body.append(f"        if (w != 0) {{ last = {n}; goto write; }}")
        body.append("    }")
        if handler.checks_after:
            # it changed the checks' own state (RETI: a poll due only when a source is pending): the budget
            # again from the state record, then on at the PC it set (its label tests the budget)
            body.append("    fast_until = st[F_FAST_UNTIL]; max_instr = st[F_MAX_INSTR];")
            body.append("    goto dispatch;")
        elif handler.sets_pc:
            # where it may go, each a compare and a direct jump (in this region) or call (another region's):
            # its operand's target, a RET's return addresses (after the calls to its function)
            targets = [nxt] + _static_targets(code, pc)
            if ins.mnemonic == "RET":
                targets += returns.get(function_of[pc], [])[:RETURN_HINTS]
            for t in dict.fromkeys(targets):
                if t in inside:
                    body.append(f"    if (pc == {t}) goto L_{t:04X};")
                elif t in region_of:
                    body.append(f"    if (pc == {t}) {{ m->pc = pc; m->cycles = cycles; m->instr = instr;"
                                f" return region_{region_of[t]}(m); }}")
            body.append("    goto dispatch;")
        elif ends_run[i]:
            body.append(f"    goto L_{nxt:04X};" if nxt in inside else "    goto leave;")
        else:
            body.append(f"    if (stepping) goto L_{nxt:04X};")
            body.append(f"    goto B_{nxt:04X};")
    forced = [f"        case {pc}: goto B_{pc:04X};" for pc in region]
    switch = [f"        case {pc}: goto L_{pc:04X};" for pc in region]
    kind = cpu.NATIVE_KIND_SHIFT
    return "\n".join([
        f"REGION int64_t region_{k}(machine *m) {{",
        "    const uint8_t *code = m->code, *pins = m->pins;",
        "    uint8_t *restrict iram = m->iram, *restrict sfr = m->sfr, *restrict xram = m->xram;",
        "    int64_t *restrict st = m->st;",
        "    const int64_t xram_len = m->xram_len;",
        "    int64_t fast_until = st[F_FAST_UNTIL], max_instr = st[F_MAX_INSTR];",
        "    int64_t pc = m->pc, cycles = m->cycles, instr = m->instr, w = 0, last = 0, stepping = 0;",
        "    (void)code; (void)xram; (void)xram_len; (void)pins; (void)st;",
        "    if (m->force) goto forced;",
        f"    if (pc == {entry}) goto L_{entry:04X};   /* a call's entry: no dispatch */",
        "dispatch:",
        "    switch (pc) {",
        *switch,
        "        default: goto leave;",
        "    }",
        *body,
        "write:   /* a special SFR write due at its instruction's cycle: done here, or by the interpreter when a",
        "            board device or the run's stop watches a bit it changes */",
        "    st[F_PC] = pc; st[F_CYCLES] = cycles; st[F_INSTR] = instr;",
        f"    {{ const int64_t t = cycles - last + 1; if (!{write_call}) goto stop; }}",
        "    pc = st[F_PC]; cycles = st[F_CYCLES]; fast_until = st[F_FAST_UNTIL]; max_instr = st[F_MAX_INSTR];",
        "    goto dispatch;",
        "checks:  /* the run loop's checks before the instruction at pc */",
        "    st[F_PC] = pc; st[F_CYCLES] = cycles; st[F_INSTR] = instr;",
        f"    {{ const int64_t r = {checks_call};",
        "      if (r >= 0) {",
        "          m->pc = st[F_PC]; m->cycles = st[F_CYCLES]; m->instr = instr;",
        f"          return (INT64_C({cpu.NATIVE_STOP}) << {kind}) | r;",
        "      } }",
        "    pc = st[F_PC]; cycles = st[F_CYCLES]; fast_until = st[F_FAST_UNTIL]; max_instr = st[F_MAX_INSTR];",
        "    m->force = 1;",
        "forced:  /* execute the instruction at pc now, untested (the checks said so) */",
        "    m->force = 0;",
        "    stepping = 1;",
        "    switch (pc) {",
        *forced,
        "        default: m->force = 1; goto leave;",
        "    }",
        "leave:",
        "    m->pc = pc; m->cycles = cycles; m->instr = instr;",
        "    if (pc < IMAGE_SIZE && REGION_OF[pc] >= 0) return REGIONS[REGION_OF[pc]](m);   /* a tail call */",
        "    return LEAVE;",
        "stop:",
        "    m->pc = pc; m->cycles = cycles; m->instr = instr;",
        f"    return (INT64_C({cpu.NATIVE_WRITE}) << {kind}) | w | (last << {cpu.NATIVE_CYCLES_SHIFT});",
        "}"])


# What a region function reaches through its machine (m->...) rather than as a local of its own
MACHINE_FIELDS = ("watch", "rxq", "rxq_len", "rxq_bit", "txq", "txq_len", "tx_stop")


def _loop_call(translator: CTranslator, call: str, names: set[str]) -> str:
    """The C call of one of cpu.py's compiled functions from a region function (the machine's arrays and
    tx_stop through `m->`; the runner itself, which holds the machine, reads them with `m.`)."""
    text = translator.expr(ast.parse(call, mode="eval").body, Scope(dict(vars(cpu)), names | set(ARRAYS)))
    return re.sub(r"\b(" + "|".join(MACHINE_FIELDS) + r")\b", r"m->\1", text)


def _handlers(translator: CTranslator) -> dict[int, Handler | str]:
    """Each handler number's C, or why it is left to the interpreter."""
    scope_names = dict(vars(cpu))
    out: dict[int, Handler | str] = {}
    for h, body in handler_bodies().items():
        why = stays_interpreted(body)
        if why is None:
            assigned = _assigned_names(body)
            local = set(LOOP_LOCALS) | assigned | set(ARRAYS)
            try:
                lines = translator.block(body, Scope(scope_names, local), 2)
                decls = sorted(assigned - set(LOOP_LOCALS))
                if decls:
                    lines.insert(0, f"        int64_t {', '.join(_c_name(d) for d in decls)};")
                out[h] = Handler(lines, "pc" in assigned, "w" in assigned, changes_checks(body))
                continue
            except NotTranslatable as exc:
                why = f"not translated: {exc}"
        out[h] = why
    return out


def translate_image(code: np.ndarray, decoded: np.ndarray, image_size: int, units: int = 1) -> tuple[list[str], dict]:
    """The C sources of the runner for this image, `units` translation units at most (fewer for a small image:
    UNIT_INSTRUCTIONS each at least), and what it translated ({"translated": n, "left": {reason: n}}). Each
    unit has the run loop's functions, the tables and the region prototypes; the regions are shared out in
    address order, in parts of about equal size; the first unit holds the runner."""
    translator = CTranslator()
    handlers = _handlers(translator)
    # the run loop's own work, from the same sources: its checks (events, timers, UART, interrupts, idle),
    # a special SFR write an instruction left, the side effect of a timer SFR or SCON read
    calls = {"checks": _loop_call(translator, "_checks(iram, sfr, st, rxq, rxq_bit, txq, tx_stop)", {"tx_stop"}),
             "write": _loop_call(translator, "_write_due_inside(w, t, sfr, st, pins, watch, rxq)", {"w", "t"}),
             "read": _loop_call(translator, "_read_side_effects(sfr, st, reads)", {"reads"})}
    addresses = reachable(code, image_size)
    labels: list[int] = []
    left: dict[str, int] = {}
    for pc in addresses:
        entry = handlers.get(int(decoded[pc]) & 0xFF, "no handler (the undefined opcode)")
        if isinstance(entry, str):
            left[entry] = left.get(entry, 0) + 1
            continue
        labels.append(pc)
    # Regions of consecutive instructions, one C function each (the compiler's time grows faster than the
    # function's size): a jump inside a region is a goto, one out of it goes back to the runner's loop
    program = _functions(labels, code)
    regions = _regions(program)
    region_of = np.full(image_size, -1, dtype=np.int16)
    region_index = {pc: k for k, region in enumerate(regions) for pc in region}
    returns = _return_addresses(code, labels)
    by_start = {f[0]: f for f in program}
    function_of = {pc: f[0] for f in program for pc in f}
    functions = []
    for k, region in enumerate(regions):
        region_of[region] = k
        functions.append(_region_function(k, _with_leaf_copies(region, by_start, code), region[0], handlers, code,
                                          decoded, calls, region_index, returns, function_of))
    fields = ", ".join(f"F_{name.upper()} = {FIELD_INDEX[name]}" for name in ("pc", "cycles", "instr", "fast_until",
                                                                                "max_instr"))
    kind = cpu.NATIVE_KIND_SHIFT
    head = "\n".join([
        "/* Generated by emulator/native.py from emulator/cpu.py's run loop and the functions it calls: do not"
        " edit. */",
        "#include <stdint.h>",
        "#include <stdlib.h>",
        "#include <math.h>",
        PRELUDE,
        f"typedef struct {{ int64_t v[{TUPLE_SIZE}]; }} tuple_t;   /* a compiled function's tuple result */",
        f"enum {{ {fields} }};",
        f"#define LEAVE INT64_C({LEAVE_REGION})",
        "typedef struct { const uint8_t *code; uint8_t *iram, *sfr, *xram; int64_t xram_len; const uint8_t *pins;",
        "                 int64_t *st; const uint8_t *watch; const int64_t *rxq; int64_t rxq_len;",
        "                 const double *rxq_bit; int64_t *txq; int64_t txq_len, tx_stop;",
        "                 int64_t pc, cycles, instr, force; } machine;",
        *translator.tables.values(),
        "#pragma GCC push_options",
        "#pragma GCC optimize (\"O2\")   /* the run loop's functions: few, and called on every event */",
        *translator.functions.values(),
        "#pragma GCC pop_options",
        f"#define IMAGE_SIZE {image_size}",
        "/* a region may call one that another translation unit holds: hidden, so the call is direct */",
        "#define REGION __attribute__((noinline, visibility(\"hidden\")))",
        *[f"REGION int64_t region_{k}(machine *m);" for k in range(len(regions))],
        f"static int64_t (*const REGIONS[{max(len(regions), 1)}])(machine *) = {{"
        + ", ".join(f"region_{k}" for k in range(len(regions))) + ("" if regions else "0") + "};",
        f"static const int16_t REGION_OF[{max(image_size, 1)}] = {{{', '.join(str(int(v)) for v in region_of)}}};",
        ""])
    runner = "\n".join([
        f"int64_t {RUNNER}(int64_t code_, int64_t iram_, int64_t sfr_, int64_t xram_, int64_t xram_len,",
        "                   int64_t pins_, int64_t st_, int64_t watch_, int64_t rxq_, int64_t rxq_len,",
        "                   int64_t rxq_bit_, int64_t txq_, int64_t txq_len, int64_t tx_stop) {",
        "    uint8_t *iram = (uint8_t *)iram_, *sfr = (uint8_t *)sfr_;",
        "    const uint8_t *pins = (const uint8_t *)pins_, *watch = (const uint8_t *)watch_;",
        "    int64_t *st = (int64_t *)st_, *txq = (int64_t *)txq_;",
        "    const int64_t *rxq = (const int64_t *)rxq_;",
        "    const double *rxq_bit = (const double *)rxq_bit_;",
        "    machine m = {(const uint8_t *)code_, iram, sfr, (uint8_t *)xram_, xram_len, pins, st, watch, rxq, rxq_len,",
        "                 rxq_bit, txq, txq_len, tx_stop, st[F_PC], st[F_CYCLES], st[F_INSTR], 0};",
        "    for (;;) {",
        "        if (!m.force && (m.cycles >= st[F_FAST_UNTIL] || m.instr >= st[F_MAX_INSTR])) {",
        "            st[F_PC] = m.pc; st[F_CYCLES] = m.cycles; st[F_INSTR] = m.instr;",
        f"            int64_t r = {calls['checks'].replace('m->', 'm.')};",
        "            m.pc = st[F_PC]; m.cycles = st[F_CYCLES];",
        f"            if (r >= 0) return (INT64_C({cpu.NATIVE_STOP}) << {kind}) | r;",
        "            m.force = 1;       /* execute the instruction at the PC now */",
        "        }",
        "        if (!(m.pc < IMAGE_SIZE && REGION_OF[m.pc] >= 0)) {",
        "            st[F_PC] = m.pc; st[F_CYCLES] = m.cycles; st[F_INSTR] = m.instr;",
        f"            return INT64_C({cpu.NATIVE_EXECUTE}) << {kind};",
        "        }",
        "        int64_t r = REGIONS[REGION_OF[m.pc]](&m);",
        "        if (r != LEAVE) {",
        "            st[F_PC] = m.pc; st[F_CYCLES] = m.cycles; st[F_INSTR] = m.instr;",
        "            return r;",
        "        }",
        "    }",
        "}",
        ""])
    parts = _shares(functions, max(1, min(units, len(labels) // UNIT_INSTRUCTIONS)))
    sources = [head + "\n".join(part) + "\n" + (runner if i == 0 else "") for i, part in enumerate(parts)]
    return sources, {"translated": len(labels), "left": left}


def _shares(functions: list[str], n: int) -> list[list[str]]:
    """The region functions in n consecutive parts of about equal source size (the compiler's time)."""
    total = sum(map(len, functions)) or 1
    parts: list[list[str]] = [[] for _ in range(n)]
    done = 0
    for f in functions:
        parts[min(n - 1, done * n // total)].append(f)
        done += len(f)
    return parts


# ----- build, cache, load -----

def compiler() -> str | None:
    """The C compiler the engine is built with (CC, else cc, else gcc), or None."""
    for name in ((os.environ.get("CC") or "").split()[:1] or []) + ["cc", "gcc"]:
        path = shutil.which(name)
        if path:
            return path
    return None


@functools.cache
def _compiler_identity(cc: str) -> bytes:
    try:
        return subprocess.run([cc, "--version"], capture_output=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return b""


# -O1: half the compile time of -O2 for the same speed of the translated code (bench/native_engine.py);
# sibling calls: a region leaves for the next by a jump, never a deeper stack
CFLAGS = ("-O1", "-foptimize-sibling-calls", "-ffp-contract=off", "-fPIC", "-w")
LINK_FLAGS = ("-shared",)
# a large image is compiled as several translation units at once (build_units): about half the wall time on
# two cores; a unit has UNIT_INSTRUCTIONS translated instructions at least (a small image is one unit)
MAX_UNITS = 4
UNIT_INSTRUCTIONS = 1000


def cache_key(image: bytes, cc: str) -> str:
    h = hashlib.sha256(compiled.key.encode() + b"\0" + Path(__file__).read_bytes() + b"\0" + bytes(image)
                       + b"\0" + _compiler_identity(cc) + b"\0" + " ".join(CFLAGS + LINK_FLAGS).encode())
    return h.hexdigest()


def cache_directory() -> Path:
    chosen = os.environ.get(DIRECTORY_ENV)
    return Path(chosen) if chosen else compiled.aot_directory()


def library_path(image: bytes, cc: str) -> Path:
    return cache_directory() / f"{NATIVE_PREFIX}{cache_key(image, cc)[:16]}.so"


def first_line(message: str) -> str:
    """The first line of a compiler's message (a build error names it)."""
    return (message.strip().splitlines() or ["(no message)"])[0]


def build_units() -> int:
    """Translation units of a large image: one per core the process may use, at most MAX_UNITS (each unit
    compiles the run loop's functions again; a region's calls to another unit's cost no more than within one)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:          # (not on every platform)
        cores = os.cpu_count() or 1
    return max(1, min(cores, MAX_UNITS))


def _build(cc: str, sources: list[str], tmp: Path, out: Path) -> None:
    """Compile the units at the same time, each to an object file, and link them into `out`."""
    objects, procs = [], []
    for i, source in enumerate(sources):
        c_file, o_file = tmp / f"image{i}.c", tmp / f"image{i}.o"
        c_file.write_text(source)
        objects.append(str(o_file))
        procs.append(subprocess.Popen([cc, *CFLAGS, "-c", "-o", str(o_file), str(c_file)], stdout=subprocess.DEVNULL,
                                      stderr=subprocess.PIPE, text=True))
    errors = [p.communicate()[1] for p in procs]   # (the others compile meanwhile)
    for p, err in zip(procs, errors, strict=True):
        if p.returncode != 0:
            raise NativeBuildError(f"{cc} could not compile the translated image: {first_line(err)}")
    proc = subprocess.run([cc, *LINK_FLAGS, "-o", str(out), *objects, "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise NativeBuildError(f"{cc} could not link the translated image: {first_line(proc.stderr)}")


class NativeImage:
    """The translated image, loaded: `address` is the runner's entry point (what _run takes)."""

    def __init__(self, path: Path, built_s: float | None):
        self.path = path
        self.built_s = built_s               # seconds to translate and compile it here (None: from the cache)
        self.library = ctypes.CDLL(str(path))
        self.address = ctypes.cast(getattr(self.library, RUNNER), ctypes.c_void_p).value


_LOADED: dict[Path, NativeImage] = {}


def load(code: np.ndarray, decoded: np.ndarray, image_size: int, _retry: bool = False) -> NativeImage:
    """The native runner of this image: from the cache, or translated, compiled and cached now (again if the
    cached file went away before it loaded: another process pruned it)."""
    import time

    cc = compiler()
    if cc is None:
        raise NativeBuildError("no C compiler (cc or gcc) for the native engine: install gcc (Debian: build-essential)")
    image = code[:image_size].tobytes()
    path = library_path(image, cc)
    if path in _LOADED:
        return _LOADED[path]
    built = None
    if _retry:
        path.unlink(missing_ok=True)
    if not path.is_file():
        t0 = time.perf_counter()
        sources, _ = translate_image(code, decoded, image_size, build_units())
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=path.parent, prefix=".native-") as tmp:
                out = Path(tmp) / path.name
                _build(cc, sources, Path(tmp), out)
                os.replace(out, path)      # in one step: another process never loads a half-written file
        except OSError as exc:
            raise NativeBuildError(f"{path.parent}: cannot write the translated image "
                                   f"({exc.strerror or exc})") from exc
        built = time.perf_counter() - t0
    else:
        with contextlib.suppress(OSError):
            os.utime(path)                 # recently used: kept by _prune
    try:
        image_lib = NativeImage(path, built)
    except OSError:
        if built is not None or _retry:
            raise NativeBuildError(f"{path}: the compiled translation does not load") from None
        return load(code, decoded, image_size, _retry=True)
    _LOADED[path] = image_lib
    if built is not None:
        _prune(path.parent)
    return image_lib


def _prune(directory: Path) -> None:
    """Keep the CACHE_FILES most recently used translations of the directory (every test image has one)."""
    # Other processes (pytest's workers, a sweep's) build and prune the same directory at the same time: a
    # file listed here may be gone when it is looked at; it is then simply not counted.
    used: list[tuple[float, Path]] = []
    for f in directory.glob(NATIVE_PREFIX + "*.so"):
        try:
            used.append((f.stat().st_mtime, f))
        except FileNotFoundError:
            continue
    used.sort(reverse=True)
    for _, old in used[CACHE_FILES:]:
        old.unlink(missing_ok=True)
