"""The board by hand: `python -m emulator serve --pty` shows its boot to a client that opens the pty late,
`rig send` (one command, decoded answer) and `rig ports` (which port is a robot), on the emulated board with
the committed firmware image."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from urllib.parse import quote

import pytest
import serial

from rig.board import protocol as P
from rig.board.link import RobotLink
from rig.cli import main as rig_main

ROOT = Path(__file__).resolve().parents[3]
IMAGE = ROOT / "firmware" / "robot.ihx"
pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
SERVE_START_TIMEOUT_S = 600  # a cold numba cache compiles the core first: minutes on a loaded machine
CONFIG_8X8 = ["method=improved", "alpha=0.5", "gamma=0.9", "temperature=0.5", "mu=0.5", "nu=0.5", "seed=3",
              "width=8", "height=8", "goal=63", "shaping=0.25"]


def emu(eeprom: Path | None = None) -> str:
    url = f"emu://?image={quote(str(IMAGE))}"
    return url + (f"&eeprom={quote(str(eeprom))}" if eeprom else "")


def rig(capsys, *argv: str) -> tuple[int, str, str]:
    code = rig_main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """The robot's firmware behind a pty; yields the slave path. Nobody opens it during start-up."""
    ee = tmp_path_factory.mktemp("served") / "eeprom.bin"
    proc = subprocess.Popen([sys.executable, "-m", "emulator", "serve", str(IMAGE), "--pty", "--eeprom", str(ee)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], SERVE_START_TIMEOUT_S)
        assert ready, "serve printed nothing"
        path = proc.stdout.readline().decode().strip()
        assert path.startswith("/dev/"), path
        yield path
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()


def test_a_client_opening_the_pty_late_sees_the_boot_frame(served):
    time.sleep(1.0)  # long after the board would have booted had it not been held in reset
    with serial.Serial(served, 57600, timeout=1) as port:  # pyserial discards pending input on open
        link = RobotLink(port)
        boot = link.wait_boot(3.0)
        assert boot.type == P.T_BOOT and boot.payload[2] == P.RESET_POWER_ON
        assert link.hello().reset_cause == P.RESET_POWER_ON


def test_send_and_ports_on_the_served_board(served, capsys, tmp_path):
    # the board keeps running between clients: CONFIG, START, then a learning step, one `rig send` each
    code, out, _ = rig(capsys, "send", "--port", served, "HELLO")
    assert code == 0 and out.startswith("HELLO: protocol ") and "mode IDLE" in out, out
    assert rig(capsys, "send", "--port", served, "CONFIG", *CONFIG_8X8)[:2] == (0, "CONFIG: ACK\n")
    assert rig(capsys, "send", "--port", served, "START")[:2] == (0, "START: ACK\n")
    code, out, _ = rig(capsys, "send", "--port", served, "SENSOR", "0", "0", str(P.FLAG_EPISODE_START), "100")
    assert code == 0 and out.startswith("SENSOR: action ") and "mode LEARNING" in out, out
    code, out, _ = rig(capsys, "send", "--port", served, "HELLO")
    assert "mode LEARNING" in out
    # rig ports: what pyserial lists, and the named ones; a pty nobody answers on is not a robot
    master, slave = os.openpty()
    silent = os.ttyname(slave)
    try:
        code, out, _ = rig(capsys, "ports", "--include", served, "--include", silent)
    finally:
        os.close(master)
        os.close(slave)
    assert code == 0
    lines = {line.split("\t")[0]: line for line in out.splitlines()}
    assert "robot: protocol " in lines[served] and "mode LEARNING" in lines[served]
    assert "not a robot" in lines[silent] and "no answer to HELLO" in lines[silent]


def test_send_decodes_each_answer(capsys, tmp_path):
    ee = tmp_path / "ee.bin"  # an EEPROM file: it outlives each `rig send`'s board
    code, out, _ = rig(capsys, "send", "--port", emu(ee), "HELLO")
    assert code == 0 and "reset cause POWER_ON, mode IDLE" in out
    code, out, _ = rig(capsys, "send", "--port", emu(ee), "STATS")
    assert code == 0 and out.startswith("STATS: episodes 0, steps 0"), out
    assert rig(capsys, "send", "--port", emu(ee), "EE_WRITE", "0x7f00", "deadbeef")[:2] == \
        (0, "EE_WRITE: wrote 4 byte(s) at 0x7f00\n")
    assert rig(capsys, "send", "--port", emu(ee), "EE_READ", "0x7f00", "4")[:2] == (0, "EE_READ: 0x7f00: de ad be ef\n")
    code, out, _ = rig(capsys, "send", "--port", emu(ee), "EE_READ", "0", "40")
    assert code == 0 and len(out.splitlines()) == 3  # 16 bytes a line
    # before CONFIG the robot refuses LOAD: the reason is printed, exit 1
    assert rig(capsys, "send", "--port", emu(ee), "LOAD")[:2] == (1, "LOAD: NAK NOT_CONFIGURED\n")
    code, out, _ = rig(capsys, "send", "--port", emu(ee), "SENSOR", "0", "0", "4", "100")
    assert code == 1 and out.startswith("SENSOR: NAK "), out


@pytest.mark.parametrize("argv, message", [
    (["FROB"], "unknown command 'FROB'"),
    (["EE_READ", "0x8000", "4"], "EE_READ address 32768 out of range"),
    (["EE_READ", "12"], "EE_READ needs ADDR LEN"),
    (["EE_WRITE", "0", "xyz"], "is not hex bytes"),
    (["HELLO", "extra"], "HELLO takes no arguments"),
    (["CONFIG", "method=improved"], "missing alpha"),
])
def test_send_bad_input_exits_2_with_one_line(capsys, argv, message):
    code, out, err = rig(capsys, "send", "--port", emu(), *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err and "Traceback" not in err, err


def test_send_to_a_port_that_cannot_be_opened(capsys, tmp_path):
    code, _, err = rig(capsys, "send", "--port", str(tmp_path / "no-such-tty"), "HELLO")
    assert code == 2 and "cannot open" in err and err.count("\n") == 1
