"""Issue 23, item 1: one rule for every output of every command (rig/files/outputs.py), as a hostile user
tries it. Every refused command: exit 2, one line naming the option, the path and why, no traceback, and
no file that existed before it changed (sha256 before and after) nor any new file left behind."""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

import pytest

from rig.cli import main as rig_main
from rig.files import outputs as O
from tests.support.scenarios import IMAGE, ROOT, write_scenario

GOLDEN = ROOT / "logs" / "golden" / "paper-8x8-empty.mcap"

# the signatures from their specifications (not from the module under test)
MCAP_START = b"\x89MCAP0\r\n"                  # MCAP spec: magic
PNG_START = b"\x89PNG\r\n\x1a\n"               # PNG spec 5.2: signature
RRD_START = b"RRF2\x00\x00\x00\x01"             # rerun's file header, format version 2
TWO_EPISODES = {"episodes": 2, "step_limit": 40, "evaluate_every": 2, "stop_on_convergence": False}
EEPROM_BYTES = 32 * 1024                       # 24C256: 256 kbit



def snapshot(d: Path) -> dict[str, str]:
    """Every file under d (symlinks as their target's name) with its sha256."""
    found = {}
    for p in sorted(d.rglob("*")):
        if p.is_symlink():
            found[str(p.relative_to(d))] = "-> " + os.readlink(p)
        elif p.is_file():
            found[str(p.relative_to(d))] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            found[str(p.relative_to(d))] = "dir"
    return found


@pytest.fixture
def place(tmp_path) -> Path:
    """A directory holding one of each kind: a log, a recording, a PNG, an EEPROM image, a scenario."""
    shutil.copyfile(GOLDEN, tmp_path / "run.mcap")
    shutil.copyfile(GOLDEN, tmp_path / "other.mcap")
    (tmp_path / "run.rrd").write_bytes(RRD_START + b"\0" * 64)
    (tmp_path / "run.png").write_bytes(PNG_START + b"\0" * 64)
    (tmp_path / "ee.bin").write_bytes(b"\xff" * EEPROM_BYTES)
    (tmp_path / "ee.mcap").write_bytes(b"\xff" * EEPROM_BYTES)   # an EEPROM image under a log's name
    (tmp_path / "notes.txt").write_text("my notes\n")
    write_scenario(tmp_path, "s.yaml", "edges", run=TWO_EPISODES)
    (tmp_path / "a-directory.rrd").mkdir()
    return tmp_path


