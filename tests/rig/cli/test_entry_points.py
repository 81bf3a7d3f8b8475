"""The three ways to start the command, `rig`, `python -m rig` and `python -m rig.cli`, behave alike: bad
input is one line on stderr naming the file and the problem, exit code 2, no traceback (the subcommands'
errors must be caught whichever module runs as ``__main__``)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
RIG_SCRIPT = Path(sys.executable).with_name("rig")
STARTS = {
    "rig": [str(RIG_SCRIPT)],
    "python -m rig": [sys.executable, "-m", "rig"],
    "python -m rig.cli": [sys.executable, "-m", "rig.cli"],
}


def run(start: str, *argv: str) -> subprocess.CompletedProcess:
    if start == "rig" and not RIG_SCRIPT.exists():
        assert shutil.which("rig"), "the rig console script is not installed (pip install -e .)"
    return subprocess.run([*STARTS[start], *argv], capture_output=True, text=True, cwd=ROOT, timeout=120,
                          env={**os.environ, "EMULATOR_AOT": os.environ.get("EMULATOR_AOT", "0")})


@pytest.mark.parametrize("start", list(STARTS))
def test_check_of_a_missing_log_is_one_line_and_exit_2(start, tmp_path):
    missing = tmp_path / "missing.mcap"
    r = run(start, "check", str(missing))
    assert r.returncode == 2, r.stderr
    assert r.stderr == f"rig check: {missing}: no such log\n"
    assert r.stdout == ""


@pytest.mark.parametrize("start", list(STARTS))
def test_a_missing_scenario_is_one_line_and_exit_2(start, tmp_path):
    r = run(start, "run", str(tmp_path / "none.yaml"))
    assert r.returncode == 2
    assert len(r.stderr.splitlines()) == 1 and "no such scenario file" in r.stderr
    assert "Traceback" not in r.stderr


def test_every_start_lists_the_same_subcommands():
    helps = {start: run(start, "--help") for start in STARTS}
    assert all(r.returncode == 0 for r in helps.values()), {k: r.stderr for k, r in helps.items()}
    texts = {r.stdout for r in helps.values()}  # the parser names itself "rig" however it was started
    first = helps["rig"].stdout
    for name in ("run", "eeprom", "view", "check", "record-golden", "plot", "recover", "send", "bench"):
        assert name in first
    assert len(texts) == 1, texts
