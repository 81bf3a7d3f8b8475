"""End to end: the rig drives the real firmware image on the emulated board (emu://), and through a
pseudo-terminal (`python -m emulator serve --pty`). Needs firmware/robot.ihx."""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig import log as L
from rig.board.eeprom_layout import EEPROM_SIZE
from rig.cli import main
from rig.log import channels as M
from tests.support.scenarios import IMAGE, ROOT, write_scenario

pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")



def scenario(tmp_path: Path, episodes=6, capacity=5000, cycles="[]", stop="false", expect=None, name="s.yaml"):
    """The e2e scenario: the small world, a battery, the EEPROM statistics and the motors checked."""
    return write_scenario(tmp_path, name, "e2e-small",
                          run={"episodes": episodes, "step_limit": 40, "evaluate_every": 2, "stop_on_convergence": stop,
                               "battery": {"capacity": capacity, "cycle_at_episodes": cycles}},
                          expect={"eeprom_stats_match": True, "no_motor_faults": True, **(expect or {})})


def run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out + cap.err


def test_small_run_passes_and_logs_every_channel(tmp_path, capsys):
    out = tmp_path / "small.mcap"
    code, text = run(["run", str(scenario(tmp_path)), "--out", str(out)], capsys)
    assert code == 0, text
    log = L.read_log(out, validate=True)
    assert not log.truncated
    topics = {m.topic for m in log.messages}
    # every channel of the registry carries at least one message in a run like this one, and nothing else
    assert topics == {c.topic for c in M.CHANNELS}, topics ^ {c.topic for c in M.CHANNELS}
    summary = log.data(M.RUN_SUMMARY.topic)[-1]
    assert summary["ok"] and summary["episodes"] == 6
    assert all(m["ok"] for m in log.data(M.MOTORS.topic))
    assert len(log.data(M.EPISODE_SUMMARY.topic)) == 6 and len(log.data(M.Q_TABLE.topic)) == 6
    assert len(log.data(M.EVALUATION.topic)) == 3
    stats = log.data(M.EEPROM_STATS.topic)[-1]
    assert stats["match"] and stats["robot"]["episodes"] == stats["world"]["episodes"]
    assert len(log.attachment("eeprom-end.bin").data) == EEPROM_SIZE
    assert log.metadata["scenario"]["text"] == (tmp_path / "s.yaml").read_text()
    assert log.metadata["run"]["board"] == "emulated"
    assert (tmp_path / "small.eeprom.bin").stat().st_size == EEPROM_SIZE
    times = [m.log_time for m in log.messages]
    assert times == sorted(times) and times[-1] > 0
    # The summary names the log and the figures.
    assert f"log: {out}" in text and "episodes" in text
    # The EEPROM file decodes: a valid slot with the grid's size.
    assert main(["eeprom", "show", str(tmp_path / "small.eeprom.bin")]) == 0
    shown = capsys.readouterr().out
    assert re.search(r"slot [AB]: valid, generation \d+ \(newest", shown), shown


def test_two_runs_give_identical_logs(tmp_path, capsys):
    sc = scenario(tmp_path, episodes=4)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    assert run(["run", str(sc), "--out", str(a)], capsys)[0] == 0
    assert run(["run", str(sc), "--out", str(b)], capsys)[0] == 0
    assert a.read_bytes() == b.read_bytes()
    c = tmp_path / "c.mcap"
    assert run(["run", str(sc), "--out", str(c), "--seed", "9"], capsys)[0] == 0
    assert c.read_bytes() != a.read_bytes()


def test_battery_cycles_keep_the_policy(tmp_path, capsys):
    # the smallest battery, and a seed whose early episodes run it down before the robot learns the way to
    # the charging goal (a robot that learns fast never runs out on this small map)
    sc = scenario(tmp_path, episodes=12, capacity=20, cycles="[3, 6, 9]",
                  expect={"policy_preserved": True, "power_cycles_min": 3})
    out = tmp_path / "bat.mcap"
    code, text = run(["run", str(sc), "--out", str(out), "--seed", "8"], capsys)
    assert code == 0, text
    log = L.read_log(out, validate=True)
    checks = [m for m in log.data(M.POWER.topic) if m["event"] == "policy_check"]
    assert len(checks) >= 3 and all(c["policy_identical"] for c in checks)
    boots = [m for m in log.data(M.POWER.topic) if m["event"] == "boot"]
    assert all(b["reset_cause"] == 1 for b in boots)
    assert {m["when"] for m in log.data(M.EEPROM_STATS.topic)} == {"power_off", "end"}
    assert all(m["match"] for m in log.data(M.EEPROM_STATS.topic))
    assert sum(a.name.startswith("eeprom-power-off-") for a in log.attachments) == len(checks)
    # Learning went on from the saved policy: after each power-on LOAD found a valid slot.
    loads = [m for m in log.data(M.POWER.topic) if m["event"] == "load" and m["reason"] != "start"]
    assert loads and all(m["slot"] in (0, 1) for m in loads)
    # The small battery ran out in the middle of an episode at least once (a power cut the robot never saw
    # coming), and the statistics still matched.
    assert any(s["ended_by"] == "power" for s in log.data(M.EPISODE_SUMMARY.topic))
    assert any(m["reason"] == "battery" for m in log.data(M.POWER.topic))


