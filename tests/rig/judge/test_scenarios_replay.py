"""Every shipped scenario (scenarios/*.yaml) is a test case: replay it on the emulated board, check its
expectations (as the runner judged them and as `rig check` re-derives them from the new log) and compare the
new log with its golden recording (logs/golden/), through the pytest plugin's rig_run fixture. A deliberately broken firmware, built with SDCC from a
patched copy of firmware/ in a temp dir, must make the replay fail (docs/viewing-and-checks.md)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from rig.judge.golden import shipped_scenarios
from rig.world.scenario import load_scenario
from tests.support.known_failures import KNOWN_FAILING_EXPECTATIONS

ROOT = Path(__file__).resolve().parents[3]
IMAGE = ROOT / "firmware" / "robot.ihx"
GOLDEN_DIR = ROOT / "logs" / "golden"  # named explicitly: found without an editable install
SCENARIOS = shipped_scenarios(ROOT / "scenarios")
needs_image = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
needs_sdcc = pytest.mark.skipif(shutil.which("sdcc") is None, reason="sdcc not installed")
SDCC_BUILD_TIMEOUT_S = 300

# (id, shipped scenario to replay, source file, text to replace, replacement, expectations that must fail).
# A SAVE that writes nothing shows at the power cycles of the battery scenario; a mis-stepping motor on any
# move, so the shortest scenario to run is enough for it.
BROKEN_FIRMWARE = [
    # SAVE answers OK with a slot and a generation but writes nothing: the slot in EEPROM is stale, so the
    # final consistency check fails and the policy is not preserved across a power cycle.
    ("never-saves", "battery-cycles.yaml", "src/policy.c",
     "    slot_gen[policy_slot] = 0; /* being rewritten: invalid until its header page lands */",
     "    return POLICY_OK; /* BROKEN ON PURPOSE (tests/rig/judge/test_scenarios_replay.py): nothing is written */",
     {"final_policy_consistent", "policy_preserved"}),
    # One half-step too many on every straight move: the coils no longer match the action.
    ("mis-steps", "moving-obstacle.yaml", "src/motors.c",
     "    forward_left = (direction & 1) ? STEPS_PER_DIAGONAL : STEPS_PER_CELL;",
     "    forward_left = (direction & 1) ? STEPS_PER_DIAGONAL : STEPS_PER_CELL + 1; /* BROKEN ON PURPOSE */",
     {"motion_matches_actions"}),
]


@needs_image
@pytest.mark.slow
@pytest.mark.parametrize("scenario", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_replay_matches_expectations_and_golden(scenario, rig_run):
    """Through the pytest plugin's rig_run fixture (rig/pytest_plugin/hooks.py): what `pytest scenarios/
    --rig-golden logs/golden` runs, with the known failures allowed."""
    problems = []
    judged: set[str] = set()
    failed_somewhere: set[str] = set()
    known = set(KNOWN_FAILING_EXPECTATIONS)
    for method in load_scenario(scenario).learning.methods:
        # the expectations again from the log (rig check) and the golden (schemas: validated when goldens
        # are recorded and in tests/rig/judge/test_check.py; skipped here, it would double the replay time)
        run = rig_run(scenario, method, golden=GOLDEN_DIR)
        # exactly the known failures (tests/support/known_failures.py) may fail, each only where it does fail today
        unexpected = sorted(set(run.failed) - known)
        if unexpected or run.errors:
            lines = run.report.lines() if run.report is not None else []
            problems.append(f"[{method}] the run failed {unexpected}\n" + "\n".join(run.errors + lines))
        judged |= known & {v.name for v in run.verdicts}
        failed_somewhere |= set(run.failed)
    # A known failure that now holds for every method of the scenario (the simplified method's lighter
    # steps already meet the budget, so one method holding is not enough) must leave known_failures.py.
    gone = judged - failed_somewhere
    if gone:
        problems.append(f"{sorted(gone)} now hold for every method: remove them from tests/support/known_failures.py")
    assert not problems, "\n".join(problems)


def build_patched_firmware(tmp_path: Path, source: str, old: str, new: str) -> Path:
    """Copy firmware/ to tmp_path, apply one text patch, build it with SDCC; the patched image."""
    fw = tmp_path / "firmware"
    shutil.copytree(ROOT / "firmware", fw, ignore=shutil.ignore_patterns("build", "robot.ihx"))
    src = fw / source
    text = src.read_text()
    assert text.count(old) == 1, f"{source}: the line to break is not there once; update BROKEN_FIRMWARE"
    src.write_text(text.replace(old, new))
    # WERROR=: a planted line may leave dead code after it (SDCC warning 126), which --Werror refuses
    p = subprocess.run(["make", "-C", str(fw), "BUILD=build", "WERROR=", "build/robot.ihx"], capture_output=True, text=True,
                       timeout=SDCC_BUILD_TIMEOUT_S)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    return fw / "build" / "robot.ihx"


@needs_image
@needs_sdcc
@pytest.mark.sdcc
@pytest.mark.slow
@pytest.mark.parametrize("name, scenario, source, old, new, failing", BROKEN_FIRMWARE,
                         ids=[b[0] for b in BROKEN_FIRMWARE])
def test_broken_firmware_fails_the_replay(tmp_path, rig_run, name, scenario, source, old, new, failing):
    image = build_patched_firmware(tmp_path, source, old, new)
    # The shipped scenario, its text unchanged, on the broken image (the plugin's image override): the log
    # differs from the golden one only by what the board does.
    run = rig_run(ROOT / "scenarios" / scenario, image=image, golden=GOLDEN_DIR)
    assert not run.ok
    assert failing <= set(run.failed), run.verdicts
    report = run.report
    assert not report.ok
    assert failing <= set(report.failed), report.lines()  # rig check finds it in the log alone
    # and the log departs from the golden one in what the board did, not in its metadata
    assert report.divergence is not None and not report.divergence.channel.startswith("metadata")
    assert any("firmware image differs" in n for n in report.notes)
