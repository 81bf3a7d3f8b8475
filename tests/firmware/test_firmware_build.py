"""The committed image is what its sources build to: SDCC 4.2 rebuilds firmware/robot.ihx in a temporary
directory byte for byte, within the code and internal-RAM budgets."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SDCC = shutil.which("sdcc")

pytestmark = [pytest.mark.sdcc, pytest.mark.skipif(SDCC is None, reason="SDCC not installed")]


def test_sdcc_version_is_4_2():
    out = subprocess.run([SDCC, "--version"], capture_output=True, text=True).stdout
    assert re.search(r"\b4\.2\.\d", out), f"the image is built with SDCC 4.2, found: {out.splitlines()[0]}"


def test_rebuild_is_byte_identical_and_in_budget(tmp_path):
    build = tmp_path / "build"
    r = subprocess.run(["make", "-C", str(ROOT / "firmware"), f"BUILD={build}"], capture_output=True, text=True)
    assert r.returncode == 0, f"firmware build failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"
    built = (build / "robot.ihx").read_bytes()
    committed = (ROOT / "firmware" / "robot.ihx").read_bytes()
    assert built == committed, "firmware/robot.ihx differs from its sources: run `make -C firmware release`"
    m = re.search(r"code:\s+(\d+) bytes of 8192", r.stdout)
    assert m and int(m.group(1)) <= 8192, r.stdout
    s = re.search(r"stack:\s+starts at 0x([0-9A-F]+), (\d+) bytes of head-room", r.stdout)
    assert s and int(s.group(2)) >= 16, r.stdout
