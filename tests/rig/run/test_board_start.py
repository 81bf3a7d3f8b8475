"""Each run starts from the board state its scenario states (robot.start, rig/run/runner.py): `erased` (the
default) erases both policy slots before LOAD on a board whose EEPROM may hold an earlier run's policy, so a
second run on the same EEPROM learns exactly as the first; `keep` loads that policy and converges sooner. On
an EEPROM file kept between runs in process, and on one served board (`python -m emulator serve --pty`)."""

from __future__ import annotations

import dataclasses
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rig.log import channels as M
from rig.log import read_log
from rig.run import RunOptions, run_scenario
from rig.world.scenario import START_KEEP, load_scenario

ROOT = Path(__file__).resolve().parents[3]
IMAGE = ROOT / "firmware" / "robot.ihx"
SCENARIO = ROOT / "scenarios" / "moving-obstacle.yaml"
pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")


def keep(sc):
    return dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, start=START_KEEP))


def rig_lines(log_path: Path) -> list[str]:
    return [m["message"] for m in read_log(log_path).data(M.RIG_LOG.topic)]


def test_a_kept_eeprom_file_starts_erased_unless_the_scenario_keeps_it(tmp_path):
    sc = load_scenario(SCENARIO)
    method = sc.learning.methods[0]
    ee = tmp_path / "board.eeprom.bin"
    first = run_scenario(sc, method, RunOptions(out=tmp_path / "1.mcap", eeprom=ee))
    second = run_scenario(sc, method, RunOptions(out=tmp_path / "2.mcap", eeprom=ee))
    third = run_scenario(keep(sc), method, RunOptions(out=tmp_path / "3.mcap", eeprom=ee))
    assert first.ok and second.ok and third.ok
    assert second.summary["converged_steps"] == first.summary["converged_steps"]
    assert any("fresh policy" in ln for ln in rig_lines(second.log_path))
    assert any("policy slots A and B erased" in ln for ln in rig_lines(second.log_path))
    # keep: the saved policy is loaded, and learning goes on from it
    assert any("policy loaded from slot" in ln for ln in rig_lines(third.log_path))
    assert third.summary["converged_steps"] < first.summary["converged_steps"]


def test_a_fresh_emulated_board_is_not_erased_again(tmp_path):
    """Nothing to erase on a blank EEPROM: the log has no EE_WRITE traffic (the goldens stay as they are)."""
    sc = load_scenario(SCENARIO)
    res = run_scenario(sc, sc.learning.methods[0], RunOptions(out=tmp_path / "f.mcap"))
    assert not any("erased" in ln for ln in rig_lines(res.log_path))


@pytest.mark.slow
def test_a_second_run_on_a_served_board_learns_as_the_first(tmp_path):
    rig = Path(sys.executable).with_name("rig")
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--speed", "max",
                             "--eeprom", str(tmp_path / "served.bin")], stdout=subprocess.PIPE, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 240)
        assert ready, "serve printed nothing"
        pty = proc.stdout.readline().decode().strip()
        steps = []
        for n in (1, 2):
            out = tmp_path / f"served-{n}.mcap"
            r = subprocess.run([str(rig), "run", str(SCENARIO), "--port", pty, "--out", str(out)],
                               capture_output=True, text=True, cwd=ROOT, timeout=600)
            assert r.returncode == 0, r.stderr[-2000:]
            steps.append(read_log(out).data(M.RUN_SUMMARY.topic)[-1]["converged_steps"])
        assert steps[0] == steps[1]
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
