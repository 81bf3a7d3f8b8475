"""Issue 23, items 2 and 5: every input read with a bound before it is parsed (rig/files/inputs.py), an
Intel HEX image checked record by record, and a board setting checked the same way from a scenario, a
flag or an emu:// URL (rig/board/settings.py). Each bad input: exit 2, one line naming it, no traceback."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from rig.cli import main as rig_main
from rig.files import inputs as I
from tests.support.scenarios import IMAGE, ROOT, scenario_yaml

GOLDEN = ROOT / "logs" / "golden" / "paper-8x8-empty.mcap"
END = ":00000001FF"  # Intel HEX: the end-of-file record (type 01, no data, checksum 0xFF)

CONFIG = ["method=improved", "alpha=0.5", "gamma=0.9", "temperature=1", "mu=1", "nu=0.5", "seed=1", "width=8",
          "height=8", "goal=63", "shaping=0.5"]


def record(addr: int, rtype: int, data: bytes) -> str:
    """An Intel HEX record with its checksum: the two's complement of the sum of its bytes (the format's
    definition, written here independently of the rig)."""
    body = bytes([len(data), addr >> 8, addr & 0xFF, rtype]) + data
    return ":" + (body + bytes([(-sum(body)) & 0xFF])).hex().upper()


def one_line(capsys, argv: list[str]) -> str:
    code = rig_main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err.strip()


def scenario_with(tmp: Path, firmware: str | Path) -> Path:
    p = tmp / "s.yaml"
    p.write_text(scenario_yaml("edges-in", rows=("...G", "S..."), firmware=firmware,
                               run={"episodes": 2, "step_limit": 40, "evaluate_every": 2}))
    return p


LJMP_SELF = record(0, 0, bytes([0x02, 0x00, 0x00]))  # LJMP 0000


@pytest.mark.parametrize("text, says", [
    ("", "not a usable Intel HEX image: empty: no Intel HEX records"),
    ("\n\n", "not a usable Intel HEX image: empty: no Intel HEX records"),
    (LJMP_SELF + "\n", "not a usable Intel HEX image: no end record (:00000001FF): the file is cut short"),
    (LJMP_SELF[:-3] + "\n" + END + "\n", ":1: not a usable Intel HEX image: the record is cut short"),
    (LJMP_SELF[:-2] + "00\n" + END + "\n", ":1: not a usable Intel HEX image: bad checksum: the record says 0x00"),
    (LJMP_SELF + "\n" + END + "\n" + LJMP_SELF + "\n", ":3: not a usable Intel HEX image: a record after the end"),
    ("02000000\n" + END + "\n", ":1: not a usable Intel HEX image: not an Intel HEX record (a record starts"),
    (record(0, 7, b"") + "\n" + END + "\n", ":1: not a usable Intel HEX image: unknown record type 0x07"),
])
def test_a_bad_hex_image_is_refused_naming_what_is_wrong(tmp_path, capsys, text, says):
    fw = tmp_path / "fw.ihx"
    fw.write_text(text)
    err = one_line(capsys, ["run", str(scenario_with(tmp_path, fw)), "--out", str(tmp_path / "o.mcap")])
    assert f"{fw}{says}" in err if says.startswith(":") else f"{fw}: {says}" in err, err
    assert not list(tmp_path.glob("o*")), "a run started on a bad image"


def test_a_good_hex_image_passes_and_its_checksum_rule_is_the_formats():
    assert I.hex_problem(LJMP_SELF + "\n" + END + "\n") is None
    assert I.hex_problem(IMAGE.read_text()) is None
    assert record(0, 1, b"") == END


def test_half_of_the_shipped_image_is_refused(tmp_path, capsys):
    half = tmp_path / "half.ihx"
    text = IMAGE.read_text()
    half.write_text(text[: len(text) // 2])
    err = one_line(capsys, ["run", str(scenario_with(tmp_path, half)), "--out", str(tmp_path / "o.mcap")])
    assert "not a usable Intel HEX image" in err and ("cut short" in err), err


@pytest.mark.parametrize("argv, says", [
    (["run", "{s}"], f"{{d}}/zero.yaml... larger than {2 * 15 * 8192 + 64} bytes, the bound of a firmware image"),
    (["run", "/dev/zero"], "/dev/zero:1: (file): larger than 262144 bytes, the bound of a scenario file"),
    (["bench", "/dev/zero", "--out", "{d}/b"], "/dev/zero:1: (file): larger than 262144 bytes, the bound of a sweep"),
    (["eeprom", "show", "/dev/zero"], "/dev/zero: larger than 32768 bytes, the bound of an EEPROM image"),
    (["eeprom", "upload", "/dev/zero", "--port", f"emu://?image={IMAGE}"], "the bound of an EEPROM image"),
    (["view", "/dev/zero", "--save", "{d}/x.rrd"], "/dev/zero: not a regular file"),
    (["check", "/dev/zero"], "rig check: /dev/zero: not a regular file"),
    (["plot", "{d}"], "is a directory, not a log"),
    (["recover", "{d}/s.yaml"], "s.yaml: not an MCAP log"),
    (["check", "{d}/empty.mcap"], "empty.mcap: not an MCAP log (empty file)"),
])
def test_an_input_is_read_with_its_bound(tmp_path, capsys, argv, says):
    s = scenario_with(tmp_path, "/dev/zero")
    shutil.copyfile(s, tmp_path / "zero.yaml")
    (tmp_path / "empty.mcap").write_bytes(b"")
    err = one_line(capsys, [a.replace("{s}", str(s)).replace("{d}", str(tmp_path)) for a in argv])
    if says.startswith("{d}/zero.yaml..."):   # the scenario names /dev/zero as its firmware
        assert "/dev/zero: larger than" in err and says.split("... ")[1] in err, err
    else:
        assert says.replace("{d}", str(tmp_path)) in err, err


# ---- the same checks everywhere (item 5) ---------------------------------------------------------------

def test_an_emulated_eeprom_file_in_a_read_only_place_is_refused_up_front(tmp_path, capsys):
    """The issue's case: `rig eeprom upload` said "written and verified" while every write was dropped."""
    image = tmp_path / "up.bin"
    image.write_bytes(b"\xff" * 32768)
    err = one_line(capsys, ["eeprom", "upload", str(image), "--port",
                            f"emu://?image={IMAGE}&eeprom=/sys/kernel/ee.bin"])
    assert "eeprom= /sys/kernel/ee.bin: cannot write in /sys/kernel" in err and "verified" not in err


