"""A channel's JSON schema compiled into one Python expression, built once per schema: the reader's
``--validate`` at a few microseconds a message instead of jsonschema's ~100 (its generic validator walks
the schema for every message).

The compiled check answers "valid" only when jsonschema would: it knows the keywords the rig's schemas use
(``type``, ``properties``, ``required``, ``additionalProperties``, ``items``, ``minItems``, ``maxItems``,
``minimum``, ``maximum``, ``enum``, ``const``, ``oneOf``, ``pattern``, and the annotations), each with
jsonschema's meaning (draft 2020-12: an ``integer`` may be a float with no fraction, ``true`` is not ``1``,
a keyword of one type ignores instances of another). A schema with any other keyword is not compiled (None:
the caller uses jsonschema). A message the check refuses goes to jsonschema, whose first error (best_match)
names the field, so the wording of an error is jsonschema's as before. tests/rig/log/test_rig_log.py checks
the two agree on generated messages of every channel.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from typing import Any

import orjson

ANNOTATIONS = frozenset({"$schema", "$id", "$comment", "title", "description", "default", "examples"})
KNOWN = ANNOTATIONS | {"type", "properties", "required", "additionalProperties", "items", "minItems", "maxItems",
                       "minimum", "maximum", "enum", "const", "oneOf", "pattern"}
# JSON type -> the expression that holds for an instance `x` of it (jsonschema's draft 2020-12 type checker)
_TYPES = {
    "object": "type({x}) is dict",
    "array": "type({x}) is list",
    "string": "type({x}) is str",
    "boolean": "type({x}) is bool",
    "null": "{x} is None",
    "integer": "(type({x}) is int or (type({x}) is float and {x}.is_integer()))",
    "number": "(type({x}) is int or type({x}) is float)",
}
_NUMBER = "(type({x}) is int or type({x}) is float)"


class Unsupported(Exception):
    """The schema uses something the compiler does not know: jsonschema checks that channel."""


def _same(a: Any, b: Any) -> bool:
    """jsonschema's equality of two JSON scalars (``enum``, ``const``): booleans are not numbers."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a == b
    return type(a) is type(b) and a == b


# A list of integers longer than this is checked by _integers (a Q table's 2048), a shorter one item by item
LONG_LIST = 32
_INTEGER_TEXT = b"0123456789-,"


def _integers(items: list, lo: float | None, hi: float | None) -> bool:
    """Every item an integer (not a bool) within [lo, hi] (None: unbounded), at C speed: orjson writes an
    int (to 64 bits) with digits and '-' alone, and a bool, float, None, string, list or object with some
    other character; the bounds are those of the distinct values (a set: no order comparisons per item)."""
    try:
        text = orjson.dumps(items)
    except TypeError:  # an int past 64 bits, or a value orjson does not write: not known valid
        return False
    if text[1:-1].translate(None, _INTEGER_TEXT):
        return False
    values = set(items)
    return not values or ((lo is None or min(values) >= lo) and (hi is None or max(values) <= hi))


