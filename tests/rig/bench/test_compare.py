"""`rig compare OLD.ihx NEW.ihx` (rig/bench/compare.py): the firmware A/B gate. An image against itself passes
(exit 0); an image that no longer fits the 8 KB flash, or a deliberately broken build (the replay tests'
mis-stepping motors, built with SDCC) fails (exit 1); bad input is one line, exit 2. The verdict rule itself
on rows made for it: a paired slowdown whose interval lies above the limit fails, one within it passes."""

from __future__ import annotations

import math
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from rig.bench import compare as C
from rig.board.mcu import CODE_SIZE, STEP_BUDGET_CYCLES
from rig.cli import main as rig_main

ROOT = Path(__file__).resolve().parents[3]
IMAGE = ROOT / "firmware" / "robot.ihx"
needs_image = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")


def rows(old_steps: list[float], new_steps: list[float], *, new_failed: dict[int, str] | None = None,
         new_cycles: int = 2400) -> list[dict]:
    """results.csv rows of one scenario, seeds 1..n; inf steps = not converged."""
    out = []
    for fw, steps, cycles in ((C.OLD, old_steps, 2400), (C.NEW, new_steps, new_cycles)):
        for seed, s in enumerate(steps, start=1):
            failed = (new_failed or {}).get(seed, "") if fw == C.NEW else ""
            out.append({"scenario": "w", "method": "improved", "variant": "base", "firmware": fw, "seed": str(seed),
                        "converged": str(math.isfinite(s)), "learning_steps": str(int(s) if math.isfinite(s) else 5000),
                        "max_step_cycles": str(cycles), "failed": failed, "error": ""})
    return out


OLD_STEPS = [1500 + 37 * (i % 11) for i in range(30)]   # spread like real seeds


def test_the_same_steps_pass_with_a_ratio_of_exactly_one():
    v = C.judge(rows(OLD_STEPS, OLD_STEPS), "w", 1.05)
    assert v.problems == []
    assert v.ratio["ratio"] == 1.0 and v.ratio["ci"] == (1.0, 1.0)


def test_ten_percent_more_steps_on_every_seed_fails_a_five_percent_limit_and_passes_a_fifteen_percent_one():
    slower = [s * 1.10 for s in OLD_STEPS]
    v = C.judge(rows(OLD_STEPS, slower), "w", 1.05)
    assert any("learns slower" in p for p in v.problems)
    assert v.ratio["ci"][0] > 1.05
    assert C.judge(rows(OLD_STEPS, slower), "w", 1.15).problems == []


def test_a_noisy_difference_whose_interval_reaches_below_the_limit_passes():
    noisy = [s * (1.3 if i % 2 else 0.8) for i, s in enumerate(OLD_STEPS)]  # some seeds slower, some faster
    v = C.judge(rows(OLD_STEPS, noisy), "w", 1.05)
    assert v.ratio["ci"][0] <= 1.05 and not any("slower" in p for p in v.problems)


def test_new_runs_that_never_converge_fail():
    v = C.judge(rows(OLD_STEPS, [math.inf] * 30), "w", 1.05)
    assert any("does not converge" in p for p in v.problems)


def test_a_run_the_old_image_passed_and_the_new_one_fails_is_named_by_seed():
    v = C.judge(rows(OLD_STEPS, OLD_STEPS, new_failed={7: "motion_matches_actions"}), "w", 1.05)
    assert v.regressions == ["seed 7: motion_matches_actions"]
    assert any("fail on the new one" in p for p in v.problems)


def test_a_step_over_the_3_ms_budget_fails():
    v = C.judge(rows(OLD_STEPS, OLD_STEPS, new_cycles=STEP_BUDGET_CYCLES + 1), "w", 1.05)
    assert any("budget" in p for p in v.problems)
    assert C.judge(rows(OLD_STEPS, OLD_STEPS, new_cycles=STEP_BUDGET_CYCLES), "w", 1.05).problems == []


