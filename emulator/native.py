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
it calls the native runner with the state arrays. The runner executes translated instructions while the
interpreter would have executed them without its checks: each instruction starts only while cycles <
st.fast_until and instr < st.max_instr (the event horizon, a pending interrupt poll and the limits in one
compare, as the interpreter's own fast path: machine cycles, not instructions, are counted). It returns at
the first instruction that is not translated, at the budget, or right after an instruction whose write is a
special SFR write (a handler's `w`, timers, ports, SCON/SBUF, IE/IP, PCON): the interpreter then does that
write at the instruction's cycle exactly as at its loop's bottom. So an event, an interrupt or a watched
port write falls between the same two instructions on both engines.

The shared object is cached by the hash of the image, the translator and every module the loop draws from
(emulator/jit.py's COMPILED_MODULES) and the compiler's identity, beside numba's cache; it is built with the
system C compiler (`cc -O2 -shared -fPIC`) and loaded with ctypes.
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

import numpy as np

from emulator import cpu
from emulator.cpustate import FIELD_INDEX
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
ARRAY_PARAMETERS = {name: f"{'' if written else 'const '}{ctype} *restrict " for name, (ctype, _, written) in ARRAYS.items()}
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


class Scope:
    """What a body's names are: the module's globals, the locals (and which of them are floats)."""

    def __init__(self, namespace: dict, local: set[str], floats: set[str] = frozenset()):
        self.ns, self.local, self.floats = namespace, local, set(floats)


def _boolean(node: ast.expr) -> bool:
    """Whether an expression's value is a truth value (0 / 1) whatever its operands."""
    return (isinstance(node, (ast.Compare, ast.BoolOp)) or (isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.Not))
            or (isinstance(node, ast.Constant) and isinstance(node.value, bool)))


class CTranslator:
    """Python (the compiled code's subset: int arithmetic on int64 and uint8 arrays, float64 where the UART's
    baud check needs it, if/else, while and for-range loops, calls of compiled functions, tuple results) to
    C. Every integer is an int64_t, every float a double; array elements are read widened and stored truncated
    to the array's type, as numba's code does."""

    def __init__(self):
        self.tables: dict[str, str] = {}          # C declarations of the numpy constant arrays used
        self.functions: dict[str, str] = {}       # C definitions of the helpers, in dependency order
        self.returns_tuple: dict[str, int] = {}   # the helpers that return a tuple: its size
        self.returns: dict[str, str] = {}         # each helper's result kind (INT, FLOAT)
        self._in_progress: set[str] = set()
        self._table_names: dict[int, str] = {}
        self._keep: list[np.ndarray] = []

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
            if isinstance(node.value, ast.Name) and node.value.id not in scope.local:
                owner = scope.ns.get(node.value.id)
                if isinstance(getattr(owner, node.attr, None), (float, np.floating)):
                    return FLOAT
            return INT
        if isinstance(node, ast.Subscript):
            if isinstance(node.value, ast.Name) and node.value.id in ARRAYS:
                return FLOAT if ARRAYS[node.value.id][0] == "double" else INT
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
            cname = self.call(node, scope).split("(", 1)[0]
            return self.returns.get(cname, INT)
        return INT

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
            if isinstance(node.value, ast.Name) and node.value.id == "st" and "st" in scope.local:
                if node.attr not in FIELD_INDEX:
                    raise NotTranslatable(f"state field {node.attr}")
                return f"st[{FIELD_INDEX[node.attr]}]"
            if isinstance(node.value, ast.Name) and node.value.id not in scope.local:
                owner = self._global(node.value.id, scope.ns)
                if isinstance(owner, (types.ModuleType, types.SimpleNamespace)):
                    return self._constant(getattr(owner, node.attr), f"{node.value.id}.{node.attr}")
            raise NotTranslatable(f"attribute {ast.unparse(node)}")
        if isinstance(node, ast.Subscript):
            if (isinstance(node.value, ast.Attribute) and node.value.attr == "shape"
                    and isinstance(node.value.value, ast.Name) and node.value.value.id in SIZED_ARRAYS
                    and node.value.value.id in scope.local
                    and isinstance(node.slice, ast.Constant) and node.slice.value == 0):
                return f"{node.value.value.id}_len"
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
            if len(node.ops) != 1 or type(node.ops[0]) not in ops:
                raise NotTranslatable(f"comparison {ast.unparse(node)}")
            return f"((int64_t)({self.expr(node.left, scope)} {ops[type(node.ops[0])]} " \
                   f"{self.expr(node.comparators[0], scope)}))"
        if isinstance(node, ast.BoolOp):
            # Python's `and`/`or` give an operand, C's 0 / 1: the same only where every operand is a truth value
            if not all(_boolean(v) for v in node.values):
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
        array = node.value
        if isinstance(array, ast.Name) and array.id in ARRAYS and array.id in scope.local:
            columns = ARRAYS[array.id][1]
            if isinstance(node.slice, ast.Tuple):
                if columns == 0 or len(node.slice.elts) != 2:
                    raise NotTranslatable(f"index {ast.unparse(node)}")
                i, j = (self.expr(e, scope) for e in node.slice.elts)
                return f"{array.id}[({i}) * {columns} + ({j})]"
            if columns:
                raise NotTranslatable(f"row {ast.unparse(node)}")
            return f"{array.id}[{self.expr(node.slice, scope)}]"
        if isinstance(node.slice, ast.Tuple):
            raise NotTranslatable(f"index {ast.unparse(node)}")
        return f"{self.expr(array, scope)}[{self.expr(node.slice, scope)}]"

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
        py_func = getattr(target, "py_func", None)
        if py_func is None:
            raise NotTranslatable(f"call of {f.id}")
        kinds = tuple(INT if isinstance(a, ast.Name) and a.id in ARRAYS else self.kind(a, scope) for a in node.args)
        cname = self.function(py_func, kinds, _inline(target))
        args = []
        for a in node.args:
            if isinstance(a, ast.Name) and a.id in ARRAYS:
                if a.id not in scope.local:
                    raise NotTranslatable(f"array {a.id}")
                args.append(f"{a.id}, {a.id}_len" if a.id in SIZED_ARRAYS else a.id)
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
    def function(self, py_func, kinds: tuple[str, ...] = (), inline: bool = True) -> str:
        """The C name of a helper for arguments of these kinds, translating it (and what it calls) on first
        use. Inline helpers (numba's inline="always") stay inline; the others are functions of their own."""
        suffix = "" if FLOAT not in kinds else "_" + "".join(kinds)
        cname = f"f_{py_func.__module__.replace('.', '_')}_{py_func.__name__}{suffix}"
        if cname in self.functions or cname in self._in_progress:
            if cname in self._in_progress:
                raise NotTranslatable(f"recursion through {py_func.__name__}")
            return cname
        self._in_progress.add(cname)
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(py_func)))
            fdef = tree.body[0]
            if not isinstance(fdef, ast.FunctionDef):
                raise NotTranslatable(f"{py_func.__name__} is not a def")
            params = [a.arg for a in fdef.args.args]
            if len(kinds) != len(params):
                raise NotTranslatable(f"{py_func.__name__} called with {len(kinds)} arguments")
            local = set(params) | _assigned_names(fdef.body)
            scope = Scope(py_func.__globals__, local, {p for p, k in zip(params, kinds, strict=True) if k == FLOAT})
            self._float_locals(fdef.body, scope)
            returns = [n for n in ast.walk(fdef) if isinstance(n, ast.Return) and n.value is not None]
            sizes = {len(n.value.elts) for n in returns if isinstance(n.value, ast.Tuple)}
            pair = bool(sizes)
            value = bool(returns)
            result = FLOAT if any(not isinstance(n.value, ast.Tuple) and self.kind(n.value, scope) == FLOAT
                                  for n in returns) else INT
            self.returns[cname] = result
            lines = self.block(fdef.body, scope, 1)
            decls = sorted(local - set(params))
            ret = "tuple_t" if pair else ("double" if result == FLOAT else "int64_t") if value else "void"
            sig = ", ".join(self._parameter(p, p in scope.floats) for p in params)
            body = []
            for ctype, names in (("int64_t", [d for d in decls if d not in scope.floats]),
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
        return cname

    @staticmethod
    def _parameter(p: str, is_float: bool) -> str:
        if p in ARRAYS:
            return f"{ARRAY_PARAMETERS[p]}{p}" + (f", int64_t {p}_len" if p in SIZED_ARRAYS else "")
        return f"{'double' if is_float else 'int64_t'} {_c_name(p)}"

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

    # --- statements
    def block(self, body: list[ast.stmt], scope: Scope, depth: int) -> list[str]:
        out = []
        for stmt in body:
            out += self.statement(stmt, scope, depth)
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
            out = [f"{pad}if ({self.test(node.test, scope)}) {{"] + self.block(node.body, scope, depth + 1)
            if node.orelse:
                out += [f"{pad}}} else {{"] + self.block(node.orelse, scope, depth + 1)
            return out + [f"{pad}}}"]
        if isinstance(node, ast.While):
            if node.orelse:
                raise NotTranslatable("while ... else")
            return ([f"{pad}while ({self.test(node.test, scope)}) {{"] + self.block(node.body, scope, depth + 1)
                    + [f"{pad}}}"])
        if isinstance(node, ast.For):
            return self.for_range(node, scope, depth)
        if isinstance(node, ast.AugAssign):
            binop = ast.BinOp(left=_load(node.target), op=node.op, right=node.value)
            return self.store(node.target, self.expr(binop, scope), scope, pad)
        if isinstance(node, ast.Assign):
            if len(node.targets) != 1:
                raise NotTranslatable(f"chained assignment {ast.unparse(node)}")
            target = node.targets[0]
            if isinstance(target, ast.Tuple):
                return self.tuple_assign(target, node.value, scope, pad)
            return self.store(target, self.expr(node.value, scope), scope, pad)
        raise NotTranslatable(f"statement {ast.unparse(node).splitlines()[0]}")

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
        return ([f"{pad}for (int64_t {k} = {start}, e{depth}_ = {stop}; {k} < e{depth}_; {k}++) {{",
                 f"{pad}    {var} = {k};"] + self.block(node.body, scope, depth + 1) + [f"{pad}}}"])

    def store(self, target: ast.expr, value: str, scope: Scope, pad: str) -> list[str]:
        if isinstance(target, ast.Name):
            if target.id not in scope.local:
                raise NotTranslatable(f"assignment to global {target.id}")
            return [f"{pad}{_c_name(target.id)} = {value};"]
        if isinstance(target, ast.Subscript):
            array = target.value
            if not (isinstance(array, ast.Name) and array.id in ARRAYS and array.id in scope.local):
                raise NotTranslatable(f"store to {ast.unparse(target)}")
            ctype, _, written = ARRAYS[array.id]
            if not written:
                raise NotTranslatable(f"store to read-only {array.id}")
            return [f"{pad}{self.element(target, scope)} = ({ctype})({value});"]
        if isinstance(target, ast.Attribute) and isinstance(target.value, ast.Name) and target.value.id == "st":
            return [f"{pad}{self.expr(_load(target), scope)} = {value};"]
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
            body += [f"        if (w != 0) {{",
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
        f"static __attribute__((noinline)) int64_t region_{k}(machine *m) {{",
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


def translate_image(code: np.ndarray, decoded: np.ndarray, image_size: int) -> tuple[str, dict]:
    """The C source of the runner for this image, and what it translated ({"translated": n, "left":
    {reason: n}})."""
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
    source = "\n".join([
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
        *[f"static int64_t region_{k}(machine *m);" for k in range(len(regions))],
        f"static int64_t (*const REGIONS[{max(len(regions), 1)}])(machine *) = {{"
        + ", ".join(f"region_{k}" for k in range(len(regions))) + ("" if regions else "0") + "};",
        f"static const int16_t REGION_OF[{max(image_size, 1)}] = {{{', '.join(str(int(v)) for v in region_of)}}};",
        *functions,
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
    return source, {"translated": len(labels), "left": left}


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
CFLAGS = ("-O1", "-foptimize-sibling-calls", "-ffp-contract=off", "-shared", "-fPIC", "-w")


def cache_key(image: bytes, cc: str) -> str:
    h = hashlib.sha256(compiled.key.encode() + b"\0" + Path(__file__).read_bytes() + b"\0" + bytes(image)
                       + b"\0" + _compiler_identity(cc) + b"\0" + " ".join(CFLAGS).encode())
    return h.hexdigest()


def cache_directory() -> Path:
    chosen = os.environ.get(DIRECTORY_ENV)
    return Path(chosen) if chosen else compiled.aot_directory()


def library_path(image: bytes, cc: str) -> Path:
    return cache_directory() / f"{NATIVE_PREFIX}{cache_key(image, cc)[:16]}.so"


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
        source, _ = translate_image(code, decoded, image_size)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=path.parent, prefix=".native-") as tmp:
                c_file = Path(tmp) / "image.c"
                c_file.write_text(source)
                out = Path(tmp) / path.name
                proc = subprocess.run([cc, *CFLAGS, "-o", str(out), str(c_file), "-lm"], capture_output=True, text=True)
                if proc.returncode != 0:
                    first = (proc.stderr.strip().splitlines() or ["(no message)"])[0]
                    raise NativeBuildError(f"{cc} could not compile the translated image: {first}")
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