@pytest.mark.parametrize("argv, says", [
    (["send", "HELLO", "--port", f"emu://?image={IMAGE}&clock=0"],
     "clock=0: the firmware's baud divisors assume 11059200 Hz, got 0"),
    (["send", "HELLO", "--port", f"emu://?image={IMAGE}&seed=70000"],
     "seed=70000: 70000 is outside 0..65535 (the robot's seed is 16 bits)"),
    (["send", "HELLO", "--port", "emu://?image={d}/cut.ihx"], "no end record"),
    (["run", "{d}/s.yaml", "--port", "/dev/null", "--baud", "300"], "--baud: 300 is not a firmware baud rate (9600, 57600)"),
    (["bench", "{d}/sweep.yaml", "--out", "{d}/b", "--port", "/dev/null", "--baud", "115200"],
     "--baud: 115200 is not a firmware baud rate"),
    (["send", "HELLO", "--baud", "300", "--port", f"emu://?image={IMAGE}"], "--baud: 300 is not a firmware baud rate"),
    (["send", "CONFIG", *CONFIG[:-2], "goal=300", "shaping=0.5", "--port", f"emu://?image={IMAGE}"],
     "CONFIG goal (a cell of the 8x8 grid) 300 out of range 0..63"),
    (["send", "CONFIG", *CONFIG[:-2], "goal=300", "shaping=0.5"],   # no --port: refused before any port is probed
     "rig send: CONFIG goal (a cell of the 8x8 grid) 300 out of range 0..63"),
    (["send", "CONFIG", "goal=300"], "rig send: CONFIG needs every field as KEY=VALUE; missing method"),
    (["send", "CONFIG", "alpha=2", *CONFIG[:1], *CONFIG[2:], "--port", f"emu://?image={IMAGE}"],
     "CONFIG alpha: 2 is outside 0..0.996094, the range of the robot's Q0.8"),
    (["send", "CONFIG", *CONFIG[:1], "alpha=0.001", *CONFIG[2:], "--port", f"emu://?image={IMAGE}"],
     "CONFIG alpha: 0.001 becomes 0 in the robot's Q0.8"),
    (["send", "CONFIG", *CONFIG[:7], "width=17", *CONFIG[8:], "--port", f"emu://?image={IMAGE}"],
     "CONFIG width 17 out of range 1..16"),
])
def test_a_setting_is_checked_the_same_way_wherever_it_comes_from(tmp_path, capsys, argv, says):
    scenario_with(tmp_path, IMAGE)
    (tmp_path / "cut.ihx").write_text(LJMP_SELF + "\n")
    (tmp_path / "sweep.yaml").write_text("scenarios: [s.yaml]\nmethods: [improved]\nseeds: [1]\n")
    err = one_line(capsys, [a.replace("{d}", str(tmp_path)) for a in argv])
    assert says in err, err


def test_the_scenario_says_what_the_url_says(tmp_path, capsys):
    """robot.clock_hz: 0 in a scenario and clock=0 in an emu:// URL: one rule, one message."""
    s = scenario_with(tmp_path, IMAGE)
    s.write_text(s.read_text().replace("robot:\n", "robot:\n  clock_hz: 0\n"))
    err = one_line(capsys, ["run", str(s)])
    assert err.endswith("robot.clock_hz: the firmware's baud divisors assume 11059200 Hz, got 0"), err
    assert (tmp_path / "s.yaml").exists()


def test_a_log_within_its_bound_is_read(tmp_path, capsys):
    assert rig_main(["check", str(GOLDEN)]) in (0, 1)
    assert "not a regular file" not in capsys.readouterr().err


def _can_mount() -> bool:
    import subprocess

    try:
        return subprocess.run(["unshare", "-m", "true"], capture_output=True, timeout=20).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


@pytest.mark.skipif(not _can_mount(), reason="needs a mount namespace (unshare -m) for a read-only mount")
def test_an_existing_eeprom_file_on_a_read_only_mount_is_refused(tmp_path):
    """The issue's exact case: the file exists on a read-only mount (root's writes there fail with EROFS)."""
    import subprocess
    import sys

    image = tmp_path / "up.bin"
    image.write_bytes(b"\xff" * 32768)
    mnt = tmp_path / "ro"
    mnt.mkdir()
    script = (f"mount -t tmpfs none {mnt} && head -c 32768 /dev/zero > {mnt}/ee.bin && mount -o remount,ro {mnt} "
              f"&& exec {sys.executable} -m rig eeprom upload {image} --port "
              f"'emu://?image={IMAGE}&eeprom={mnt}/ee.bin'")
    proc = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300,
                          cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().endswith(f"eeprom= {mnt}/ee.bin: the file is read-only"), proc.stderr
    assert "verified" not in proc.stdout
