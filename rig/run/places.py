"""Where a run writes: checked before the run starts, and never over another run's files.

A run writes its log to ``<out>.partial`` (renamed at the end, rig/run/runner.py) and, on the emulated board, an
EEPROM file. Everything that can be known before the robot is powered is checked, by the one rule of every
command's outputs (rig/files/outputs.py), so a run that cannot save its results fails in a second with one
line instead of after an hour: ``--out`` is not a directory, its directory exists or can be made and takes
a new file, the EEPROM file (``--eeprom`` or the scenario's) is a file the run may replace, neither is one
of the run's inputs nor the other, nor a file of another kind. The ``.partial`` of another run (killed, or still running) is never reused:
a new run takes the next free name and says so.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from rig.files import outputs
from rig.files.outputs import Output, OutputError

PARTIAL_SUFFIX = ".partial"
EEPROM_PARTIAL_SUFFIX = ".eeprom.partial"


# a place the run cannot write: the one rule's error (rig/files/outputs.py), under the name the run uses
PlaceError = OutputError


@dataclass(frozen=True)
class Partials:
    log: Path           # <out>.partial or <out-stem>-N.mcap.partial (created, empty, ours)
    eeprom: Path        # the matching <stem>.eeprom.partial (not created: a missing file is an erased chip)
    displaced: Path | None = None  # another run's .partial found at the first name (left untouched)


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def kept_eeprom(out: Path) -> Path:
    """Where a fresh emulated EEPROM is kept after the run: next to the log (rig/run/runfiles.py)."""
    return out.with_suffix(".eeprom.bin")


def run_outputs(out: Path, emulated: bool, users_eeprom: Path | None, eeprom_option: str = "--eeprom") -> list[Output]:
    """The files one run writes: its log, and on the emulated board its EEPROM file (the user's, used in
    place, or a fresh one kept next to the log)."""
    found = [Output("--out", out, outputs.LOG)]
    if emulated and users_eeprom is not None:
        found.append(Output(eeprom_option, users_eeprom, outputs.EEPROM, in_place=True))
    elif emulated:
        found.append(Output("the kept EEPROM file", kept_eeprom(out), outputs.EEPROM))
    return found


def check_out(out: Path) -> None:
    """--out names a log file we may create (its directory made if missing): the one rule of outputs."""
    outputs.check([Output("--out", out, outputs.LOG)])


def check_eeprom_file(path: Path, option: str = "--eeprom") -> None:
    """The EEPROM backing file the run keeps: a regular, writable file (or a new one) in a writable
    directory (the emulator saves it atomically: temp file + rename, at every power-off and at the end)."""
    outputs.check([Output(option, path, outputs.EEPROM, in_place=True)])


def claim_partials(out: Path, create_log: bool = True) -> Partials:
    """The run's own partial names: <out>.partial, or the first <out-stem>-N.mcap.partial when another run's
    .partial (or EEPROM partial) is in the way. The log partial is created exclusively (O_EXCL), so two
    runs started at once never share one."""
    first = out.with_name(out.name + PARTIAL_SUFFIX)
    n = 1
    while True:
        base = out if n == 1 else out.with_name(f"{out.stem}-{n}{out.suffix}")
        log = base.with_name(base.name + PARTIAL_SUFFIX)
        eeprom = base.with_name(base.stem + EEPROM_PARTIAL_SUFFIX)
        if not eeprom.exists() and not create_log:
            if not log.exists():
                return Partials(log, eeprom, first if n > 1 else None)
        elif not eeprom.exists():
            try:
                os.close(os.open(log, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
            except FileExistsError:
                pass
            except OSError as e:
                raise PlaceError(f"--out {out}: cannot create {log}: {_why(e)}") from None
            else:
                return Partials(log, eeprom, first if n > 1 else None)
        n += 1
