"""firmware/tools/asm_contract.py: the assembly's contract with SDCC holds in the firmware, and each kind of
breach of it (docs/firmware.md, "The assembly's contract with SDCC") is reported on a copy of the sources
with that one breach planted."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware"
TOOL = FIRMWARE / "tools" / "asm_contract.py"


def run(firmware: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), str(firmware)], capture_output=True, text=True)


def test_the_firmware_keeps_the_contract():
    r = run(FIRMWARE)
    assert (r.returncode, r.stdout) == (0, ""), r.stdout + r.stderr


def planted(tmp_path: Path, file: str, old: str, new: str) -> Path:
    copy = tmp_path / "firmware"
    shutil.copytree(FIRMWARE / "src", copy / "src")
    shutil.copytree(FIRMWARE / "include", copy / "include")
    path = copy / file
    text = path.read_text()
    assert text.count(old) == 1, f"{old!r} is not once in {file}: the planted breach would not be there"
    path.write_text(text.replace(old, new))
    return copy


BREACHES = {
    # an assembly body calling out without nooverlay on its parameters
    "no nooverlay": ("src/qlearn.c", "#pragma nooverlay\nvoid qlearn_update(", "void qlearn_update(",
                     "qlearn_update: its assembly calls qlearn_argmax: its parameters need #pragma nooverlay"),
    # nooverlay left on for the functions that follow
    "no restore": ("src/explore.c", "}\n#pragma restore\n#else\nuint8_t explore_boltzmann", "}\n#else\nuint8_t explore_boltzmann",
                   "explore_boltzmann: #pragma nooverlay without #pragma save before and #pragma restore after"),
    # a callee of the assembly without a stated register contract
    "callee not callee_saves": ("include/explore.h", "#pragma callee_saves prng_next\n", "",
                                "explore_boltzmann: its assembly calls prng_next, which no #pragma callee_saves names"),
    # a callee_saves naked helper that writes an R register it does not save
    "unsaved register": ("src/qlearn.c", "        push 0x05\n        push 0x06\n        push 0x07\n        mov  a, dpl              ; DPTR = &Q[cell][0]",
                         "        push 0x06\n        push 0x07\n        mov  a, dpl              ; DPTR = &Q[cell][0]",
                         "qlearn_argmax: callee_saves, but its assembly writes R5 without saving it"),
    # a naked helper called from C in its own module with no stated contract
    "naked called from C": ("src/eeprom.c", "#pragma callee_saves i2c_start,i2c_stop,i2c_write,i2c_read\n", "",
                            "i2c_start is __naked and called from C in its module"),
    # SDCC 4.2 reads a space after a comma into the next name
    "spaces in the list": ("include/fixmath.h", "#pragma callee_saves mul_u16_u8_shr8,mul_u16_u16_hi",
                           "#pragma callee_saves mul_u16_u8_shr8, mul_u16_u16_hi", "without spaces"),
}


@pytest.mark.parametrize("name", list(BREACHES))
def test_a_planted_breach_is_reported(tmp_path, name):
    file, old, new, expected = BREACHES[name]
    r = run(planted(tmp_path, file, old, new))
    assert r.returncode == 1 and expected in r.stdout, r.stdout + r.stderr


def test_a_missing_directory_is_one_line_and_exit_2(tmp_path):
    r = run(tmp_path / "nothing")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "asm_contract:" in r.stderr, r.stderr
