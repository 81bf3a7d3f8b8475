"""The one rule for every output of every command, checked before any work starts.

Every file a command writes (`rig run`'s log, EEPROM file, --rrd and PNGs; `rig view --save` and
--screenshot; `rig plot --out`; `rig eeprom download`; `rig bench --out` and its files; `rig recover --out`;
`rig record-golden`'s golden logs) is named to ``check`` with what kind of file it is, together with the
command's inputs, before the command reads a byte of its input or opens a board. ``check`` refuses, in one
line naming the option, the path and why (OutputError, exit 2):

- a place the command cannot write: a directory where a file goes (or a file where a directory goes), a
  device or other special file, a read-only file, a directory that cannot be made or written in, a name
  the file system refuses (too long, or a character it does not take: tried by creating the name and its
  ``.partial`` sibling, then removing them);
- an output that is one of the command's inputs (the same file by its device and inode, so a symlink or a
  hard link to an input is caught too) or another of its outputs;
- an existing file of another kind than the output's (recognised by content: an MCAP log by its magic, a
  rerun recording by its header, a PNG by its signature, results.csv by its header; an EEPROM image by its
  size or extension; anything else non-empty is "a file of another kind"), unless ``force``.

An output that is also read (the emulated board's EEPROM file, used in place) is named with ``in_place``
(and not among the inputs): it is still never another input nor another output, even with ``force``. Missing directories are made only once every check
passed (and removed again if a later check fails), so a refused command leaves the file system as it was.
"""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from rig.board.eeprom_layout import EEPROM_SIZE
from rig.errors import UsageError

# the kinds of file the rig writes (the words are the messages')
LOG = "MCAP log"
RRD = "rerun recording"
PNG = "PNG image"
EEPROM = "EEPROM image"
RESULTS = "results table"
TABLE = "text file"          # bench's episodes.csv, summary.json, table1.md: the rig's own, replaced freely
DIRECTORY = "directory"
OTHER = "file of another kind"

MCAP_MAGIC = b"\x89MCAP0\r\n"       # the MCAP specification's magic
RRD_MAGIC = b"RRF"                  # rerun's file header: "RRF" + its format version digit ("RRF2")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
EEPROM_SUFFIXES = (".bin", ".eeprom")
SNIFF_BYTES = 512                   # enough for results.csv's header line
PROBE_SUFFIX = ".partial"           # the longest sibling name the writers use (<out>.partial)


class OutputError(UsageError):
    """An output the command must not or cannot write (one line: the option, the path and why)."""


@dataclass(frozen=True)
class Output:
    option: str          # how the user named it: "--out", "--save", "the PNG", ...
    path: Path
    kind: str            # one of the kinds above
    replace: bool = True  # False: an existing file is never replaced (whatever its kind)
    in_place: bool = False  # the file is read and written in place (the EEPROM file of an emulated board)


@dataclass(frozen=True)
class Input:
    option: str
    path: Path


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def article(kind: str) -> str:
    return ("an " if kind[0] in "aeiouAEIOUM" else "a ") + kind  # M: "an MCAP log"


def _results_header() -> bytes:
    from rig.bench.columns import RESULT_COLUMNS  # bench's columns, written once there

    return ",".join(RESULT_COLUMNS).encode()


