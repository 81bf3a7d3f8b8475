"""`python -m emulator run|serve` and every Board read an image through emulator/hexfile.py: an empty file, a
file cut short (no end-of-file record), a bad checksum or a file past the bound is refused with what is wrong
(one line, exit 2 from the CLI), never loaded as a shorter image."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from emulator.hexfile import HEX_TEXT_BOUND, HexFileError, load_image

REPO = Path(__file__).resolve().parents[2]
IMAGE = REPO / "firmware" / "robot.ihx"


def _lines() -> list[str]:
    return IMAGE.read_text().splitlines()


def test_the_shipped_image_loads_whole():
    code = load_image(IMAGE)
    assert 4096 < len(code) <= 8192 and code[:3] == bytes.fromhex("020029")  # LJMP 0x0029: the reset vector


@pytest.mark.parametrize("name, text, why", [
    ("empty", "", "empty file"),
    ("blank", "\n\n  \n", "empty file"),
    ("cut", "\n".join(_lines()[: len(_lines()) // 2]) + "\n", "no end-of-file record"),
    ("checksum", "\n".join([_lines()[0][:-2] + ("00" if _lines()[0][-2:] != "00" else "01")] + _lines()[1:]) + "\n",
     "malformed Intel HEX"),
])
def test_a_broken_hex_file_is_refused_with_its_reason(tmp_path, name, text, why):
    p = tmp_path / f"{name}.ihx"
    p.write_text(text)
    with pytest.raises(HexFileError, match=why):
        load_image(p)


def test_a_file_past_the_bound_is_refused_before_it_is_parsed(tmp_path):
    p = tmp_path / "huge.ihx"
    p.write_bytes(b":" + b"0" * HEX_TEXT_BOUND)
    with pytest.raises(HexFileError, match="larger than"):
        load_image(p)


def test_the_cli_says_it_in_one_line_and_exits_2(tmp_path):
    p = tmp_path / "cut.ihx"
    p.write_text("\n".join(_lines()[:10]) + "\n")
    r = subprocess.run([sys.executable, "-m", "emulator", "run", str(p), "--max-instructions", "1000"],
                       capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2
    assert "no end-of-file record" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
