"""The pytest plugin (rig/pytest_plugin/hooks.py, entry point pytest11 `rig`): in a directory of its own, a user's
scenario files become test items that pass exactly when `rig run` exits 0, a failure names the failed
expectations (and with --rig-golden the first divergence), and the rig_run / rig_board fixtures work.

The inner sessions run in process (pytester.runpytest): the emulator's compiled code is loaded once. pytester
restores sys.modules after each inner session, so the modules that register the emu:// scheme with pyserial
are imported here first (else the inner session's pyserial, with the scheme, would be dropped)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from numba import njit

import emulator.urlhandler.protocol_emu  # noqa: F401 - imported before pytester snapshots sys.modules (see above)
import rig.board.link  # noqa: F401
from emulator.uart import resample
from rig.cli import main as rig_main
from tests.support.scenarios import IMAGE, scenario_yaml

# numba imports some of its own modules on the first load of a compiled function (its target's registries):
# done here, before a pytester snapshot, or an inner session drops them and the next load registers twice
resample(0x55, 10.0, 10.0)
# ... and on its first compilation in the process (boxing, among others): a function that is in the cache here may
# still be compiled afresh inside an inner session (a cold cache, another numba release), so one is compiled now
njit(lambda x: x + 1)(1)

pytest_plugins = ["pytester"]

pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")

# A user's own small scenario (the shipped ones take longer): 4x4, converges in a few episodes.
def tiny(name: str, seed: int = 1, budget: int = 2764) -> str:
    """The scenario's text; its firmware path is relative to the scenario file, as a user's would be."""
    return scenario_yaml(name, ("...G", ".#..", "....", "S..."), firmware="../robot.ihx", learning={"seed": seed},
                         run={"episodes": 60, "step_limit": 60, "evaluate_every": 2},
                         expect={"converged_within": 60, "eval_path": "shortest", "step_cycles_max": budget,
                                 "no_motor_faults": True})


def _user_dir(pytester, **scenarios: dict) -> Path:
    shutil.copyfile(IMAGE, pytester.path / "robot.ihx")
    d = pytester.mkdir("my_scenarios")
    for file, fields in scenarios.items():
        (d / f"{file}.yaml").write_text(tiny(file, **fields))
    (d / "not-a-scenario.yaml").write_text("jobs: {build: {runs-on: x}}\n")  # other YAML is left alone
    return d


def test_scenario_files_are_items_that_pass_exactly_when_rig_run_exits_0(pytester, capsys):
    d = _user_dir(pytester, good={}, tight={"budget": 100})
    result = pytester.runpytest("-p", "no:xdist", "-p", "no:cacheprovider", str(d))
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    # the failure names the expectation and its detail, not a traceback
    result.stdout.fnmatch_lines(["*tight*[[]improved[]]:*", "*FAILED step_cycles_max: *", "*log: *tight.mcap*"])
    assert "Traceback" not in out
    # the same verdicts as `rig run`
    assert rig_main(["run", str(d / "good.yaml"), "--out", str(pytester.path / "g.mcap")]) == 0
    assert rig_main(["run", str(d / "tight.yaml"), "--out", str(pytester.path / "t.mcap")]) == 1
    capsys.readouterr()


def test_golden_option_names_the_first_divergence(pytester):
    d = _user_dir(pytester, good={})
    golden = pytester.mkdir("golden")
    # record the golden with the plugin's own run, then change the learning seed: same name, other log
    assert rig_main(["run", str(d / "good.yaml"), "--out", str(golden / "good.mcap")]) == 0
    pytester.runpytest("-p", "no:xdist", str(d), "--rig-golden", str(golden)).assert_outcomes(passed=1)
    (d / "good.yaml").write_text(tiny("good", seed=2))
    result = pytester.runpytest("-p", "no:xdist", str(d), "--rig-golden", str(golden))
    result.assert_outcomes(failed=1)
    result.stdout.fnmatch_lines(["*golden good.mcap: first divergence: *"])
    missing = pytester.runpytest("-p", "no:xdist", str(d), "--rig-golden", str(pytester.path / "none"))
    missing.assert_outcomes(failed=1)
    missing.stdout.fnmatch_lines(["*no golden log*record it with `rig record-golden *good.yaml --golden-dir *none`*"])


def test_a_malformed_scenario_is_a_collection_error_naming_file_and_line(pytester):
    d = _user_dir(pytester, bad={"budget": "lots"})
    result = pytester.runpytest("-p", "no:xdist", str(d))
    result.assert_outcomes(errors=1)
    result.stdout.fnmatch_lines(["*bad.yaml:*: expect.step_cycles_max: *"])


def test_fixtures_rig_run_with_overrides_and_rig_board(pytester):
    d = _user_dir(pytester, good={})
    pytester.makepyfile(test_mine=f"""
        from rig.board import protocol as P

        def test_run(rig_run):
            run = rig_run({str(d / "good.yaml")!r}, overrides={{"run.episodes": 2, "expect.converged_within": 1}})
            assert run.summary["episodes"] == 2
            assert not run.ok and "converged_within" in run.failed and run.log_path.exists()
            names = [v.name for v in run.verdicts]
            assert {{"converged_within", "eval_path", "step_cycles_max", "protocol"}} <= set(names)

        def test_board(rig_board):
            link = rig_board()  # --rig-image
            assert link.boots[0].payload[2] == P.RESET_POWER_ON
            assert link.hello().mode == P.MODE_IDLE
    """)
    result = pytester.runpytest("-p", "no:xdist", "test_mine.py", "--rig-image", str(IMAGE))
    result.assert_outcomes(passed=2)
