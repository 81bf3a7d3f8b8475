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
import shutil
import subprocess
import tempfile
import textwrap
import types
from pathlib import Path

import numpy as np

from emulator import cpu
from emulator.cpustate import FIELD_INDEX
from emulator.jit import compiled
from emulator.opcodes import TABLE, H, operand_offsets

ENGINES = ("interp", "native")
DEFAULT_ENGINE = "native"          # the fastest, where a C compiler is
ENGINE_ENV = "EMULATOR_ENGINE"     # interp | native: the engine when the caller names none
DIRECTORY_ENV = "EMULATOR_NATIVE_DIR"   # where the translated images are cached (default: beside numba's cache)
NATIVE_PREFIX = "native_"          # the shared objects' names: NATIVE_PREFIX + key's first 16 hex digits
CACHE_FILES = 48                   # translations kept per cache directory (the least recently used go first)
RUNNER = "native_run"              # the C entry point
# (restrict: the arrays never overlap, so the C compiler keeps ACC, PSW and the like in registers across the
# stores to the others)
ARRAY_PARAMETERS = {"code": "const uint8_t *restrict ", "iram": "uint8_t *restrict ", "sfr": "uint8_t *restrict ",
                    "xram": "uint8_t *restrict ", "pins": "const uint8_t *restrict ", "st": "int64_t *restrict "}
LOOP_LOCALS = ("pc", "w", "op", "b1", "b2")    # _run's variables the handler bodies use (set per instruction)
C_KEYWORDS = {"auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
              "extern", "float", "for", "goto", "if", "int", "long", "register", "return", "short", "signed",
              "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void", "volatile", "while"}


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
        elif isinstance(node, ast.AugAssign):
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
    """Why a handler is left to the interpreter whatever its operands, or None: it leaves the loop (break),
    or it changes the loop's own checks (st.fast_until / st.irq_check: the budget the runner was given)."""
    if any(isinstance(n, ast.Break) for n in ast.walk(ast.Module(body=body, type_ignores=[]))):
        return "it stops the run loop"
    if _writes_attribute(body, "st", ("fast_until", "irq_check", "irq_skip", "max_instr")):
        return "it changes the run loop's checks"
    return None


# ----- Python subset to C -----

def _c_name(name: str) -> str:
    return f"{name}_" if name in C_KEYWORDS else name