def refused(argv: list[str], capsys, d: Path) -> str:
    before = snapshot(d)
    code = rig_main([a.replace("{d}", str(d)) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert snapshot(d) == before, "a refused command changed or left a file"
    return err.strip()


@pytest.mark.parametrize("argv, says", [
    # the hostile cases of the issue
    (["view", "{d}/run.mcap", "--save", "{d}/run.mcap"],
     "rig view: --save {d}/run.mcap: is the same file as the log {d}/run.mcap"),
    (["view", "{d}/run.mcap", "--save", "{d}/other.mcap"],
     "rig view: --save {d}/other.mcap: is an MCAP log, not a rerun recording (--force replaces it)"),
    (["run", "{d}/s.yaml", "--eeprom", "{d}/ee.mcap", "--out", "{d}/ee.mcap"],
     "rig run: --out {d}/ee.mcap: is also --eeprom {d}/ee.mcap (two outputs cannot share one file)"),
    # never an input, however it is named
    (["view", "{d}/run.mcap", "--save", "{d}/link-to-log.rrd"], "is the same file as the log"),
    (["view", "{d}/run.mcap", "--save", "{d}/hardlink-to-log.rrd"], "is the same file as the log"),
    (["run", "{d}/s.yaml", "--out", "{d}/link-to-scenario.mcap"], "is the same file as the scenario"),
    (["run", "{d}/s.yaml", "--out", "{d}/r.mcap", "--rrd", "{d}/link-to-firmware.rrd"],
     "is the same file as robot.firmware"),
    (["run", "{d}/s.yaml", "--out", "{d}/r.mcap", "--eeprom", "{d}/s.yaml", "--force"],
     "rig run: --eeprom {d}/s.yaml: is the same file as the scenario"),
    (["plot", "{d}/run.mcap", "--out", "{d}/run.mcap"], "rig plot: --out {d}/run.mcap: is the same file as the log"),
    (["plot", "{d}/run.mcap", "{d}/other.mcap", "--out", "{d}/other.mcap"], "is the same file as the log"),
    (["recover", "{d}/run.mcap", "--out", "{d}/run.mcap"], "rig recover: --out {d}/run.mcap: is the same file"),
    (["eeprom", "download", "{d}/ee.bin", "--port", f"emu://?image={IMAGE}&eeprom={{d}}/ee.bin", "--force"],
     "is the same file as the port's eeprom="),
    # two outputs of one command
    (["run", "{d}/s.yaml", "--out", "{d}/r.mcap", "--rrd", "{d}/r.png"],
     "rig run: the plot {d}/r.png: is also --rrd {d}/r.png"),
    # a file of another kind, both ways
    (["run", "{d}/s.yaml", "--eeprom", "{d}/run.mcap", "--out", "{d}/r.mcap"],
     "rig run: --eeprom {d}/run.mcap: is an MCAP log, not an EEPROM image (--force replaces it)"),
    (["run", "{d}/s.yaml", "--out", "{d}/r.mcap", "--rrd", "{d}/run.png"],
     "rig run: --rrd {d}/run.png: is a PNG image, not a rerun recording"),
    (["view", "{d}/run.mcap", "--screenshot", "{d}/run.rrd"],
     "rig view: --screenshot {d}/run.rrd: is a rerun recording, not a PNG image"),
    (["plot", "{d}/run.mcap", "--out", "{d}/notes.txt"],
     "rig plot: --out {d}/notes.txt: is a file of another kind, not a PNG image (--force replaces it)"),
    (["plot", "{d}/run.mcap", "--out", "{d}/ee.bin"], "is an EEPROM image, not a PNG image"),
    (["eeprom", "download", "{d}/other.mcap", "--port", f"emu://?image={IMAGE}"],
     "rig eeprom download: download {d}/other.mcap: is an MCAP log, not an EEPROM image"),
    # places that cannot be written, found before any work
    (["view", "{d}/run.mcap", "--save", "{d}/a-directory.rrd"], "--save {d}/a-directory.rrd: is a directory"),
    (["view", "{d}/run.mcap", "--save", "/dev/null"], "--save /dev/null: is a special file"),
    (["view", "{d}/run.mcap", "--save", "/sys/kernel/x.rrd"], "--save /sys/kernel/x.rrd: cannot write in /sys/kernel"),
    (["plot", "{d}/run.mcap", "--out", "{d}/notes.txt/x.png"], "cannot create the directory {d}/notes.txt"),
    (["view", "{d}/run.mcap", "--save", "{d}/" + "n" * 250 + ".rrd"], "longer than the file system takes"),
    (["recover", "{d}/run.mcap", "--out", "{d}/other.mcap"], "--out {d}/other.mcap: exists (this command never replaces"),
    (["bench", "{d}/sweep.yaml", "--out", "{d}/notes.txt"], "rig bench: --out {d}/notes.txt: is a file, not a directory"),
    (["bench", "{d}/sweep.yaml", "--out", "{d}/s.yaml"], "is the same file as the scenario s.yaml"),
])
def test_a_refused_output_is_one_line_and_changes_nothing(place, capsys, argv, says):
    (place / "link-to-log.rrd").symlink_to(place / "run.mcap")
    os.link(place / "run.mcap", place / "hardlink-to-log.rrd")
    (place / "link-to-scenario.mcap").symlink_to(place / "s.yaml")
    (place / "link-to-firmware.rrd").symlink_to(IMAGE)
    (place / "sweep.yaml").write_text("scenarios: [s.yaml]\nmethods: [improved]\nseeds: [1]\n")
    err = refused(argv, capsys, place)
    assert says.replace("{d}", str(place)) in err, err


def test_force_replaces_a_file_of_another_kind_but_never_an_input(place, capsys):
    assert rig_main(["plot", str(place / "run.mcap"), "--out", str(place / "notes.txt"), "--force"]) == 0
    assert (place / "notes.txt").read_bytes().startswith(PNG_START)
    capsys.readouterr()
    err = refused(["plot", "{d}/run.mcap", "--out", "{d}/run.mcap", "--force"], capsys, place)
    assert "is the same file as the log" in err


def test_a_missing_directory_is_made_only_when_every_output_passed(place, capsys):
    err = refused(["run", "{d}/s.yaml", "--out", "{d}/new/r.mcap", "--rrd", "{d}/run.png"], capsys, place)
    assert "is a PNG image" in err and not (place / "new").exists()


@pytest.mark.parametrize("content, name, kind", [
    (MCAP_START + b"rest", "x.bin", O.LOG),
    (RRD_START, "x.mcap", O.RRD),
    (PNG_START, "x.mcap", O.PNG),
    (b"\0" * EEPROM_BYTES, "x.dat", O.EEPROM),
    (b"\0" * 10, "x.eeprom", O.EEPROM),
    (b"scenario,method,variant,firmware,seed,converged,episode,learning_steps,robot_time_s,collisions,eval_path,"
     b"shortest,max_step_cycles,failed,wall_s,error\n", "r.csv", O.RESULTS),
    (b"name: x\n", "x.png", O.OTHER),
    (b"", "x.png", None),   # an empty file holds nothing to lose
])
def test_a_file_is_recognised_by_its_content(tmp_path, content, name, kind):
    p = tmp_path / name
    p.write_bytes(content)
    assert O.kind_of(p) == kind


def test_a_disk_that_fills_at_the_plot_step_is_one_line_after_a_complete_log(place, capsys, monkeypatch):
    """The PNG is written after the log: a write that fails there (ENOSPC) is said in one line, the log
    stays complete and the run's verdict stands (no 50-line traceback)."""
    import errno

    from rig import log as L
    from rig.view import plots

    def full(_curves, png_path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(png_path))

    monkeypatch.setattr(plots, "plot_curves", full)
    code = rig_main(["run", str(place / "s.yaml"), "--out", str(place / "r.mcap")])
    out, err = capsys.readouterr()
    assert code == 0 and "Traceback" not in out + err
    assert f"no plot: {place / 'r.png'}: write failed: No space left on device" in " ".join(out.split())
    assert not L.read_log(place / "r.mcap").truncated
