"""Building the board_* test programs of tests/c_programs/ with SDCC (tests that use it are marked sdcc)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from rig.board.mcu import CODE_SIZE

C_PROGRAMS = Path(__file__).resolve().parents[1] / "c_programs"
SDCC = shutil.which("sdcc")

needs_sdcc = pytest.mark.skipif(SDCC is None, reason="SDCC (Debian package sdcc) is not installed")


def build(name: str, out_dir: Path, defines: tuple[str, ...] = ()) -> Path:
    """Compile tests/c_programs/<name>.c into out_dir; returns the .ihx path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    cmd = [SDCC, "-mmcs51", "--code-size", str(CODE_SIZE), *[f"-D{d}" for d in defines],
           f"-I{C_PROGRAMS}", "-o", f"{out_dir}/", str(C_PROGRAMS / f"{name}.c")]
    result = subprocess.run(cmd, capture_output=True, text=True)
    if result.returncode != 0:
        raise RuntimeError(f"sdcc failed on {name}.c:\n{result.stderr}")
    return out_dir / f"{name}.ihx"