def test_failed_expectation_exits_1_and_keeps_the_old_log(tmp_path, capsys):
    out = tmp_path / "keep.mcap"
    earlier = b"\x89MCAP0\r\nan earlier log"  # an MCAP log's start: the output rule lets a run replace only a log
    out.write_bytes(earlier)
    sc = scenario(tmp_path, episodes=2, expect={"power_cycles_min": 5})
    code, text = run(["run", str(sc), "--out", str(out)], capsys)
    assert code == 1 and "power_cycles_min" in text, text
    assert out.read_bytes() == earlier
    failed = tmp_path / "keep.failed.mcap"
    assert L.read_log(failed).data(M.RUN_SUMMARY.topic)[-1]["failed"] == ["power_cycles_min"]


def test_eeprom_download_and_upload_over_the_link(tmp_path, capsys):
    sc = scenario(tmp_path, episodes=2)
    out = tmp_path / "e.mcap"
    assert run(["run", str(sc), "--out", str(out)], capsys)[0] == 0
    ee = tmp_path / "e.eeprom.bin"
    url = f"emu://?image={IMAGE}&eeprom={ee}"
    dl = tmp_path / "dl.bin"
    assert main(["eeprom", "download", str(dl), "--port", url]) == 0
    assert dl.read_bytes() == ee.read_bytes()
    # Upload into a fresh (erased) chip, then download again: same bytes.
    fresh = tmp_path / "fresh.bin"
    url2 = f"emu://?image={IMAGE}&eeprom={fresh}"
    assert main(["eeprom", "upload", str(dl), "--port", url2]) == 0
    dl2 = tmp_path / "dl2.bin"
    assert main(["eeprom", "download", str(dl2), "--port", url2]) == 0
    assert dl2.read_bytes()[0x40:] == dl.read_bytes()[0x40:]
    capsys.readouterr()


KILL_SCENARIO_EPISODES = 400


@pytest.mark.slow
def test_killed_run_leaves_a_readable_log(tmp_path):
    sc = scenario(tmp_path, episodes=KILL_SCENARIO_EPISODES)
    out = tmp_path / "killed.mcap"
    partial = tmp_path / "killed.mcap.partial"
    proc = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", str(sc), "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if partial.exists() and partial.stat().st_size > 150_000:
                break
            if proc.poll() is not None:
                pytest.fail("the run ended before it could be killed")
            time.sleep(0.2)
        else:
            pytest.fail("the log did not grow")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert not out.exists()
    log = L.read_log(partial, validate=True)
    assert log.truncated
    assert log.data(M.EPISODE_SUMMARY.topic), "no finished episode in the readable part"
    assert log.metadata["scenario"]["name"] == "e2e-small"


@pytest.mark.slow
def test_same_code_path_through_a_pseudo_terminal(tmp_path, capsys):
    ee = tmp_path / "pty.eeprom.bin"
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--eeprom", str(ee)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        device = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and device is None:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                m = re.search(r"(/dev/pts/\d+)", line)
                if m:
                    device = m.group(1)
            if proc.poll() is not None:
                pytest.fail("emulator serve exited")
        assert device, "no pseudo-terminal printed"
        sc = scenario(tmp_path, episodes=2)
        out = tmp_path / "pty.mcap"
        code, text = run(["run", str(sc), "--out", str(out), "--port", device], capsys)
        assert code == 0, text
        log = L.read_log(out, validate=True)
        assert log.metadata["run"]["board"] == "real"  # no probe through a pty
        assert not log.data(M.MOTORS.topic)
        assert all(q["source"] == "q_read" for q in log.data(M.Q_TABLE.topic))
    finally:
        os.kill(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


def test_robot_reset_mid_run_is_resynchronised(tmp_path, monkeypatch, capsys):
    """A reset pulse (DTR) in the middle of an episode: the rig sees BOOT instead of an answer, resyncs
    (HELLO, CONFIG, LOAD, START), rolls its counts back to the robot's last statistics write, carries on, and
    fails the run's protocol expectation, naming the reset."""
    import rig.run.runner as R

    ports = []
    import rig.board.connection as conn
    real_open = conn.open_port

    def capture(url, baud):
        ports.append(real_open(url, baud))
        return ports[-1]

    class PulseReset(R.Reporter):
        done = False

        def step(self, episode, steps, reward, energy, capacity):
            if episode == 3 and steps == 2 and not self.done:
                self.done = True
                ports[0].dtr = True   # RST high: the robot resets ...
                ports[0].dtr = False  # ... and boots again (warm: RESET_PIN)

    monkeypatch.setattr(conn, "open_port", capture)
    from rig.world.scenario import load_scenario
    sc = load_scenario(scenario(tmp_path, episodes=6))
    out = tmp_path / "reset.mcap"
    res = R.run_scenario(sc, "improved", R.RunOptions(out=out), PulseReset())
    assert not res.ok
    failed = {v.name: v.detail for v in res.expectations if not v.ok}
    assert set(failed) == {"protocol"} and "robot reset" in failed["protocol"], res.expectations
    log = L.read_log(res.log_path, validate=True)
    assert any(s["ended_by"] == "reset" for s in log.data(M.EPISODE_SUMMARY.topic))
    assert any(m["reason"] == "resync" for m in log.data(M.POWER.topic))
    assert all(m["match"] for m in log.data(M.EEPROM_STATS.topic))  # the counts were rolled back correctly
    assert res.summary["episodes"] == 6
