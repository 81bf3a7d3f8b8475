"""Where a run writes: checked before the run starts, and never over another run's files.

A run writes its log to ``<out>.partial`` (renamed at the end, rig/run/runner.py) and, on the emulated board, an
EEPROM file. Everything that can be known before the robot is powered is checked here, so a run that cannot
save its results fails in a second with one line instead of after an hour: ``--out`` is not a directory,
its directory exists or can be made and takes a new file, the EEPROM file (``--eeprom`` or the scenario's)
is a file the run may replace. The ``.partial`` of another run (killed, or still running) is never reused:
a new run takes the next free name and says so.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from rig.errors import UsageError

PARTIAL_SUFFIX = ".partial"
EEPROM_PARTIAL_SUFFIX = ".eeprom.partial"


class PlaceError(UsageError):
    """A place the run cannot write (one line naming it and why)."""


@dataclass(frozen=True)
class Partials:
    log: Path           # <out>.partial or <out-stem>-N.mcap.partial (created, empty, ours)
    eeprom: Path        # the matching <stem>.eeprom.partial (not created: a missing file is an erased chip)
    displaced: Path | None = None  # another run's .partial found at the first name (left untouched)


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def check_out(out: Path) -> None:
    """--out names a file we may create (its directory made if missing)."""
    if out.is_dir():
        raise PlaceError(f"--out {out}: is a directory (give the log file's name, e.g. {out / 'run.mcap'})")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise PlaceError(f"--out {out}: cannot create the directory {out.parent}: {_why(e)}") from None
    if not out.parent.is_dir():
        raise PlaceError(f"--out {out}: {out.parent} is not a directory")
    check_directory_writable(out.parent, f"--out {out}")


def check_directory_writable(directory: Path, what: str) -> None:
    """A file can be created (and replaced by rename) in directory: tried, not guessed from mode bits."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".qrobot-write-check-", dir=directory)
    except OSError as e:
        raise PlaceError(f"{what}: cannot write in {directory}: {_why(e)}") from None
    os.close(fd)
    os.unlink(probe)


def check_eeprom_file(path: Path, option: str = "--eeprom") -> None:
    """The EEPROM backing file the run keeps: a regular, writable file (or a new one) in a writable
    directory (the emulator saves it atomically: temp file + rename, at every power-off and at the end)."""
    if path.is_dir():
        raise PlaceError(f"{option} {path}: is a directory")
    if path.exists():
        if not path.is_file():
            raise PlaceError(f"{option} {path}: not a regular file")
        if not os.access(path, os.R_OK | os.W_OK):
            raise PlaceError(f"{option} {path}: the file is read-only (the run writes the robot's EEPROM to it)")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise PlaceError(f"{option} {path}: the directory {parent} does not exist")
    check_directory_writable(parent, f"{option} {path}")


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