class _Compiler:
    def __init__(self) -> None:
        self.constants: dict[str, Any] = {"_same": _same, "math": math, _integers.__name__: _integers}
        self._n = 0

    def name(self, value: Any, prefix: str = "c") -> str:
        self._n += 1
        n = f"_{prefix}{self._n}"
        self.constants[n] = value
        return n

    def var(self) -> str:
        self._n += 1
        return f"v{self._n}"

    def expr(self, s: Any, x: str, exact: bool = False) -> str:
        """An expression true when the instance named `x` is valid against schema `s`. Not exact: it may
        also refuse some valid instances (an integral float where an integer is due, 1.0 for a const 1),
        which jsonschema then judges; exact (inside oneOf, where a refused branch would change the count):
        jsonschema's answer itself."""
        if s is True or s == {}:
            return "True"
        if s is False:
            return "False"
        if not isinstance(s, dict):
            raise Unsupported(f"schema {s!r}")
        unknown = set(s) - KNOWN
        if unknown:
            raise Unsupported(f"keywords {sorted(unknown)}")
        if not exact:
            strict = self.strict_scalar(s, x)
            if strict is not None:
                return strict
        parts: list[str] = []
        if "type" in s:
            types = s["type"] if isinstance(s["type"], list) else [s["type"]]
            if any(t not in _TYPES for t in types):
                raise Unsupported(f"type {s['type']!r}")
            parts.append("(" + " or ".join(_TYPES[t].format(x=x) for t in types) + ")")
        for part in (self._object_part(s, x), self._array_part(s, x)):
            if part is not None:
                parts.append(part)
        num: list[str] = []
        for key, op in (("minimum", ">="), ("maximum", "<=")):
            if key in s:
                bound = s[key]
                if isinstance(bound, bool) or not isinstance(bound, int | float) or not math.isfinite(bound):
                    raise Unsupported(f"{key} {bound!r}")
                num.append(f"{x} {op} {bound!r}")
        if num:
            parts.append(f"(not {_NUMBER.format(x=x)} or ({' and '.join(num)}))")
        if "pattern" in s:
            search = self.name(re.compile(s["pattern"]).search)
            parts.append(f"(type({x}) is not str or {search}({x}) is not None)")
        for key in ("enum", "const"):
            if key in s:
                values = s[key] if key == "enum" else [s[key]]
                if not isinstance(values, list) or any(isinstance(v, dict | list) for v in values):
                    raise Unsupported(f"{key} of objects or arrays")
                if all(type(v) is str for v in values):
                    parts.append(f"({x} in {self.name(frozenset(values))} and type({x}) is str)")
                else:
                    parts.append(f"any(_same({x}, _v) for _v in {self.name(tuple(values))})")
        if "oneOf" in s:
            subs = [self.expr(sub, x, exact=True) for sub in s["oneOf"]]
            parts.append("(" + " + ".join(f"bool({e})" for e in subs) + " == 1)")
        return " and ".join(parts) if parts else "True"


    def _object_part(self, s: dict, x: str) -> str | None:
        """The object keywords (properties, required, additionalProperties) of `s` on `x`, or None."""
        obj: list[str] = []
        props = s.get("properties", {})
        required = frozenset(s.get("required", ()))
        closed = s.get("additionalProperties") is False
        if closed and required == frozenset(props):  # exactly these keys (one comparison of the key view)
            obj.append(f"{x}.keys() == {self.name(required)}")
        elif required:
            obj.append(f"{x}.keys() >= {self.name(required)}")
        for k, sub in props.items():
            e = self.expr(sub, f"{x}[{k!r}]")
            if e != "True":
                obj.append(e if k in required else f"({k!r} not in {x} or {e})")
        if "additionalProperties" in s:
            extra = s["additionalProperties"]
            known = self.name(frozenset(props))
            if extra is False:
                if required != frozenset(props):
                    obj.append(f"{x}.keys() <= {known}")
            else:
                v = self.var()
                e = self.expr(extra, f"{x}[{v}]")
                if e != "True":
                    obj.append(f"all({e} for {v} in {x} if {v} not in {known})")
        if not obj:
            return None
        return (f"({' and '.join(obj)})" if s.get("type") == "object" else
                f"(type({x}) is not dict or ({' and '.join(obj)}))")

    def _array_part(self, s: dict, x: str) -> str | None:
        """The array keywords (minItems, maxItems, items) of `s` on `x`, or None."""
        arr: list[str] = []
        if "minItems" in s:
            arr.append(f"len({x}) >= {int(s['minItems'])}")
        if "maxItems" in s:
            arr.append(f"len({x}) <= {int(s['maxItems'])}")
        if "items" in s:
            if not isinstance(s["items"], dict | bool):
                raise Unsupported("items as an array")
            e = self.items(s["items"], x)
            if e != "True":
                arr.append(e)
        if not arr:
            return None
        return (f"({' and '.join(arr)})" if s.get("type") == "array" else
                f"(type({x}) is not list or ({' and '.join(arr)}))")

    def strict_scalar(self, s: dict, x: str) -> str | None:
        """The short form of a scalar's schema (a type with bounds, or an enum or const of scalars) that
        accepts only the exact Python types: valid instances of it are valid (not every valid one passes)."""
        keys = set(s) - ANNOTATIONS
        if keys <= {"type", "minimum", "maximum"} and s.get("type") in ("integer", "number"):
            bounds = [s[k] for k in ("minimum", "maximum") if k in s]
            if any(isinstance(b, bool) or not isinstance(b, int | float) or not math.isfinite(b) for b in bounds):
                return None
            test = f"type({x}) is int" if s["type"] == "integer" else f"type({x}) in {self.name(frozenset({int, float}))}"
            lo, hi = s.get("minimum"), s.get("maximum")
            rng = (f"{lo!r} <= {x} <= {hi!r}" if lo is not None and hi is not None else
                   f"{x} >= {lo!r}" if lo is not None else f"{x} <= {hi!r}" if hi is not None else "")
            return f"({test} and {rng})" if rng else f"({test})"
        if keys <= {"enum", "const"} and len(keys) == 1:
            values = s["enum"] if "enum" in s else [s["const"]]
            if not isinstance(values, list) or not values or any(isinstance(v, dict | list) for v in values):
                return None
            types = frozenset(type(v) for v in values)
            return f"(type({x}) in {self.name(types)} and {x} in {self.name(frozenset(values))})"
        return None

    def items(self, sub: Any, x: str) -> str:
        """Every item of the list `x` valid against `sub`: the scalar cases in C (the set of the items' types,
        min and max), the rest item by item."""
        if isinstance(sub, dict) and set(sub) <= ANNOTATIONS | {"type", "minimum", "maximum", "enum"} \
                and isinstance(sub.get("type"), str) and sub["type"] in _ITEM_TYPES:
            types, parts = self.name(_ITEM_TYPES[sub["type"]]), []
            parts.append(f"set(map(type, {x})) <= {types}")
            bounds = [(k, sub[k]) for k in ("minimum", "maximum") if k in sub]
            if bounds and sub["type"] not in ("integer", "number"):
                bounds = None
            if "enum" in sub:
                values = sub["enum"]
                if sub["type"] != "string" or not isinstance(values, list) or not all(type(v) is str for v in values):
                    bounds = None
                else:
                    parts.append(f"{self.name(frozenset(values))}.issuperset({x})")
            if bounds is not None and all(isinstance(b, int | float) and not isinstance(b, bool)
                                          and math.isfinite(b) for _, b in bounds):
                parts += [f"{'min' if k == 'minimum' else 'max'}({x}) {'>=' if k == 'minimum' else '<='} {b!r}"
                          for k, b in bounds]
                short = f"(not {x} or ({' and '.join(parts)}))"
                if sub["type"] == "integer" and "enum" not in sub:
                    lo, hi = sub.get("minimum"), sub.get("maximum")
                    return (f"({_integers.__name__}({x}, {lo!r}, {hi!r}) if len({x}) > {LONG_LIST} "
                            f"else {short})")
                return short
        v = self.var()
        e = self.expr(sub, v)
        return "True" if e == "True" else f"all({e} for {v} in {x})"


# The types an item may have, for the checks of a whole list at once: only the exact Python types
# (an integral float, valid as a JSON `integer`, goes to the slow path, which accepts it)
_ITEM_TYPES = {"integer": frozenset({int}), "number": frozenset({int, float}), "string": frozenset({str}),
               "boolean": frozenset({bool}), "null": frozenset({type(None)})}


def compile_schema(schema: dict) -> Callable[[Any], bool] | None:
    """A function telling whether an instance is valid against `schema`, or None when the schema uses a
    keyword the compiler does not know. The function may raise on instances of unexpected shapes (treat that
    as "not known valid")."""
    c = _Compiler()
    try:
        body = c.expr(schema, "x")
    except (Unsupported, re.error):
        return None
    code = f"def check(x):\n    return bool({body})\n"
    namespace = dict(c.constants)
    exec(compile(code, "<compiled JSON schema>", "exec"), namespace)  # noqa: S102 - code built above from the schema
    return namespace["check"]
