"""The firmware's pure-logic C modules built with gcc into the host harness (tests/host/harness.c): one build
rule for every test that drives them on the host."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HOST_SOURCES = ["tests/host/harness.c"] + [f"firmware/src/{m}.c" for m in ("agent", "qlearn", "explore", "fixmath",
                                                                            "proto")]


def build_harness(directory: Path) -> Path:
    """The harness executable built in directory with warnings as errors (skips where gcc is missing)."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not installed")
    exe = directory / "harness"
    cmd = [gcc, "-std=c11", "-O1", "-Wall", "-Wextra", "-Werror", "-I", str(ROOT / "firmware" / "include"),
           "-o", str(exe)] + [str(ROOT / s) for s in HOST_SOURCES]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, f"host build failed:\n{r.stderr}"
    return exe
