"""Every input read with a bound before it is parsed: scenario, sweep, HEX image, EEPROM image, log,
results.csv (docs/files-and-errors.md).

A file is read at most one byte past its bound (so /dev/zero, a pipe that never ends or a 24 GB file named
by mistake is refused in a moment, naming the bound), a log must be a regular file within its bound (its
reader takes it whole) that starts with the MCAP magic, and an Intel HEX image is checked record by record
for what intelhex accepts silently: an empty file, a file cut short at a line end (no end record) and
records after the end record. intelhex's own errors (a bad checksum, a malformed record) are given the
line and the figures too. Errors are InputError, one line naming the file (and line) and the problem.
"""

from __future__ import annotations

import os
import stat
import urllib.parse
from pathlib import Path

from rig.board.eeprom_layout import EEPROM_SIZE
from rig.board.mcu import CODE_SIZE
from rig.errors import UsageError
from rig.files.outputs import MCAP_MAGIC, Input, article

# the longest sensible image of the flash: every byte in a record of its own (":01AAAA00DDCC\r\n", 15
# characters), twice over for extended-address records and blank lines
HEX_BOUND = 2 * 15 * CODE_SIZE + 64
EEPROM_BOUND = EEPROM_SIZE      # a 24C256 image is exactly this
LOG_BOUND = 4 * 1024 ** 3       # the log reader holds a whole log in memory (a soak run's log is ~100 MB)
RESULTS_BOUND = 64 * 1024 ** 2  # results.csv: ~200 bytes a run, a few hundred thousand runs
HEX_RECORD_TYPES = {0: "data", 1: "end of file", 2: "extended segment address", 3: "start segment address",
                    4: "extended linear address", 5: "start linear address"}
END_RECORD = ":00000001FF"


class InputError(UsageError):
    """An input that cannot be used (one line: the file, the line where known, and the problem)."""

    def __init__(self, path: Path, problem: str, line: int | None = None):
        super().__init__(f"{path}{f':{line}' if line else ''}: {problem}")
        self.path, self.problem, self.line = path, problem, line


def _why(e: OSError) -> str:
    return e.strerror or type(e).__name__


def _a(what: str) -> str:
    """`what` with its indefinite article: "a scenario file", "an EEPROM image"."""
    return f"{'an' if what[:1].lower() in 'aeiou' else 'a'} {what}"


def read_bounded(path: Path, what: str, bound: int) -> bytes:
    """The bytes of path, refused when there are more than bound (read: at most bound + 1 bytes). `what`
    names the kind of file without an article ("scenario file")."""
    try:
        with open(path, "rb") as f:
            if stat.S_ISDIR(os.fstat(f.fileno()).st_mode):
                raise InputError(path, f"is a directory, not {_a(what)}")
            data = f.read(bound + 1)
    except FileNotFoundError:
        raise InputError(path, f"no such {what}") from None
    except IsADirectoryError:
        raise InputError(path, f"is a directory, not {_a(what)}") from None
    except OSError as e:
        raise InputError(path, f"cannot read the {what}: {_why(e)}") from None
    if len(data) > bound:
        raise InputError(path, f"larger than {bound} bytes, the bound of {article(what)}")
    return data


# ---- Intel HEX ------------------------------------------------------------------------------------------

def hex_problem(text: str) -> tuple[int, str] | None:
    """(line, what is wrong) with an Intel HEX text, or None. Line 0: the file as a whole."""
    end_line = None
    seen = 0
    for n, line in enumerate(text.splitlines(), 1):
        rec = line.strip()
        if not rec:
            continue
        if end_line is not None:
            return n, f"a record after the end record of line {end_line}"
        if not rec.startswith(":"):
            return n, f"not an Intel HEX record (a record starts with ':', this line with {rec[:1]!r})"
        if len(rec) % 2 == 0:
            return n, "the record is cut short (an odd number of hex digits after ':')"
        try:
            b = bytes.fromhex(rec[1:])
        except ValueError:
            return n, "not an Intel HEX record (characters other than hex digit pairs after ':')"
        if len(b) < 5 or len(b) != b[0] + 5:
            return n, (f"the record is cut short: it announces {b[0] if b else 0} data bytes and holds "
                       f"{max(0, len(b) - 5)}")
        if sum(b) & 0xFF:
            return n, (f"bad checksum: the record says {b[-1]:#04x}, its bytes need {-sum(b[:-1]) & 0xFF:#04x}")
        if b[3] not in HEX_RECORD_TYPES:
            return n, f"unknown record type {b[3]:#04x}"
        seen += 1
        if b[3] == 1:
            end_line = n
    if seen == 0:
        return 0, f"empty: no Intel HEX records (an image ends with the end record {END_RECORD})"
    if end_line is None:
        return 0, f"no end record ({END_RECORD}): the file is cut short"
    return None


def read_hex(path: Path, what: str = "firmware image") -> bytes:
    """The bytes of an Intel HEX image, bounded and checked record by record (InputError names the line)."""
    raw = read_bounded(path, what, HEX_BOUND)
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as e:
        raise InputError(path, f"not an Intel HEX image: a byte that is not ASCII at offset {e.start}") from None
    problem = hex_problem(text)
    if problem is not None:
        line, why = problem
        raise InputError(path, f"not a usable Intel HEX image: {why}", line or None)
    return raw


# ---- logs, EEPROM images ----------------------------------------------------------------------------------

def check_log(path: Path, option: str = "the log") -> None:
    """A log the reader may take whole: a regular file within LOG_BOUND that starts with the MCAP magic."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise InputError(path, "no such log") from None
    except OSError as e:
        raise InputError(path, f"cannot read the log: {_why(e)}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(path, "is a directory, not a log")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(path, f"not a regular file (a device, pipe or socket): {option} must be an MCAP file")
    if st.st_size > LOG_BOUND:
        raise InputError(path, f"{st.st_size} bytes, larger than {LOG_BOUND} bytes, the bound of a log")
    try:
        with open(path, "rb") as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as e:
        raise InputError(path, f"cannot read the log: {_why(e)}") from None
    if head != MCAP_MAGIC:
        raise InputError(path, f"not an MCAP log ({'empty file' if not head else 'no MCAP magic at its start'})")


def read_eeprom_image(path: Path) -> bytes:
    data = read_bounded(path, "EEPROM image", EEPROM_BOUND)
    if len(data) != EEPROM_SIZE:
        raise InputError(path, f"{len(data)} bytes, a 24C256 image has {EEPROM_SIZE}")
    return data


# ---- the files an emu:// port names ---------------------------------------------------------------------

def emu_files(url: str) -> dict[str, Path]:
    """The files an emu:// URL names ({'image': ..., 'eeprom': ...}, those present); {} for another port."""
    if not url.lower().startswith("emu://"):
        return {}
    query = urllib.parse.parse_qs(urllib.parse.urlsplit(url).query, keep_blank_values=True)
    return {name: Path(query[name][-1]) for name in ("image", "eeprom") if query.get(name, [""])[-1]}


def port_inputs(port: str | None) -> list[Input]:
    """The files a port reads (an emu:// URL's image and EEPROM file): no output may be one of them."""
    return [Input(f"the port's {name}=", p) for name, p in emu_files(port or "").items()]
