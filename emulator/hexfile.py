"""Loading Intel HEX code images with `intelhex`, with size checks and one-line error messages."""

from __future__ import annotations

import os

import intelhex

from emulator.core import CODE_SIZE

ERASED_FLASH = 0xFF   # value of code bytes the image does not define


class HexFileError(ValueError):
    """A code image that cannot be used; the message names the file and the reason."""


def load_image(path: str | os.PathLike, max_size: int = CODE_SIZE) -> bytes:
    """Read an Intel HEX file and return the code bytes from address 0 to its highest address.

    Raises HexFileError for a missing/unreadable file, a malformed record (bad checksum, bad length,
    unknown type, ...) or an image that does not fit `max_size` bytes of code memory.
    """
    path = os.fspath(path)
    ih = intelhex.IntelHex()
    try:
        ih.loadhex(path)
    except FileNotFoundError:
        raise HexFileError(f"{path}: no such file") from None
    except OSError as exc:
        raise HexFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except intelhex.IntelHexError as exc:
        raise HexFileError(f"{path}: malformed Intel HEX: {exc}") from None
    except UnicodeDecodeError:
        raise HexFileError(f"{path}: malformed Intel HEX: not a text file") from None
    if len(ih) == 0:
        return b""
    top = ih.maxaddr()
    if top >= max_size:
        raise HexFileError(f"{path}: image reaches address {top:#06x}; the AT89C52 has only "
                           f"{max_size} bytes ({max_size // 1024} KB) of code memory")
    ih.padding = ERASED_FLASH
    return bytes(ih.tobinarray(start=0, end=top))