def kind_of(path: Path) -> str | None:
    """What the existing file at path is (None: nothing there, or an empty file: nothing to lose)."""
    try:
        st = path.stat()
    except OSError:
        return None
    if stat.S_ISDIR(st.st_mode):
        return DIRECTORY
    if not stat.S_ISREG(st.st_mode):
        return "special file (a device, pipe or socket)"
    if st.st_size == 0:
        return None
    try:
        with open(path, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError:
        return OTHER
    if head.startswith(MCAP_MAGIC):
        return LOG
    if head.startswith(RRD_MAGIC) and head[3:4].isdigit():
        return RRD
    if head.startswith(PNG_SIGNATURE):
        return PNG
    if head.split(b"\n", 1)[0].rstrip(b"\r") == _results_header():
        return RESULTS
    if st.st_size == EEPROM_SIZE or path.name.endswith(EEPROM_SUFFIXES):
        return EEPROM
    return OTHER


def _identity(path: Path) -> tuple:
    """The same file, however it is named: device and inode when it exists, else its resolved path."""
    try:
        st = path.stat()
    except OSError:
        return ("path", os.path.realpath(path))
    return ("inode", st.st_dev, st.st_ino)


def _existing_ancestor(path: Path) -> Path:
    p = path.absolute().parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _name_problem(path: Path) -> str | None:
    text = os.fspath(path)
    if "\x00" in text:
        return "the name holds a NUL character"
    where = _existing_ancestor(path)
    try:
        name_max = os.pathconf(where, "PC_NAME_MAX")
        path_max = os.pathconf(where, "PC_PATH_MAX")
    except (OSError, ValueError):
        return None
    for part in path.parts:
        if len(os.fsencode(part)) + len(PROBE_SUFFIX) > name_max:
            return (f"the name {part[:40]!r}... is longer than the file system takes ({name_max} bytes, "
                    f"with {PROBE_SUFFIX!r})")
    if len(os.fsencode(os.path.abspath(text))) + len(PROBE_SUFFIX) >= path_max:
        return f"the path is longer than the file system takes ({path_max} bytes)"
    return None


def _refusal(o: Output, inputs: Sequence[Input], others: Sequence[Output], force: bool,
             force_flag: str | None) -> str | None:
    """Why o cannot be written (the checks that need no change on disk), or None."""
    problem = _name_problem(o.path)
    if problem:
        return problem
    me = _identity(o.path)
    for i in inputs:
        if _identity(i.path) == me:
            return f"is the same file as {i.option} {i.path} (a command never writes over what it reads)"
    for other in others:
        if other is not o and _identity(other.path) == me:
            return f"is also {other.option} {other.path} (two outputs cannot share one file)"
    found = kind_of(o.path)
    if o.kind == DIRECTORY:
        if found not in (None, DIRECTORY) or (o.path.exists() and not o.path.is_dir()):
            return "is a file, not a directory"
        return None
    if found == DIRECTORY:
        return "is a directory" + (f" (give the file's name, e.g. {o.path / ('run' + _suffix(o.kind))})"
                                   if _suffix(o.kind) else "")
    if found is not None and found.startswith("special file"):
        return f"is a {found}, not a file the command may replace"
    if o.path.exists():
        if not o.replace:
            return "exists (this command never replaces a file)"
        if found is not None and found != o.kind and not (o.kind == TABLE and found == OTHER) and not force:
            hint = f"{force_flag} replaces it" if force_flag else "give another name"
            return f"is {article(found)}, not {article(o.kind)} ({hint})"
        if not os.access(o.path, os.W_OK):
            return "the file is read-only"
    return None


def _suffix(kind: str) -> str:
    return {LOG: ".mcap", RRD: ".rrd", PNG: ".png", EEPROM: ".eeprom.bin"}.get(kind, "")


def _make_parent(o: Output, made: list[Path]) -> None:
    directory = o.path if o.kind == DIRECTORY else o.path.parent
    missing = []
    p = directory.absolute()
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        raise OutputError(f"{o.option} {o.path}: cannot create the directory {directory}: {p} is not a directory")
    for d in reversed(missing):
        try:
            d.mkdir()
        except FileExistsError:
            continue
        except OSError as e:
            raise OutputError(f"{o.option} {o.path}: cannot create the directory {directory}: {_why(e)}") from None
        made.append(d)


def _probe(o: Output) -> None:
    """The directory takes a new file (the writers write a temporary file and rename it), and the file
    system takes the output's name and its .partial sibling: tried, not guessed from mode bits."""
    directory = o.path if o.kind == DIRECTORY else (o.path.parent if str(o.path.parent) else Path("."))
    try:
        fd, probe = tempfile.mkstemp(prefix=".qrobot-write-check-", dir=directory)
    except OSError as e:
        raise OutputError(f"{o.option} {o.path}: cannot write in {directory}: {_why(e)}") from None
    os.close(fd)
    os.unlink(probe)
    if o.kind == DIRECTORY:
        return
    for name in (o.path, o.path.with_name(o.path.name + PROBE_SUFFIX)):
        try:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            continue
        except OSError as e:
            raise OutputError(f"{o.option} {o.path}: the file system refuses the name {name.name!r}: "
                              f"{_why(e)}") from None
        os.close(fd)
        os.unlink(name)


def check(outputs: Sequence[Output], inputs: Sequence[Input] = (), force: bool = False,
          force_flag: str | None = "--force") -> None:
    """Refuse (OutputError, one line) the first output that cannot or must not be written; make the
    missing directories once every output passed. force_flag: the command's option that allows replacing a
    file of another kind (None: the command has none)."""
    for o in outputs:
        why = _refusal(o, inputs, outputs, force, force_flag)
        if why:
            raise OutputError(f"{o.option} {o.path}: {why}")
    made: list[Path] = []
    try:
        for o in outputs:
            _make_parent(o, made)
            _probe(o)
    except OutputError:
        for d in reversed(made):
            try:
                d.rmdir()
            except OSError:
                pass
        raise


def write_failure(e: Exception) -> str:
    """One line for a write that failed after the checks (a disk that filled): the file and the reason."""
    if isinstance(e, OSError):
        return f"{e.filename or 'a file'}: write failed: {_why(e)}"
    return str(e)
