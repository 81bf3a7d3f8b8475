"""The plugin in a user's own project (issue 25, part 5): `rig record-golden --golden-dir DIR` and the
missing-golden message that gives that exact command, --rig-log-dir naming each log by its test id,
rig_run(golden=False), a short RigRun repr and the evaluation path, the JUnit classname and rig_log property,
and an override error placed at the user's line."""

from __future__ import annotations

import shlex
import xml.etree.ElementTree as ET

from rig.cli import main as rig_main
from rig.pytest_plugin.hooks import junit_classname
from tests.rig.pytest_plugin.test_pytest_plugin import IMAGE, _user_dir, pytestmark  # noqa: F401

pytest_plugins = ["pytester"]


def test_missing_golden_message_is_the_command_that_records_it(pytester, capsys):
    d = _user_dir(pytester, good={})
    golden = pytester.path / "my_golden"
    result = pytester.runpytest("-p", "no:xdist", str(d), "--rig-golden", str(golden))
    result.assert_outcomes(failed=1)
    line = next(ln for ln in result.stdout.lines if "record it with `" in ln)
    command = line.split("`")[1]
    assert command == f"rig record-golden {shlex.quote(str(d / 'good.yaml'))} --golden-dir {shlex.quote(str(golden))}"
    # the command, as given, records into the user's directory; then the item passes
    assert rig_main(shlex.split(command)[1:]) == 0
    assert (golden / "good.mcap").exists()
    capsys.readouterr()
    pytester.runpytest("-p", "no:xdist", str(d), "--rig-golden", str(golden)).assert_outcomes(passed=1)


def test_log_dir_names_logs_by_test_id_junit_classname_and_rig_log(pytester):
    d = _user_dir(pytester, good={})
    logs = pytester.path / "logs"
    pytester.makepyfile(test_mine=f"""
        import pytest

        @pytest.mark.parametrize("seed", [1, 2])
        def test_seeds(rig_run, seed):
            run = rig_run({str(d / "good.yaml")!r}, seed=seed)
            assert run.ok
            assert repr(run).startswith("<RigRun good [improved]: ok, ") and len(repr(run)) < 200
            path = run.evaluation_path
            assert path[0] == (3, 0) and path[-1] == (0, 3)   # the tiny scenario's S (row 3, col 0) to G (row 0, col 3)

        def test_twice(rig_run):
            a, b = rig_run({str(d / "good.yaml")!r}), rig_run({str(d / "good.yaml")!r})
            assert a.log_path != b.log_path
    """)
    xml = pytester.path / "junit.xml"
    result = pytester.runpytest("-p", "no:xdist", "test_mine.py", str(d), "--rig-log-dir", str(logs),
                                f"--junitxml={xml}")
    result.assert_outcomes(passed=4)
    names = sorted(p.name for p in logs.glob("*.mcap"))
    assert names == ["my_scenarios-good.yaml-improved.mcap", "test_mine.py-test_seeds-1.mcap",
                     "test_mine.py-test_seeds-2.mcap", "test_mine.py-test_twice-2.mcap", "test_mine.py-test_twice.mcap"]
    cases = {tc.get("name"): tc for tc in ET.parse(xml).getroot().iter("testcase")}
    assert cases["improved"].get("classname") == "my_scenarios.good"
    for name in ("improved", "test_seeds[1]", "test_twice"):
        props = [p.get("value") for p in cases[name].iter("property") if p.get("name") == "rig_log"]
        assert props and all(v.endswith(".mcap") for v in props), name


def test_golden_false_skips_the_golden_of_one_call(pytester):
    d = _user_dir(pytester, good={})
    pytester.makepyfile(test_mine=f"""
        def test_no_golden(rig_run):
            run = rig_run({str(d / "good.yaml")!r}, golden=False)
            assert run.ok and run.report is None and run.golden is None
    """)
    pytester.runpytest("-p", "no:xdist", "test_mine.py", "--rig-golden",
                       str(pytester.path / "none")).assert_outcomes(passed=1)


def test_an_override_error_names_the_users_line(pytester):
    d = _user_dir(pytester, good={})
    pytester.makepyfile(test_mine=f"""
        import pytest
        from rig.world.scenario import ScenarioError

        def test_bad(rig_run):
            with pytest.raises(ScenarioError) as e:
                rig_run({str(d / "good.yaml")!r}, overrides={{"run.episodes": "many"}})
            assert str(e.value).startswith(__file__ + ":6: overrides['run.episodes']: run.episodes: "), str(e.value)

        def test_other_field(rig_run):
            # the override is fine, but the file's converged_within (60) no longer fits 5 episodes: its own line
            with pytest.raises(ScenarioError) as e:
                rig_run({str(d / "good.yaml")!r}, overrides={{"run.episodes": 5}})
            assert str(e.value).startswith({str(d / "good.yaml")!r} + ":24: expect.converged_within: "), str(e.value)
    """)
    pytester.runpytest("-p", "no:xdist", "test_mine.py").assert_outcomes(passed=2)


def test_junit_classname_drops_the_yaml_suffix():
    assert junit_classname("scenarios/mazes/maze-narrow-gaps.yaml::improved") == "scenarios.mazes.maze-narrow-gaps"
    assert junit_classname("x.yml::simplified") == "x"
