"""What `rig` gives a CI job (rig/cli/output.py): plain progress lines when stdout is not a terminal, `--json`
summaries of `rig run` and `rig check`, a closed pipe that is not a failure, `rig --version`, `python -m rig`."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from rig.cli import main as rig_main
from rig.cli.output import PlainProgress
from rig.run.runner import READING_EEPROM

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = ROOT / "scenarios" / "moving-obstacle.yaml"
RIG = Path(sys.executable).with_name("rig")
needs_image = pytest.mark.skipif(not (ROOT / "firmware" / "robot.ihx").exists(), reason="firmware/robot.ihx missing")


@pytest.mark.parametrize("argv", [[str(RIG), "--version"], [sys.executable, "-m", "rig", "--version"]])
def test_version_and_python_m_rig(argv):
    from importlib.metadata import version
    p = subprocess.run(argv, capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"rig {version('qrobot-rig')}"


def test_plain_progress_prints_at_most_every_interval_and_a_phase_at_once(capsys):
    now = [0.0]
    pp = PlainProgress("s [improved]", clock=lambda: now[0], interval_s=5.0)
    pp.episode, pp.total, pp.steps, pp.robot_time_s, pp.phase = 3, 300, 120, 12.25, "learning"
    for t in (1.0, 4.9):
        now[0] = t
        pp.tick()
    assert capsys.readouterr().out == ""
    now[0] = 5.0
    pp.tick()
    pp.tick()
    assert capsys.readouterr().out == "s [improved]: learning, episode 3/300, 120 steps, robot time 12.2 s\n"
    now[0] = 6.0
    pp.said(READING_EEPROM)
    assert capsys.readouterr().out == f"s [improved]: {READING_EEPROM}, episode 3/300, 120 steps, robot time 12.2 s\n"


@needs_image
def test_run_json_and_check_json_are_machine_readable(tmp_path, capsys):
    out = tmp_path / "run.mcap"
    assert rig_main(["run", str(SCENARIO), "--out", str(out), "--json"]) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)   # stdout holds the document alone
    assert doc["command"] == "run" and doc["ok"] is True and doc["scenario"] == "moving-obstacle"
    (run,) = doc["runs"]
    assert run["log"] == str(out) and run["failed"] == []
    assert {e["name"] for e in run["expectations"]} >= {"protocol", "converged_within", "step_cycles_max"}
    assert run["summary"]["steps"] > 0
    # not a terminal: the progress went to stderr as plain lines, the EEPROM read-back said when it started
    assert f"moving-obstacle [improved]: {READING_EEPROM}" in captured.err
    assert rig_main(["check", str(out), "--json", "--no-validate"]) == 0
    chk = json.loads(capsys.readouterr().out)
    assert chk["command"] == "check" and chk["ok"] is True and chk["divergence"] is None
    assert [e["name"] for e in chk["expectations"]] == [e["name"] for e in run["expectations"]]


@needs_image
def test_a_closed_pipe_is_not_a_failure(tmp_path):
    """`rig run S | head -1`: the reader goes away after the first line; the run goes on and exits 0."""
    p = subprocess.Popen([str(RIG), "run", str(SCENARIO), "--out", str(tmp_path / "run.mcap")], cwd=ROOT,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    first = p.stdout.readline()
    p.stdout.close()
    err = p.stderr.read().decode()
    assert p.wait(600) == 0, err
    assert first.startswith(b"moving-obstacle [improved]: ")   # a plain progress line: stdout is a pipe
    assert "Traceback" not in err and "BrokenPipe" not in err
    assert (tmp_path / "run.mcap").exists()
