"""`rig` command line: bad input exits 2 with one line and no traceback; eeprom show decodes images."""

import struct
import subprocess
import sys
from pathlib import Path

import pytest

from rig.board import protocol as P
from rig.board.eeprom_layout import (
    EEPROM_SIZE,
    MAGIC,
    SLOT_A_ADDR,
    SLOT_B_ADDR,
    SLOT_BYTES_PER_CELL,
    SLOT_HEADER_LEN,
    STATS_ADDR,
)
from rig.cli import main
from rig.log import channels as M

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = """\
name: cli-test
world: {size: [3, 3], start: [2, 0], goal: [0, 2]}
robot: {firmware: FIRMWARE}
learning: {method: simplified, alpha: 0.5, gamma: 0.9, temperature: 0.125}
run: {episodes: 3, step_limit: 10, evaluate_every: 1}
"""


def one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def write_scenario(tmp_path, firmware="fw.ihx", text=SCENARIO):
    p = tmp_path / "s.yaml"
    p.write_text(text.replace("FIRMWARE", str(firmware)))
    return p


def test_malformed_scenario(tmp_path, capsys):
    p = write_scenario(tmp_path, text=SCENARIO.replace("[2, 0]", "[7, 0]"))
    line = one_line_error(capsys, ["run", str(p)])
    assert "s.yaml:2: world.start: [7, 0] is outside the 3x3 grid" in line


def test_missing_scenario_and_bad_arguments(tmp_path, capsys):
    assert "no such scenario file" in one_line_error(capsys, ["run", str(tmp_path / "none.yaml")])
    assert "--seed: 'abc' is not an integer" in one_line_error(capsys, ["run", "x.yaml", "--seed", "abc"])
    assert "invalid choice" in one_line_error(capsys, ["frobnicate"])
    p = write_scenario(tmp_path)
    assert "must be a .mcap file" in one_line_error(capsys, ["run", str(p), "--out", str(tmp_path / "x.txt")])


def test_missing_firmware_image(tmp_path, capsys):
    p = write_scenario(tmp_path, "missing.ihx")
    line = one_line_error(capsys, ["run", str(p), "--out", str(tmp_path / "o.mcap")])
    assert "missing.ihx: firmware image not found" in line
    assert not (tmp_path / "o.mcap").exists()


def test_corrupt_firmware_image(tmp_path, capsys):
    fw = tmp_path / "bad.ihx"
    fw.write_text(":10000000ZZ\nnot intel hex\n")
    p = write_scenario(tmp_path, fw)
    line = one_line_error(capsys, ["run", str(p), "--out", str(tmp_path / "o.mcap")])
    assert "bad.ihx" in line or "emu://" in line


def test_missing_port(tmp_path, capsys):
    fw = tmp_path / "fw.ihx"
    fw.write_text(":00000001FF\n")
    p = write_scenario(tmp_path, fw)
    line = one_line_error(capsys, ["run", str(p), "--port", "/dev/does-not-exist", "--out", str(tmp_path / "o.mcap")])
    assert "/dev/does-not-exist" in line
    assert not (tmp_path / "o.mcap").exists()


def test_existing_log_is_not_clobbered_by_bad_input(tmp_path, capsys):
    out = tmp_path / "o.mcap"
    out.write_bytes(b"precious")
    fw = tmp_path / "fw.ihx"
    fw.write_text(":00000001FF\n")
    p = write_scenario(tmp_path, fw)
    one_line_error(capsys, ["run", str(p), "--port", "/dev/does-not-exist", "--out", str(out)])
    assert out.read_bytes() == b"precious"


def test_eeprom_show_errors(tmp_path, capsys):
    assert "no such EEPROM image" in one_line_error(capsys, ["eeprom", "show", str(tmp_path / "x.bin")])
    (tmp_path / "short.bin").write_bytes(b"\xff" * 100)
    assert "100 bytes, a 24C256 image has 32768" in one_line_error(capsys, ["eeprom", "show", str(tmp_path / "short.bin")])
    assert "--port" in one_line_error(capsys, ["eeprom", "download", str(tmp_path / "y.bin")])


def _slot(gen: int, width: int, height: int, q: list[int], blocked: list[int]) -> bytes:
    cells = width * height
    data = struct.pack(f"<{cells * 8}h", *q) + bytes([1] * cells * 8) + bytes(blocked)
    assert len(data) == cells * SLOT_BYTES_PER_CELL
    head = struct.pack("<HHBBBB", gen, len(data), width, height, P.METHOD_IMPROVED, 0)
    crc = P.crc16(head + data)
    return head + struct.pack("<H", crc) + bytes(6) + data


