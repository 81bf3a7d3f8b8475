"""Issue 23, item 4: honest exit codes from `rig bench`. A sweep whose board cannot be reached exits non-zero
at once; --resume and --report-only check every row of results.csv (rig/bench/results.py) and refuse a
file that is not theirs naming the line; a --scheduler attempt that never started leaves no results.csv
that would block a plain retry."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import pytest

from rig.bench.sweep import load_sweep
from rig.cli import main as rig_main
from tests.support.scenarios import write_scenario

HEADER = ("scenario,method,variant,firmware,seed,converged,episode,learning_steps,robot_time_s,collisions,"
          "eval_path,shortest,max_step_cycles,failed,wall_s,error")


@pytest.fixture
def sweep(tmp_path) -> Path:
    write_scenario(tmp_path, "tiny.yaml", "tiny", rows=("..G", "S.."),
                   run={"episodes": 3, "step_limit": 40, "evaluate_every": 1})
    p = tmp_path / "sweep.yaml"
    p.write_text("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1, 2, 3]\n")
    return p


def row(sweep: Path, i: int, **fields) -> str:
    key = dataclasses.asdict(load_sweep(sweep).jobs()[i].key)
    good = {"converged": "true", "episode": "2", "learning_steps": "30", "robot_time_s": "4.5", "collisions": "0",
            "eval_path": "3", "shortest": "3", "max_step_cycles": "2100", "failed": "", "wall_s": "1.5",
            "error": ""}
    values = {**key, **good, **fields}
    return ",".join(str(values[c]) for c in HEADER.split(","))


def one_line(capsys, argv: list[str], code: int = 2) -> str:
    got = rig_main(argv)
    err = capsys.readouterr().err
    assert got == code, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err.strip()


def test_a_sweep_on_a_board_that_cannot_be_reached_exits_2_at_once(sweep, capsys):
    out = sweep.parent / "out"
    err = one_line(capsys, ["bench", str(sweep), "--out", str(out), "--port", "/dev/null"])
    assert err.startswith("rig bench: --port /dev/null: cannot open /dev/null"), err
    assert not out.exists()


@pytest.mark.parametrize("lines, says", [
    (lambda s: [HEADER, row(s, 0, seed="1x")], "results.csv:2: seed: '1x' is not a whole number"),
    (lambda s: [HEADER, row(s, 0), row(s, 1, seed="70000")], "results.csv:3: seed: 70000 is outside 0..65535"),
    (lambda s: [HEADER, ",".join(row(s, 0).split(",")[:9]), row(s, 1)],
     "results.csv:2: the row has 9 fields, the header 16 (a row cut short, or not this rig's)"),
    (lambda s: [HEADER, row(s, 0, episode="-3")], "results.csv:2: episode: -3 is outside 0.."),
    (lambda s: [HEADER, row(s, 0, robot_time_s="nan")], "results.csv:2: robot_time_s: nan is not a finite number"),
    (lambda s: [HEADER, row(s, 0, converged="maybe")], "results.csv:2: converged: 'maybe' is not true or false"),
    (lambda s: [HEADER, row(s, 0, method="clever")], "results.csv:2: method: 'clever' is not one of"),
    (lambda s: [HEADER, row(s, 0, learning_steps="")], "results.csv:2: learning_steps: '' is not a whole number"),
    (lambda s: ["name,score", "alice,3"], "results.csv:1: not a results table of this rig"),
    (lambda s: [HEADER, row(s, 0, scenario="another")], "holds a run this sweep does not make"),
])
@pytest.mark.parametrize("mode", ["--resume", "--report-only"])
def test_every_row_of_results_csv_is_checked_and_a_bad_one_named(sweep, capsys, lines, says, mode):
    out = sweep.parent / "out"
    out.mkdir()
    results = out / "results.csv"
    results.write_text("\n".join(lines(sweep)) + "\n")
    before = hashlib.sha256(results.read_bytes()).hexdigest()
    err = one_line(capsys, ["bench", str(sweep), "--out", str(out), mode])
    assert says in err, err
    assert hashlib.sha256(results.read_bytes()).hexdigest() == before
    assert sorted(p.name for p in out.iterdir()) == ["results.csv"]


def test_an_error_row_may_leave_its_measurements_empty(sweep, capsys):
    out = sweep.parent / "out"
    out.mkdir()
    error_row = row(sweep, 1, **dict.fromkeys(("converged", "episode", "learning_steps", "robot_time_s",
                                               "collisions", "eval_path", "shortest", "max_step_cycles"), ""),
                    error="LinkError: no answer")
    (out / "results.csv").write_text("\n".join([HEADER, row(sweep, 0), error_row]) + "\n")
    assert rig_main(["bench", str(sweep), "--out", str(out), "--report-only"]) == 1   # an error row: not clean
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 2 and summary["errors"] == 1


def test_a_last_row_cut_short_by_a_killed_sweep_is_left_out_not_kept(sweep, capsys):
    out = sweep.parent / "out"
    out.mkdir()
    cut = row(sweep, 1)[:-12]   # the writer died in the middle of the row: no newline at the end
    (out / "results.csv").write_text("\n".join([HEADER, row(sweep, 0), cut]))
    assert rig_main(["bench", str(sweep), "--out", str(out), "--report-only"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 1 and summary["errors"] == 0


@pytest.mark.parametrize("before", [None, HEADER + "\n"])
def test_a_scheduler_not_reached_leaves_nothing_that_blocks_a_retry(sweep, capsys, before):
    out = sweep.parent / "out"
    if before is not None:   # a header alone (an earlier failed attempt) holds nothing to lose: no --resume needed
        out.mkdir()
        (out / "results.csv").write_text(before)
    err = one_line(capsys, ["bench", str(sweep), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9"])
    assert "--scheduler tcp://127.0.0.1:9: cannot connect" in err and "exists" not in err, err
    if before is None:
        assert not (out / "results.csv").exists() and not (out / "episodes.csv").exists()
