"""Reading results.csv back (`rig bench --resume`, `--report-only`): read with its bound, every row checked
before one is kept (docs/files-and-errors.md).

A file that is not a results table of this rig (another header) is refused on its first line; a row whose
fields do not fit their column (a count that is not a whole number, a seed beyond 16 bits, a method the
rig does not know, a row with fields missing or too many) is refused naming its line. The one exception is
the last row when the file does not end with a newline: the writer appends a row and its newline at once
and flushes (rig/bench/engine.py), so that row is one a killed sweep cut short; it is left out (its run is
made again on --resume) and said so in ``Results.cut``.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from rig.bench.columns import EPISODE_COLUMNS, RESULT_COLUMNS
from rig.board.protocol import METHOD_NAMES, SEED_MAX
from rig.errors import BenchError
from rig.files.inputs import RESULTS_BOUND, InputError, read_bounded


@dataclass(frozen=True)
class Results:
    rows: list[dict[str, str]]
    cut: int | None = None  # the line of a last row cut short by a killed sweep (left out), or None


def _int(lo: int, hi: int | None = None, empty: bool = False) -> Callable[[str], str | None]:
    def check(v: str) -> str | None:
        if v == "" and empty:
            return None
        try:
            n = int(v)
        except ValueError:
            return f"{v!r} is not a whole number"
        if n < lo or (hi is not None and n > hi):
            return f"{n} is outside {lo}..{hi if hi is not None else ''}"
        return None
    return check


def _float(empty: bool = False) -> Callable[[str], str | None]:
    def check(v: str) -> str | None:
        if v == "" and empty:
            return None
        try:
            x = float(v)
        except ValueError:
            return f"{v!r} is not a number"
        if not math.isfinite(x) or x < 0:
            return f"{v} is not a finite number >= 0"
        return None
    return check


def _text(v: str) -> str | None:
    return None if v else "empty"


def _method(v: str) -> str | None:
    return None if v in METHOD_NAMES else f"{v!r} is not one of {', '.join(METHOD_NAMES)}"


def _bool(empty: bool) -> Callable[[str], str | None]:
    def check(v: str) -> str | None:
        return None if v in ("true", "false") or (empty and v == "") else f"{v!r} is not true or false"
    return check


KEY_RULES = {"scenario": _text, "method": _method, "variant": _text, "firmware": _text,
             "seed": _int(0, SEED_MAX)}
# a finished run's measurements (an error row leaves them empty)
MEASURED = {"converged": _bool, "episode": lambda e: _int(0, empty=e), "learning_steps": lambda e: _int(0, empty=e),
            "robot_time_s": lambda e: _float(empty=True), "collisions": lambda e: _int(0, empty=e),
            "eval_path": lambda e: _int(0, empty=True), "shortest": lambda e: _int(0, empty=True),
            "max_step_cycles": lambda e: _int(0, empty=True)}
RESULT_RULES = {**KEY_RULES, **{c: MEASURED[c] for c in MEASURED}, "failed": None, "wall_s": _float(),
                "error": None}
EPISODE_RULES = {**KEY_RULES, "episode": _int(1), "steps": _int(0), "reward_sum": _int(-(1 << 62)),
                 "t_end_s": _float()}
assert tuple(RESULT_RULES) == RESULT_COLUMNS and tuple(EPISODE_RULES) == EPISODE_COLUMNS


def _read(path: Path, columns: tuple[str, ...], rules: dict, what: str, error_rows: bool) -> Results:
    try:
        raw = read_bounded(path, what, RESULTS_BOUND)
        text = raw.decode()
    except InputError as e:
        raise BenchError(str(e)) from None
    except UnicodeDecodeError as e:
        raise BenchError(f"{path}: not a {what}: a byte that is not UTF-8 at offset {e.start}") from None
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader, None)
    except csv.Error as e:
        raise BenchError(f"{path}:1: not a {what} of this rig ({e})") from None
    if header is None or tuple(header) != columns:
        raise BenchError(f"{path}:1: not a {what} of this rig (columns {header})")
    rows: list[dict[str, str]] = []
    cut_last = text and not text.endswith("\n")
    lines = text.count("\n") + (1 if cut_last else 0)
    try:
        for fields in reader:
            line = reader.line_num
            if not fields:
                continue
            if cut_last and line == lines:
                return Results(rows, line)
            if len(fields) != len(columns):
                raise BenchError(f"{path}:{line}: the row has {len(fields)} fields, the header {len(columns)} "
                                 f"(a row cut short, or not this rig's)")
            row = dict(zip(columns, fields, strict=True))
            failed_run = error_rows and row.get("error", "") != ""
            for c, rule in rules.items():
                if rule is None:
                    continue
                check = rule(failed_run) if c in MEASURED and rules is RESULT_RULES else rule
                problem = check(row[c])
                if problem:
                    raise BenchError(f"{path}:{line}: {c}: {problem}")
            rows.append(row)
    except csv.Error as e:
        raise BenchError(f"{path}:{reader.line_num}: not a {what} of this rig ({e})") from None
    return Results(rows)


def read_results(path: Path) -> Results:
    return _read(path, RESULT_COLUMNS, RESULT_RULES, "results table", error_rows=True)


def read_episodes(path: Path) -> Results:
    return _read(path, EPISODE_COLUMNS, EPISODE_RULES, "episodes table", error_rows=False)
