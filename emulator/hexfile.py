"""Loading Intel HEX code images with `intelhex`, with size checks and one-line error messages."""

from __future__ import annotations

import functools
import io
import os

import intelhex

from emulator.core import CODE_SIZE

ERASED_FLASH = 0xFF   # value of code bytes the image does not define
# The longest HEX text an image of the 64 KB code space can take (16 data bytes a record: 44 characters and a
# CR LF), with room for extended-address records and comments: a file past it is refused before it is parsed
# (`/dev/zero` or a log given as the image would otherwise be read without end).
HEX_TEXT_BOUND = 4 * 1024 * 1024
END_OF_FILE_RECORD = 1


class HexFileError(ValueError):
    """A code image that cannot be used; the message names the file and the reason."""


def load_image(path: str | os.PathLike, max_size: int = CODE_SIZE) -> bytes:
    """Read an Intel HEX file and return the code bytes from address 0 to its highest address.

    Raises HexFileError for a missing/unreadable file, a malformed record (bad checksum, bad length,
    unknown type, ...) or an image that does not fit `max_size` bytes of code memory.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read(HEX_TEXT_BOUND + 1)
    except FileNotFoundError:
        raise HexFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise HexFileError(f"{path}: is a directory, not an Intel HEX file") from None
    except OSError as exc:
        raise HexFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > HEX_TEXT_BOUND:
        raise HexFileError(f"{path}: larger than {HEX_TEXT_BOUND} bytes, the bound of an Intel HEX image of "
                           "the 64 KB code space")
    image = _decode(raw, max_size)
    if isinstance(image, str):
        raise HexFileError(f"{path}: {image}")
    return image


@functools.lru_cache(maxsize=8)
def _decode(raw: bytes, max_size: int) -> bytes | str:
    """The code bytes of a HEX text, or why it cannot be used (without the file's name). Cached by content:
    a sweep's runs load the same image into a fresh board each, and parsing it costs ~15 ms a time."""
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        return "malformed Intel HEX: not a text file"
    records = [line.strip() for line in text.splitlines() if line.strip()]
    if not records:
        return "empty file: no Intel HEX record"
    ih = intelhex.IntelHex()
    try:
        ih.loadhex(io.StringIO(text))
    except intelhex.IntelHexError as exc:
        return f"malformed Intel HEX: {exc}"
    # intelhex stops at the end-of-file record and accepts a file without one: a file cut short would load
    # as a shorter image (and the board would then fail in a way that names the link, not the file)
    if not any(r.startswith(":") and len(r) >= 11 and r[7:9] == f"{END_OF_FILE_RECORD:02X}" for r in records):
        return "malformed Intel HEX: no end-of-file record (the file is cut short)"
    if len(ih) == 0:
        return b""
    top = ih.maxaddr()
    if top >= max_size:
        return (f"image reaches address {top:#06x}; the AT89C52 has only "
                f"{max_size} bytes ({max_size // 1024} KB) of code memory")
    ih.padding = ERASED_FLASH
    return bytes(ih.tobinarray(start=0, end=top))
