"""rig check: expectations re-derived from a recorded log, agreement with the logged verdicts, golden
comparison (first divergence, real-board tolerances), exit codes. Synthetic test logs (tests/support/synthlog.py)."""


import pytest

from rig import log as L
from rig.cli import main as rig_main
from rig.judge import check as C
from rig.judge.judge import State
from rig.log import channels as M
from tests.support.synthlog import write_synthetic_log


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return write_synthetic_log(tmp_path_factory.mktemp("check") / "good.mcap", validate=True)


def verdicts(report):
    return {v.name: v.ok for v in report.expectations}


def test_a_good_log_passes_and_agrees_with_the_logged_verdicts(good, capsys):
    r = C.check_log(good)
    assert r.ok, r.lines()
    assert set(verdicts(r)) == set(r.logged)  # the same expectations, judged alike
    assert rig_main(["check", str(good)]) == 0
    assert capsys.readouterr().out.strip().endswith("PASS")


def test_recomputed_facts_match_the_data(good):
    log = L.read_log(good)
    f = C.judge_log(log, C.scenario_of(log)).facts
    assert f.max_step_cycles == max(a["step_cycles"] for a in log.data(M.ACTION.topic))
    assert f.power_cycles == 1 and f.policy_checks == [(1, True, "")]
    assert f.converged_episode == log.data(M.RUN_SUMMARY.topic)[0]["converged_episode"]
    assert f.coils_observed


@pytest.mark.parametrize("fault, failing", [
    ({"stats_fault_at_episode": 3}, {"eeprom_stats_match"}),
    ({"motor_fault_at_episode": 4}, {"motion_matches_actions"}),
    ({"seed": 1}, {"converged_within", "eval_path"}),  # this seed does not converge in 40 episodes
])
def test_a_broken_run_fails_the_right_expectations(tmp_path, fault, failing, capsys, synthetic_log):
    p = synthetic_log("bad.mcap", **fault)
    r = C.check_log(p)
    assert set(r.failed) == failing
    assert not r.disagreements  # the synthetic rig judged the same way
    assert rig_main(["check", str(p)]) == 1
    out = capsys.readouterr().out
    assert all(f"FAILED {n}" in out for n in failing)


def test_a_wrong_logged_verdict_is_a_disagreement(tmp_path, synthetic_log):
    p = synthetic_log("lie.mcap", lie_about=("eval_path",))
    r = C.check_log(p)
    assert not r.failed and r.disagreements and "eval_path" in r.disagreements[0]
    assert not r.ok


def test_reward_and_mode_faults_are_found_in_the_step_data(good, tmp_path):
    """Rewrite a good log with one wrong reward and one wrong mode: the check finds both."""
    log = L.read_log(good)
    out = tmp_path / "edited.mcap"
    n = 0
    with L.LogWriter(out) as w:
        for name, meta in log.metadata.items():
            w.metadata(name, meta)
        for m in log.messages:
            d = dict(m.data)
            if m.topic == M.ACTION.topic and d["episode"] == 2 and d["step"] == 5:
                d["reward"] += 1
                d["mode"] = 2
                n += 1
            w.message(m.topic, m.log_time, d)
        for a in log.attachments:
            w.attachment(a.name, a.log_time, a.data)
    assert n == 1
    r = C.check_log(out)
    assert {"protocol", "rewards_match_energy"} <= set(r.failed)
    detail = {v.name: v.detail for v in r.expectations}
    assert "episode 2 learn step 5" in detail["rewards_match_energy"]
    assert "mode 2 during learn" in detail["protocol"]


def test_a_final_slot_that_does_not_hold_the_last_table_fails(good, tmp_path):
    log = L.read_log(good)
    out = tmp_path / "slot.mcap"
    with L.LogWriter(out) as w:
        for name, meta in log.metadata.items():
            w.metadata(name, meta)
        for m in log.messages:
            w.message(m.topic, m.log_time, m.data)
        for a in log.attachments:
            data = a.data
            if a.name == "eeprom-end.bin":
                data = bytes(0xFF for _ in data)  # an erased chip: the slot is empty
            w.attachment(a.name, a.log_time, data)
    r = C.check_log(out)
    assert "final_policy_consistent" in r.failed


def test_identical_logs_have_no_divergence(good, tmp_path, capsys, synthetic_log):
    again = synthetic_log("again.mcap")
    assert again.read_bytes() == good.read_bytes()
    assert C.check_log(again, golden=good).divergence is None
    assert rig_main(["check", str(again), "--golden", str(good)]) == 0
    assert "identical" in capsys.readouterr().out