@needs_image
def test_an_image_against_itself_passes_and_writes_the_reports(tmp_path, capsys, monkeypatch):
    summary = tmp_path / "step-summary.md"
    summary.write_text("earlier step\n")
    monkeypatch.setenv(C.GITHUB_STEP_SUMMARY, str(summary))
    out = tmp_path / "cmp"
    assert rig_main(["compare", str(IMAGE), str(IMAGE), "--seeds", "1..3", "--out", str(out)]) == 0
    md = (out / C.COMPARE_MD).read_text()
    assert md.startswith("PASS: ")
    assert "| compare-8x8 | " in md and "3/3 | 3/3" in md
    assert summary.read_text() == "earlier step\n" + md + "\n"
    suite = ET.parse(out / C.COMPARE_JUNIT).getroot()
    assert suite.get("failures") == "0" and int(suite.get("tests")) == 4
    assert capsys.readouterr().out.startswith("PASS: ")
    assert len((out / C.RESULTS_CSV).read_text().splitlines()) == 1 + 6   # header + 3 seeds x 2 images


@needs_image
def test_an_image_that_no_longer_fits_the_flash_fails(tmp_path, capsys):
    from intelhex import IntelHex
    ih = IntelHex(str(IMAGE))
    ih[CODE_SIZE] = 0x00   # one byte past the 8 KB flash
    big = tmp_path / "big.ihx"
    ih.write_hex_file(str(big))
    out = tmp_path / "cmp"
    assert rig_main(["compare", str(IMAGE), str(big), "--seeds", "1..2", "--out", str(out)]) == 1
    md = (out / C.COMPARE_MD).read_text()
    assert md.startswith("FAIL: ") and "does not fit the 8192-byte flash" in md.splitlines()[0]
    suite = ET.parse(out / C.COMPARE_JUNIT).getroot()
    failing = [tc.get("name") for tc in suite.iter("testcase") if tc.find("failure") is not None]
    assert failing == ["fits the flash"]


@needs_image
@pytest.mark.sdcc
@pytest.mark.slow
@pytest.mark.skipif(shutil.which("sdcc") is None, reason="sdcc not installed")
def test_a_deliberately_broken_image_fails_the_gate(tmp_path):
    from tests.rig.judge.test_scenarios_replay import BROKEN_FIRMWARE, build_patched_firmware
    _, _, source, old, new, failing = next(b for b in BROKEN_FIRMWARE if b[0] == "mis-steps")
    broken = build_patched_firmware(tmp_path, source, old, new)
    out = tmp_path / "cmp"
    assert rig_main(["compare", str(IMAGE), str(broken), "--seeds", "1..2", "--out", str(out)]) == 1
    first = (out / C.COMPARE_MD).read_text().splitlines()[0]
    assert first.startswith("FAIL: ") and "2 run(s) the old image passed fail on the new one" in first
    assert all(f in first for f in failing)


@pytest.mark.parametrize("args, problem", [
    (["missing.ihx", "IMAGE"], "missing.ihx: no such file"),
    (["NOTHEX", "IMAGE"], "not an Intel HEX image"),
    (["IMAGE", "IMAGE", "--seeds", "5..1"], "--seeds"),
    (["IMAGE", "IMAGE", "--max-slowdown", "0"], "--max-slowdown"),
    (["IMAGE", "IMAGE", "--scenario", "nope.yaml"], "--scenario nope.yaml: no such file"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, args, problem):
    not_hex = tmp_path / "x.ihx"
    not_hex.write_text("this is not a hex file\n")
    argv = ["compare", *[str(IMAGE) if a == "IMAGE" else str(not_hex) if a == "NOTHEX" else a for a in args],
            "--out", str(tmp_path / "cmp")]
    assert rig_main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert problem in err and len(err.splitlines()) == 1 and "Traceback" not in err