def test_eeprom_show_decodes_slots_stats_and_policy(tmp_path, capsys):
    img = bytearray(b"\xff" * EEPROM_SIZE)
    img[0:5] = MAGIC + bytes([1])
    rec = struct.pack("<HIHHhBB", 4, 37, 2, 3, 1, 4, 4) + struct.pack("<16H", 9, 8, 7, 13, *[0] * 12)
    img[STATS_ADDR:STATS_ADDR + 48] = rec + struct.pack("<H", P.crc16(rec))
    # 2x1 grid: cell 0 prefers E (2), cell 1 prefers N (0) but N is masked, so NW (7) wins.
    q = [0] * 16
    q[2] = 100
    q[8 + 0] = 500
    q[8 + 7] = 50
    slot_a = _slot(5, 2, 1, q, [0, 1])
    img[SLOT_A_ADDR:SLOT_A_ADDR + len(slot_a)] = slot_a
    slot_b = bytearray(_slot(4, 2, 1, q, [0, 1]))
    slot_b[SLOT_HEADER_LEN] ^= 0xFF  # corrupt: CRC mismatch
    img[SLOT_B_ADDR:SLOT_B_ADDR + len(slot_b)] = slot_b
    f = tmp_path / "e.bin"
    f.write_bytes(bytes(img))
    assert main(["eeprom", "show", str(f)]) == 0
    out = capsys.readouterr().out
    assert "magic QLRB layout version 1" in out
    assert "episodes 4, steps 37, collisions 2, goals 3, reward sum 1" in out
    assert "[9, 8, 7, 13]" in out
    assert "slot A: valid, generation 5 (newest: LOAD takes it), 2x1, method improved" in out
    assert "slot B: invalid (CRC mismatch)" in out
    assert "→ ↖" in out


def test_console_script_entry_point(tmp_path):
    r = subprocess.run([sys.executable, "-m", "rig.cli", "run", str(tmp_path / "none.yaml")], capture_output=True,
                       text=True, cwd=ROOT)
    assert r.returncode == 2 and "no such scenario file" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("module", ["rig", "rig.cli"])
def test_python_dash_m_is_the_rig_command_and_its_usage_errors_are_one_line(module, tmp_path):
    """`python -m rig` and `python -m rig.cli` run the CLI as a script (__main__): a subcommand's bad input
    is still one line and exit code 2 (one UsageError class, rig/errors.py, whichever module raised it)."""
    missing = tmp_path / "missing.mcap"
    r = subprocess.run([sys.executable, "-m", module, "check", str(missing)], capture_output=True, text=True,
                       cwd=ROOT)
    assert (r.returncode, r.stdout, r.stderr) == (2, "", f"rig check: {missing}: no such log\n")


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["eeprom", "show", "--help"]])
def test_help(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0


@pytest.mark.sdcc
def test_board_that_does_not_speak_the_protocol(tmp_path, capsys):
    """A real image that only echoes bytes: the rig gives up with one line naming what it waited for,
    and keeps the log of what it saw."""
    from tests.support.board_sdcc import SDCC, build
    if SDCC is None:
        pytest.skip("SDCC (Debian package sdcc) is not installed")
    fw = build("board_echo", tmp_path / "echo")
    p = write_scenario(tmp_path, fw)
    out = tmp_path / "o.mcap"
    line = one_line_error(capsys, ["run", str(p), "--out", str(out)])
    assert "no answer to BOOT within" in line and "emu://" in line
    from rig.log import read_log
    log = read_log(out, validate=True)
    assert any("BOOT" in m["message"] for m in log.data(M.RIG_LOG.topic))


def test_a_subcommand_module_that_does_not_import_fails_loudly(monkeypatch):
    """A broken rig.cli.check must not turn `rig check` into "invalid choice": the import error surfaces."""
    monkeypatch.setitem(sys.modules, "rig.cli.check", None)  # importing it now raises ImportError
    with pytest.raises(ImportError):
        main(["check", "x.mcap"])


# What the process has after `rig` started and numpy was imported: its threads (OpenBLAS's pool among them)
_THREADS_AFTER_MAIN = """
import os, sys
from rig.cli import main
try:
    main(["run", "--help"])
except SystemExit:
    pass
import numpy
print(len(os.listdir("/proc/self/task")))
"""


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
@pytest.mark.parametrize(("setting", "threads"), [(None, 1), ("2", 2)])
def test_rig_gives_openblas_one_thread_unless_the_environment_says(setting, threads):
    """numpy's OpenBLAS pool spins on the other cores at import (emulator/__init__.py one_blas_thread): the
    `rig` entry point gives it one thread, and an OPENBLAS_NUM_THREADS already set is kept."""
    import os
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    if setting is not None:
        env["OPENBLAS_NUM_THREADS"] = setting
    out = subprocess.run([sys.executable, "-c", _THREADS_AFTER_MAIN], cwd=ROOT, env=env, capture_output=True,
                         text=True, check=True)
    if setting is not None and os.cpu_count() == 1:
        pytest.skip("one core: OpenBLAS starts no pool")
    assert int(out.stdout.split()[-1]) == threads


class _Progress:
    """rich.progress.Progress as RichReporter uses it, counting the updates."""

    def __init__(self):
        self.updates: list[dict] = []

    def add_task(self, label, **fields):
        return 0

    def update(self, task, **fields):
        self.updates.append(fields)


def test_progress_bar_takes_the_steps_at_most_step_update_hz_times_a_second():
    from rig.cli import run as cli
    now = [100.0]
    progress = _Progress()
    rep = cli.RichReporter(progress, "run", clock=lambda: now[0])
    for step in range(1, 1001):       # a thousand steps within the same instant: shown once
        rep.step(1, step, 0, 50, 100)
    assert [u["steps"] for u in progress.updates] == [1]
    now[0] += 1 / cli.STEP_UPDATE_HZ   # once the interval passed, the step of the moment is shown
    rep.step(1, 1001, -2, 40, 100)
    rep.step(1, 1002, -2, 40, 100)
    assert progress.updates[-1] == {"steps": 1001, "reward": -2, "battery": "40%"} and len(progress.updates) == 2