def test_first_divergence_names_channel_step_and_field(good, tmp_path, capsys, synthetic_log):
    broken = synthetic_log("motor.mcap", motor_fault_at_episode=4)
    div = C.check_log(broken, golden=good).divergence
    assert div is not None
    assert (div.channel, div.field, div.where) == (M.MOTORS.topic, "delta_left", "episode 4 learn step 3")
    assert div.golden + 1 == div.actual
    assert rig_main(["check", str(broken), "--golden", str(good)]) == 1
    assert "first divergence: /robot/motors" in capsys.readouterr().out


def test_divergence_is_the_earliest_in_time(good, tmp_path, synthetic_log):
    """Timing noise changes step_cycles from the first ACK on: the divergence is the first /robot/action,
    not a later channel."""
    jitter = synthetic_log("jitter.mcap", step_cycles_jitter=30)
    div = C.check_log(jitter, golden=good).divergence
    assert (div.channel, div.index, div.field) == (M.ACTION.topic, 1, "step_cycles")


def test_real_board_logs_are_compared_within_timing_tolerances(tmp_path, synthetic_log):
    golden = synthetic_log("real.mcap", board="real")
    noisy = synthetic_log("noisy.mcap", board="real", step_cycles_jitter=30)
    r = C.check_log(noisy, golden=golden)
    assert r.divergence is None and r.golden_tolerant
    # ... but not beyond them, and a behaviour change is still a divergence
    far = synthetic_log("far.mcap", board="real", step_cycles_jitter=1000)
    assert C.check_log(far, golden=golden).divergence.field == "step_cycles"
    broken = synthetic_log("broken.mcap", board="real", stats_fault_at_episode=3)
    assert C.check_log(broken, golden=golden).divergence.channel == M.EEPROM_STATS.topic


def test_within_tolerance_rule():
    assert C._within("step_cycles", 2000, 2100)
    assert not C._within("step_cycles", 2000, 2300)
    assert C._within("duration_s", 1.0, 1.2)
    assert not C._within("duration_s", 10.0, 12.0)
    assert C._within("log_time", 10_000_000_000, 10_900_000_000)


def test_a_golden_of_another_scenario_diverges_in_the_metadata(good, tmp_path, synthetic_log):
    from tests.support.synthlog import SCENARIO_TEXT
    other = synthetic_log("o.mcap", scenario_text=SCENARIO_TEXT.replace("(no board)", "(no board, edited)"))
    div = C.check_log(other, golden=good).divergence
    assert div.channel == "metadata scenario" and div.field in ("sha256", "text")


def test_version_metadata_is_ignored(good, tmp_path):
    log = L.read_log(good)
    out = tmp_path / "v.mcap"
    with L.LogWriter(out) as w:
        for name, meta in log.metadata.items():
            w.metadata(name, dict(meta, python="9.9") if name == L.META_VERSIONS else meta)
        for m in log.messages:
            w.message(m.topic, m.log_time, m.data)
        for a in log.attachments:
            w.attachment(a.name, a.log_time, a.data)
    assert C.check_log(out, golden=good).divergence is None


def test_truncated_log_fails_without_traceback(good, tmp_path, capsys):
    raw = good.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[: len(raw) * 2 // 3])
    r = C.check_log(cut)
    assert r.truncated and not r.ok
    assert rig_main(["check", str(cut)]) == 1


@pytest.mark.parametrize("content", [None, b"garbage", b""])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, good, content):
    bad = tmp_path / "bad.mcap"
    if content is not None:
        bad.write_bytes(content)
    assert rig_main(["check", str(bad)]) == 2
    assert rig_main(["check", str(good), "--golden", str(bad)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all("bad.mcap" in e for e in err)


def test_a_log_without_scenario_metadata_is_bad_input(tmp_path, capsys):
    p = tmp_path / "noscenario.mcap"
    with L.LogWriter(p) as w:
        w.message(M.WORLD_MAP.topic, 0, {"width": 2, "height": 1, "start": [0, 0], "goal": [0, 1], "start_cell": 0,
                                    "goal_cell": 1, "obstacles": [], "moving": [], "shortest_path": [0, 1],
                                    "shortest_path_length": 1})
    assert rig_main(["check", str(p)]) == 2
    assert "no scenario text" in capsys.readouterr().err


def test_a_real_board_cannot_show_motor_faults(tmp_path, capsys, synthetic_log):
    """No coil probe on a real board: no_motor_faults is not observable (it neither holds nor fails), and the
    run still passes; the log says ok with a "not observable" detail, which the check reads back as n/a."""
    r = C.check_log(synthetic_log("real.mcap", board="real"))
    verdicts = {v.name: v for v in r.expectations}
    assert verdicts["no_motor_faults"].state is State.NOT_OBSERVABLE and verdicts["no_motor_faults"].ok
    assert "motion_matches_actions" not in verdicts
    assert r.ok and not r.disagreements
    assert rig_main(["check", str(tmp_path / "real.mcap")]) == 0
    assert any(line.startswith("n/a") and "no_motor_faults" in line for line in capsys.readouterr().out.splitlines())
