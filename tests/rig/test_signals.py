"""Issue 23, item 3: SIGTERM and SIGHUP end `rig run` as Ctrl-C does (rig/cli/signals.py): the log closed
and readable, the EEPROM file kept, exit 128 + the signal's number with one line; `python -m emulator run`
stops on Ctrl-C and still writes its state."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig import log as L
from rig.cli import signals
from rig.log import channels as M
from tests.support.scenarios import IMAGE, ROOT, scenario_yaml

EEPROM_BYTES = 32 * 1024



def _wait_for(path: Path, size: int, proc: subprocess.Popen, timeout_s: float = 240) -> None:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if path.exists() and path.stat().st_size >= size:
            return
        if proc.poll() is not None:
            pytest.fail(f"the run ended before the signal: {proc.communicate()}")
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"{path} never reached {size} bytes")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_ends_a_run_with_its_log_readable_and_its_eeprom_kept(tmp_path, sig):
    s = tmp_path / "long.yaml"
    s.write_text(scenario_yaml("long", run={"episodes": 50000, "step_limit": 40, "evaluate_every": 2,
                                            "stop_on_convergence": False}))
    out = tmp_path / "r.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "rig", "run", str(s), "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    _wait_for(out.with_name(out.name + ".partial"), 200_000, proc)   # a few chunks written: mid-run
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    assert err.strip().splitlines() == [f"rig: interrupted ({sig.name})"], err
    log = L.read_log(out)   # renamed from its .partial: complete, with its footer
    assert not log.truncated
    assert [m["message"] for m in log.data(M.RIG_LOG.topic)][-1] == "interrupted"   # the run's last word
    kept = out.with_suffix(".eeprom.bin")
    assert kept.exists() and kept.stat().st_size == EEPROM_BYTES
    assert not list(tmp_path.glob("*.partial"))


def test_signals_raise_once_and_the_handlers_are_put_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt) as e:
        with signals.interruptible():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)   # the handler raises at once: never reached in full
    assert signals.exit_code(e.value) == 143 and signals.name(e.value) == "SIGTERM"
    assert signal.getsignal(signal.SIGTERM) is before


def test_emulator_run_stops_on_ctrl_c_and_writes_its_state(tmp_path):
    state = tmp_path / "state.json"
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "run", str(IMAGE), "--max-instructions",
                             str(10 ** 13), "--state-json", str(state)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(15)   # imported and running (the compiled loop: minutes for 10**13 instructions)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted at PC=" in err and "Traceback" not in err
    got = json.loads(state.read_text())
    assert got["stop"] == "interrupted" and 0 < got["instructions"] < 10 ** 13
