"""`python -m emulator serve IMAGE --pty --speed X|max` (emulator/serve.py): 1 (real time) stays the default, a
bad speed is one line and exit 2, at max a whole scenario runs over the pty in less host time than its
serial bytes alone would take on a line paced to real time, and the board says the same bytes run after run
(its time stands still while the host thinks)."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from emulator import serve

ROOT = Path(__file__).resolve().parents[2]
IMAGE = ROOT / "firmware" / "robot.ihx"
SCENARIO = ROOT / "scenarios" / "moving-obstacle.yaml"
RIG = Path(sys.executable).with_name("rig")


def test_speed_values():
    import argparse
    import math
    assert serve.speed("max") == math.inf and serve.speed("2.5") == 2.5
    for bad in ("0", "-1", "fast", "inf", "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            serve.speed(bad)
    p = argparse.ArgumentParser()
    serve.add_arguments(p)
    assert p.parse_args([str(IMAGE), "--pty"]).speed == 1.0   # real time unless told otherwise


@pytest.mark.parametrize("bad", ["0", "fast"])
def test_a_bad_speed_is_one_line_exit_2(bad):
    r = subprocess.run([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--speed", bad],
                       capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "--speed" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
@pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
def test_a_scenario_over_the_pty_at_max_speed(tmp_path):
    from rig.log import channels as M
    from rig.log import read_log
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--speed", "max"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 240)
        assert ready, "serve printed nothing"
        pty = proc.stdout.readline().decode().strip()
        r = subprocess.run([str(RIG), "run", str(SCENARIO), "--port", pty, "--out", str(tmp_path / "pty.mcap"),
                            "--json"], capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        doc = json.loads(r.stdout)
        assert doc["ok"] and doc["runs"][0]["summary"]["steps"] > 0
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
    # How fast it ran is a benchmark's figure, not an assertion (bench/pty_speed.py: the host's wall clock
    # under load is no verdict); here: the run over the pty is whole, every step judged and logged.
    log = read_log(tmp_path / "pty.mcap")
    steps = doc["runs"][0]["summary"]["steps"]
    assert log.data(M.RUN_SUMMARY.topic)[-1]["steps"] == steps
    assert len(log.data(M.ACTION.topic)) >= steps   # a robot action for every learning step (and evaluation's)


def serve_max_run(tmp_path: Path, name: str) -> Path:
    """One run of SCENARIO on a fresh board served at --speed max; the run's log."""
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--speed", "max"],
                            stdout=subprocess.PIPE, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 240)
        assert ready, "serve printed nothing"
        pty = proc.stdout.readline().decode().strip()
        out = tmp_path / f"{name}.mcap"
        r = subprocess.run([str(RIG), "run", str(SCENARIO), "--port", pty, "--out", str(out)],
                           capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]
        return out
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.mark.slow
@pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
def test_at_max_speed_the_board_says_the_same_bytes_run_after_run(tmp_path):
    """The host's think time differs from run to run; at max the board's time stands still from its answer
    to the host's next bytes, so every byte it sends, its own count of each step's machine cycles among them
    (SENSOR's ACK), is the same in two runs (before, the cycle counts differed with the host's timing)."""
    from rig.log import channels as M
    from rig.log import read_log
    logs = [read_log(serve_max_run(tmp_path, name)) for name in ("first", "second")]
    said = [[m["hex"] for m in log.data(M.SERIAL_RX.topic)] for log in logs]
    asked = [[m["hex"] for m in log.data(M.SERIAL_TX.topic)] for log in logs]
    cycles = [[m["step_cycles"] for m in log.data(M.ACTION.topic)] for log in logs]
    assert said[0] and said[0] == said[1] and asked[0] == asked[1]
    assert len(set(cycles[0])) > 1 and cycles[0] == cycles[1]   # counts that vary from step to step, alike


@pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
def test_at_max_speed_bytes_the_board_does_not_answer_do_not_stall_it(tmp_path):
    """A stray byte outside any frame gets no answer; the served board still answers the next command (it
    waits for the host again after MAX_SILENCE_S of emulated silence, and wakes for the host's bytes)."""
    import serial

    from rig.board import protocol as P
    from rig.board.link import RobotLink
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--speed", "max"],
                            stdout=subprocess.PIPE, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 240)
        assert ready, "serve printed nothing"
        port = serial.Serial(proc.stdout.readline().decode().strip(), 57600, timeout=5)
        link = RobotLink(port)
        assert link.wait_boot(5.0).type == P.T_BOOT
        port.write(b"\x00")                 # not a start byte: the firmware skips it, silently
        port.timeout = 0.5
        assert port.read(1) == b""
        assert link.hello().version_major == P.FIRMWARE_VERSION_MAJOR
        port.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
