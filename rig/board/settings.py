"""The board's settings, checked the same way wherever they come from: a scenario's ``robot:`` section,
a command's flag (``--baud``, ``--seed``) or an ``emu://`` URL's parameter (``clock=``, ``seed=``,
``image=``, ``eeprom=``). Each rule is written once here, as a function that says what is wrong with a
value (None: nothing); the callers only put the place in front (``file:line: robot.baud:``, ``--baud:``,
``emu://...: clock=``).
"""

from __future__ import annotations

import math
import urllib.parse
from pathlib import Path

from rig.board.mcu import CLOCK_HZ
from rig.board.protocol import MAX_GRID_SIDE, SUPPORTED_BAUDS, FixedFormat, seed_problem  # noqa: F401 - seed_problem: one rule, re-exported
from rig.errors import UsageError


class SettingError(UsageError):
    """A setting the board cannot take (one line: where it was given and why)."""


def baud_problem(baud: int) -> str | None:
    if baud not in SUPPORTED_BAUDS:
        return f"{baud} is not a firmware baud rate ({', '.join(map(str, SUPPORTED_BAUDS))})"
    return None


def clock_problem(clock_hz: int) -> str | None:
    if clock_hz != CLOCK_HZ:
        return f"the firmware's baud divisors assume {CLOCK_HZ} Hz, got {clock_hz}"
    return None


def fixed_problem(v: float, fmt: FixedFormat, min_raw: int = 0) -> str | None:
    """A CONFIG field the robot holds in fixed point: the value must be one the format represents (after
    rounding to its nearest step), at least min_raw steps, and not vanish (a non-zero value that becomes 0
    on the robot)."""
    step = fmt.step
    where = f"the robot's {fmt.name} (steps of {step:g})"
    if not math.isfinite(v):
        return f"expected a finite number, got {v}"
    if v < 0 or v >= fmt.max_value + step / 2:
        return f"{v:g} is outside 0..{fmt.max_value:g}, the range of {where}"
    raw = fmt.raw(min(v, fmt.max_value))
    if v == 0 and min_raw:
        return f"0 is outside (0, {fmt.max_value:g}]: the smallest value of {where} it takes is {min_raw * step:g}"
    if raw < min_raw:
        return f"{v:g} becomes {raw * step:g} in {where}: the smallest it takes is {min_raw * step:g}"
    if raw == 0 and v != 0:
        return f"{v:g} becomes 0 in {where}: write 0 or at least {step:g}"
    return None


def grid_problem(width: int, height: int) -> str | None:
    if not (1 <= width <= MAX_GRID_SIDE and 1 <= height <= MAX_GRID_SIDE):
        return f"grid {width}x{height} outside 1..{MAX_GRID_SIDE} per side"
    return None


def _int(text: str) -> int | None:
    try:
        return int(text, 0)
    except ValueError:
        return None


def check_port(url: str, baud: int) -> None:
    """A port and baud rate the rig may open: the baud a firmware rate; for an emu:// URL, the clock and
    seed as a scenario's are checked, the image read with its bound and checked record by record, and
    the EEPROM file one the emulated board can write back (a read-only place is refused here, before the
    board silently drops every write)."""
    problem = baud_problem(baud)
    if problem:
        raise SettingError(f"{url}: baud {problem}")
    if not url.lower().startswith("emu://"):
        return
    from rig.files import outputs
    from rig.files.inputs import emu_files, read_hex

    query = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query, keep_blank_values=True)
    for name, rule in (("clock", clock_problem), ("seed", seed_problem)):
        if name in query:
            value = _int(query[name][-1])
            problem = f"{query[name][-1]!r} is not an integer" if value is None else rule(value)
            if problem:
                raise SettingError(f"{url}: {name}={query[name][-1]}: {problem}")
    files = emu_files(url)
    if "image" in files:
        read_hex(files["image"])
    if "eeprom" in files:
        outputs.check([outputs.Output(f"{url}: eeprom=", Path(files["eeprom"]), outputs.EEPROM, in_place=True)],
                      force_flag=None)