def _literal(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "1" if value else "0"
    v = int(value)
    return f"INT64_C({v})" if not -(1 << 31) <= v < 1 << 31 else str(v)


class CTranslator:
    """Python (the handlers' subset: int arithmetic on int64 and uint8 arrays, if/else, calls of inline
    helpers, tuple results) to C. Every scalar is an int64_t; array elements are read as int64 and stored
    truncated to the array's type, as numba's code does."""

    def __init__(self):
        self.tables: dict[str, str] = {}          # C declarations of the numpy constant arrays used
        self.functions: dict[str, str] = {}       # C definitions of the helpers, in dependency order
        self.returns_pair: dict[str, bool] = {}
        self._in_progress: set[str] = set()
        self._table_names: dict[int, str] = {}
        self._keep: list[np.ndarray] = []

    # --- names and constants
    def _global(self, name: str, namespace: dict):
        if name not in namespace:
            raise NotTranslatable(f"name {name} (not a global of its module)")
        return namespace[name]

    def _constant(self, value, what: str) -> str:
        if isinstance(value, (bool, int, np.integer, np.bool_)):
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

    # --- expressions
    def expr(self, node: ast.expr, scope) -> str:
        ns, local = scope
        if isinstance(node, ast.Constant):
            if isinstance(node.value, (bool, int)):
                return _literal(node.value)
            raise NotTranslatable(f"constant {node.value!r}")
        if isinstance(node, ast.Name):
            if node.id in local:
                return _c_name(node.id)
            return self._constant(self._global(node.id, ns), node.id)
        if isinstance(node, ast.Attribute):
            if isinstance(node.value, ast.Name) and node.value.id == "st" and "st" in local:
                if node.attr not in FIELD_INDEX:
                    raise NotTranslatable(f"state field {node.attr}")
                return f"st[{FIELD_INDEX[node.attr]}]"
            if isinstance(node.value, ast.Name) and node.value.id not in local:
                owner = self._global(node.value.id, ns)
                if isinstance(owner, (types.ModuleType, types.SimpleNamespace)):
                    return self._constant(getattr(owner, node.attr), f"{node.value.id}.{node.attr}")
            raise NotTranslatable(f"attribute {ast.unparse(node)}")
        if isinstance(node, ast.Subscript):
            if (isinstance(node.value, ast.Attribute) and node.value.attr == "shape"
                    and isinstance(node.value.value, ast.Name) and node.value.value.id == "xram"
                    and isinstance(node.slice, ast.Constant) and node.slice.value == 0):
                return "xram_len"
            return f"((int64_t){self.expr(node.value, scope)}[{self.index(node.slice, scope)}])"
        if isinstance(node, ast.BinOp):
            ops = {ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.FloorDiv: "/", ast.Mod: "%", ast.BitAnd: "&",
                   ast.BitOr: "|", ast.BitXor: "^", ast.LShift: "<<", ast.RShift: ">>"}
            if type(node.op) not in ops:
                raise NotTranslatable(f"operator {ast.unparse(node)}")
            # // and % of the handlers take non-negative operands only (DIV AB), where C's agree with Python's
            return f"({self.expr(node.left, scope)} {ops[type(node.op)]} {self.expr(node.right, scope)})"
        if isinstance(node, ast.UnaryOp):
            ops = {ast.Not: "!", ast.Invert: "~", ast.USub: "-"}
            if type(node.op) not in ops:
                raise NotTranslatable(f"operator {ast.unparse(node)}")
            return f"({ops[type(node.op)]}{self.expr(node.operand, scope)})"
        if isinstance(node, ast.Compare):
            ops = {ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">="}
            if len(node.ops) != 1 or type(node.ops[0]) not in ops:
                raise NotTranslatable(f"comparison {ast.unparse(node)}")
            return f"((int64_t)({self.expr(node.left, scope)} {ops[type(node.ops[0])]} " \
                   f"{self.expr(node.comparators[0], scope)}))"
        if isinstance(node, ast.BoolOp):
            # only as a truth value in the handlers' code (C's && and || give 0 / 1)
            op = " && " if isinstance(node.op, ast.And) else " || "
            return "((int64_t)(" + op.join(self.expr(v, scope) for v in node.values) + "))"
        if isinstance(node, ast.IfExp):
            return f"({self.expr(node.test, scope)} ? {self.expr(node.body, scope)} : {self.expr(node.orelse, scope)})"
        if isinstance(node, ast.Call):
            return self.call(node, scope)
        raise NotTranslatable(f"expression {ast.unparse(node)}")

    def index(self, node: ast.expr, scope) -> str:
        if isinstance(node, ast.Tuple):
            raise NotTranslatable(f"index {ast.unparse(node)}")
        return self.expr(node, scope)

    def call(self, node: ast.Call, scope) -> str:
        ns, local = scope
        f = node.func
        if node.keywords:
            raise NotTranslatable(f"keyword arguments in {ast.unparse(node)}")
        if isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id == "np":
            (arg,) = node.args
            casts = {"int64": "(int64_t)", "uint16": "(int64_t)(uint16_t)", "uint8": "(int64_t)(uint8_t)"}
            if f.attr not in casts:
                raise NotTranslatable(f"np.{f.attr}")
            return f"({casts[f.attr]}{self.expr(arg, scope)})"
        if not isinstance(f, ast.Name) or f.id in local:
            raise NotTranslatable(f"call {ast.unparse(node)}")
        target = self._global(f.id, ns)
        py_func = getattr(target, "py_func", None)
        if py_func is None:
            raise NotTranslatable(f"call of {f.id}")
        cname = self.function(py_func)
        args = []
        for a in node.args:
            if isinstance(a, ast.Name) and a.id in ARRAY_PARAMETERS:
                if a.id not in local:
                    raise NotTranslatable(f"array {a.id}")
                args.append("xram, xram_len" if a.id == "xram" else a.id)
            else:
                args.append(self.expr(a, scope))
        return f"{cname}({', '.join(args)})"

    # --- functions
    def function(self, py_func) -> str:
        """The C name of a helper, translating it (and what it calls) on first use."""
        cname = f"f_{py_func.__module__.replace('.', '_')}_{py_func.__name__}"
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
            local = set(params) | _assigned_names(fdef.body)
            scope = (py_func.__globals__, local)
            pair = any(isinstance(n, ast.Return) and isinstance(n.value, ast.Tuple) for n in ast.walk(fdef))
            value = any(isinstance(n, ast.Return) and n.value is not None for n in ast.walk(fdef))
            lines = self.block(fdef.body, scope, 1)
            decls = sorted(local - set(params))
            ret = "pair" if pair else "int64_t" if value else "void"
            sig = ", ".join(("uint8_t *restrict xram, int64_t xram_len" if p == "xram" else f"{ARRAY_PARAMETERS[p]}{p}")
                            if p in ARRAY_PARAMETERS else f"int64_t {_c_name(p)}" for p in params)
            body = ([f"    int64_t {', '.join(_c_name(d) for d in decls)};"] if decls else []) + lines
            if value and not pair:
                body.append("    return 0;")
            self.functions[cname] = (f"static inline __attribute__((always_inline)) {ret} {cname}({sig}) {{\n"
                                     + "\n".join(body) + "\n}")
            self.returns_pair[cname] = pair
        finally:
            self._in_progress.discard(cname)
        return cname

    # --- statements
    def block(self, body: list[ast.stmt], scope, depth: int) -> list[str]:
        out = []
        for stmt in body:
            out += self.statement(stmt, scope, depth)
        return out

    def statement(self, node: ast.stmt, scope, depth: int) -> list[str]:
        pad = "    " * depth
        if isinstance(node, ast.Expr):
            if isinstance(node.value, ast.Constant) and isinstance(node.value.value, str):
                return []      # a docstring
            return [f"{pad}{self.expr(node.value, scope)};"]
        if isinstance(node, ast.Pass):
            return [f"{pad};"]
        if isinstance(node, ast.Return):
            if node.value is None:
                return [f"{pad}return;"]
            if isinstance(node.value, ast.Tuple):
                a, b = (self.expr(v, scope) for v in node.value.elts)
                return [f"{pad}return (pair){{{a}, {b}}};"]
            return [f"{pad}return {self.expr(node.value, scope)};"]
        if isinstance(node, ast.If):
            out = [f"{pad}if ({self.expr(node.test, scope)}) {{"] + self.block(node.body, scope, depth + 1)
            if node.orelse:
                out += [f"{pad}}} else {{"] + self.block(node.orelse, scope, depth + 1)
            return out + [f"{pad}}}"]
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

    def store(self, target: ast.expr, value: str, scope, pad: str) -> list[str]:
        ns, local = scope
        if isinstance(target, ast.Name):
            if target.id not in local:
                raise NotTranslatable(f"assignment to global {target.id}")
            return [f"{pad}{_c_name(target.id)} = {value};"]
        if isinstance(target, ast.Subscript):
            array = target.value
            if not (isinstance(array, ast.Name) and array.id in ARRAY_PARAMETERS and array.id in local):
                raise NotTranslatable(f"store to {ast.unparse(target)}")
            if array.id in ("code", "pins"):
                raise NotTranslatable(f"store to read-only {array.id}")
            ctype = "int64_t" if array.id == "st" else "uint8_t"
            return [f"{pad}{array.id}[{self.index(target.slice, scope)}] = ({ctype})({value});"]
        if isinstance(target, ast.Attribute) and isinstance(target.value, ast.Name) and target.value.id == "st":
            return [f"{pad}{self.expr(_load(target), scope)} = {value};"]
        raise NotTranslatable(f"store to {ast.unparse(target)}")

    def tuple_assign(self, target: ast.Tuple, value: ast.expr, scope, pad: str) -> list[str]:
        if len(target.elts) != 2:
            raise NotTranslatable(f"assignment {ast.unparse(target)}")
        if isinstance(value, ast.Tuple):
            a, b = (self.expr(v, scope) for v in value.elts)
        elif isinstance(value, ast.Call):
            call = self.expr(value, scope)
            if not self.returns_pair.get(call.split("(", 1)[0]):
                raise NotTranslatable(f"{ast.unparse(value)} gives no pair")
            out = [f"{pad}{{", f"{pad}    pair t_ = {call};"]
            out += self.store(target.elts[0], "t_.a", scope, pad + "    ")
            out += self.store(target.elts[1], "t_.b", scope, pad + "    ")
            return out + [f"{pad}}}"]
        else:
            raise NotTranslatable(f"assignment {ast.unparse(target)} = {ast.unparse(value)}")
        out = [f"{pad}{{", f"{pad}    int64_t t0_ = {a}, t1_ = {b};"]
        out += self.store(target.elts[0], "t0_", scope, pad + "    ")
        out += self.store(target.elts[1], "t1_", scope, pad + "    ")
        return out + [f"{pad}}}"]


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


def _regions(labels: list[int], code) -> list[list[int]]:
    """The translated addresses cut into regions: a new one at each call target (a function of the program:
    its loops stay inside one region) and after REGION_INSTRUCTIONS."""
    starts = {0x0000, 0x0003, 0x000B, 0x0013, 0x001B, 0x0023, 0x002B}
    for pc in labels:
        if TABLE[int(code[pc])].mnemonic in ("LCALL", "ACALL"):
            starts.update(_static_targets(code, pc))
    regions: list[list[int]] = []
    for pc in labels:
        if not regions or pc in starts or len(regions[-1]) >= REGION_INSTRUCTIONS:
            regions.append([])
        regions[-1].append(pc)
    return regions


def _region_function(k: int, region: list[int], inside: set[int], handler_c: dict, code, decoded) -> str:
    """Region k's C function: its instructions in runs (straight-line code up to a jump), the runner's
    dispatch. Entered at an instruction (a jump's target, the runner's PC), a run goes on only if all its
    remaining instructions start within the budget (cycles < fast_until, instr < max_instr): one test per
    entry, not per instruction; else the interpreter steps to the budget's end."""
    words = [int(decoded[pc]) for pc in region]
    cycles_of = [(e >> cpu.DISPATCH_CYCLES_SHIFT) & 0xFF for e in words]
    next_of = [(pc + ((e >> cpu.DISPATCH_LENGTH_SHIFT) & 0xFF)) & 0xFFFF for pc, e in zip(region, words, strict=True)]
    ends_run = [handler_c[e & 0xFF][1] or i + 1 == len(region) or next_of[i] != region[i + 1]
                for i, e in enumerate(words)]
    # from each instruction to the end of its run: the cycles before the run's last instruction starts, and
    # the instructions after this one
    before_last, after = [0] * len(region), [0] * len(region)
    for i in reversed(range(len(region))):
        if not ends_run[i]:
            before_last[i] = cycles_of[i] + before_last[i + 1]
            after[i] = 1 + after[i + 1]
    body: list[str] = []
    for i, pc in enumerate(region):
        e = words[i]
        lines, sets_pc, sets_w = handler_c[e & 0xFF]
        n, nxt = cycles_of[i], next_of[i]
        op, b1, b2 = ((e >> s) & 0xFF for s in (cpu.DECODED_OPCODE_SHIFT, cpu.DECODED_B1_SHIFT,
                                                 cpu.DECODED_B2_SHIFT))
        ins = TABLE[op]
        body += [f"L_{pc:04X}:  /* {ins.mnemonic} {','.join(ins.operands)} */",
                 f"    if (cycles + {before_last[i]} >= fast_until || instr + {after[i]} >= max_instr) "
                 f"{{ pc = {pc}; goto stop; }}",
                 f"B_{pc:04X}:",
                 "    {",
                 f"        const int64_t op = {op}, b1 = {b1}, b2 = {b2};",
                 "        (void)op; (void)b1; (void)b2;",
                 f"        pc = {pc + ((e >> cpu.DISPATCH_LENGTH_SHIFT) & 0xFF)};   /* the loop's PC advance (masked below) */"]
        if sets_w:
            body.append("        w = 0;")
        body += lines
        body += ["        pc &= 0xFFFF;", f"        cycles += {n};", "        instr += 1;"]
        if sets_w:
            body.append(f"        if (w != 0) {{ last = {n}; goto stop; }}")
        body.append("    }")
        if sets_pc:
            for t in dict.fromkeys([nxt] + _static_targets(code, pc)):
                if t in inside:
                    body.append(f"    if (pc == {t}) goto L_{t:04X};")
            body.append("    goto dispatch;")
        elif ends_run[i]:
            body.append(f"    goto L_{nxt:04X};" if nxt in inside else "    goto leave;")
        else:
            body.append(f"    goto B_{nxt:04X};")
    switch = [f"        case {pc}: goto L_{pc:04X};" for pc in region]
    return "\n".join([
        f"static __attribute__((noinline)) int64_t region_{k}(machine *m) {{",
        "    const uint8_t *code = m->code, *pins = m->pins;",
        "    uint8_t *restrict iram = m->iram, *restrict sfr = m->sfr, *restrict xram = m->xram;",
        "    int64_t *restrict st = m->st;",
        "    const int64_t xram_len = m->xram_len, fast_until = m->fast_until, max_instr = m->max_instr;",
        "    int64_t pc = m->pc, cycles = m->cycles, instr = m->instr, w = 0, last = 0;",
        "    (void)code; (void)xram; (void)xram_len; (void)pins; (void)st;",
        "dispatch:",
        "    switch (pc) {",
        *switch,
        "        default: goto leave;",
        "    }",
        *body,
        "leave:",
        "    m->pc = pc; m->cycles = cycles; m->instr = instr;",
        "    if (pc < IMAGE_SIZE && REGION_OF[pc] >= 0) return REGIONS[REGION_OF[pc]](m);   /* a tail call */",
        "    return LEAVE;",
        "stop:",
        "    m->pc = pc; m->cycles = cycles; m->instr = instr;",
        f"    return w | (last << {cpu.NATIVE_CYCLES_SHIFT});",
        "}"])


def translate_image(code: np.ndarray, decoded: np.ndarray, image_size: int) -> tuple[str, dict]:
    """The C source of the runner for this image, and what it translated ({"translated": n, "left":
    {reason: n}})."""
    translator = CTranslator()
    scope_names = dict(vars(cpu))
    bodies = handler_bodies()
    handler_c: dict[int, tuple[list[str], bool, bool] | str] = {}
    for h, body in bodies.items():
        why = stays_interpreted(body)
        if why is None:
            local = set(LOOP_LOCALS) | _assigned_names(body) | set(ARRAY_PARAMETERS)
            try:
                lines = translator.block(body, (scope_names, local), 2)
                decls = sorted(_assigned_names(body) - set(LOOP_LOCALS))
                if decls:
                    lines.insert(0, f"        int64_t {', '.join(_c_name(d) for d in decls)};")
                sets_pc = "pc" in _assigned_names(body)
                sets_w = "w" in _assigned_names(body)
                handler_c[h] = (lines, sets_pc, sets_w)
                continue
            except NotTranslatable as exc:
                why = f"not translated: {exc}"
        handler_c[h] = why
    addresses = reachable(code, image_size)
    labels: list[int] = []
    left: dict[str, int] = {}
    for pc in addresses:
        e = int(decoded[pc])
        entry = handler_c.get(e & 0xFF, "no handler")
        if e >> cpu.DECODED_READ_SHIFT:
            entry = "reads a timer SFR or SCON (its side effect first)"
        if isinstance(entry, str):
            left[entry] = left.get(entry, 0) + 1
            continue
        labels.append(pc)
    # Regions of consecutive instructions, one C function each (the compiler's time grows faster than the
    # function's size): a jump inside a region is a goto, one out of it goes back to the runner's loop
    regions = _regions(labels, code)
    region_of = np.full(image_size, -1, dtype=np.int16)
    functions = []
    for k, region in enumerate(regions):
        region_of[region] = k
        functions.append(_region_function(k, region, set(region), handler_c, code, decoded))
    fields = ", ".join(f"F_{name.upper()} = {FIELD_INDEX[name]}" for name in ("pc", "cycles", "instr", "fast_until",
                                                                                "max_instr"))
    source = "\n".join([
        "/* Generated by emulator/native.py from emulator/cpu.py's handler bodies: do not edit. */",
        "#include <stdint.h>",
        "typedef struct { int64_t a, b; } pair;",
        f"enum {{ {fields} }};",
        f"#define LEAVE INT64_C({LEAVE_REGION})",
        "typedef struct { const uint8_t *code; uint8_t *iram, *sfr, *xram; int64_t xram_len; const uint8_t *pins;",
        "                 int64_t *st; int64_t pc, cycles, instr, fast_until, max_instr; } machine;",
        *translator.tables.values(),
        *translator.functions.values(),
        f"#define IMAGE_SIZE {image_size}",
        *[f"static int64_t region_{k}(machine *m);" for k in range(len(regions))],
        f"static int64_t (*const REGIONS[{max(len(regions), 1)}])(machine *) = {{"
        + ", ".join(f"region_{k}" for k in range(len(regions))) + ("" if regions else "0") + "};",
        f"static const int16_t REGION_OF[{max(image_size, 1)}] = {{{', '.join(str(int(v)) for v in region_of)}}};",
        *functions,
        f"int64_t {RUNNER}(int64_t code_, int64_t iram_, int64_t sfr_, int64_t xram_, int64_t xram_len,",
        "                   int64_t pins_, int64_t st_) {",
        "    int64_t *st = (int64_t *)st_;",
        "    machine m = {(const uint8_t *)code_, (uint8_t *)iram_, (uint8_t *)sfr_, (uint8_t *)xram_, xram_len,",
        "                 (const uint8_t *)pins_, st, st[F_PC], st[F_CYCLES], st[F_INSTR], st[F_FAST_UNTIL],",
        "                 st[F_MAX_INSTR]};",
        "    int64_t r = 0;",
        f"    while (m.pc < {image_size} && REGION_OF[m.pc] >= 0) {{",
        "        r = REGIONS[REGION_OF[m.pc]](&m);",
        "        if (r != LEAVE) break;",
        "        r = 0;",
        "    }",
        "    st[F_PC] = m.pc;",
        "    st[F_CYCLES] = m.cycles;",
        "    st[F_INSTR] = m.instr;",
        "    return r;",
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
CFLAGS = ("-O1", "-foptimize-sibling-calls", "-shared", "-fPIC", "-w")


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
                proc = subprocess.run([cc, *CFLAGS, "-o", str(out), str(c_file)], capture_output=True, text=True)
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


def add_engine_option(parser) -> None:
    """The --engine option of the emulator's commands (run, trace, serve)."""
    parser.add_argument("--engine", choices=ENGINES, default=None,
                        help=f"interp: the compiled interpreter; native: the image translated to C "
                             f"(emulator/native.py). Default: ${ENGINE_ENV}, else native where a C compiler is")


def default_engine() -> str:
    """EMULATOR_ENGINE when set, else the fastest engine: native (emulator/core.py's choose_engine falls back
    to the interpreter, saying so, where it cannot be built)."""
    chosen = os.environ.get(ENGINE_ENV)
    if chosen:
        if chosen not in ENGINES:
            raise ValueError(f"{ENGINE_ENV}={chosen!r}: the engine must be one of {', '.join(ENGINES)}")
        return chosen
    return DEFAULT_ENGINE
