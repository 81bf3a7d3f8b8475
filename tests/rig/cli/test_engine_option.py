"""`--engine interp|native` on `rig run` and `rig bench`: the emulated board's engine, by the one rule of
emulator/engines.py. On a machine without a C compiler (PATH without one), a native engine asked for by name
is one line and no run, where the interpreter asked for runs (and the default would fall back to it)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from emulator.engines import ENGINE_ENV
from emulator.native import DIRECTORY_ENV
from rig.cli import main

ROOT = Path(__file__).resolve().parents[3]
IMAGE = ROOT / "firmware" / "robot.ihx"
pytestmark = pytest.mark.skipif(not IMAGE.exists(), reason="firmware/robot.ihx not built yet")
NO_COMPILER = "no C compiler (cc or gcc) for the native engine"

TINY = f"""\
name: tiny
world:
  map: |
    ...G
    .#..
    S...
robot:
  firmware: {IMAGE}
learning:
  method: improved
  alpha: 0.5
  gamma: 0.9
  temperature: 0.05
  mu: 0.05
  nu: 0.5
  seed: 5
  shaping: 0.3
run:
  episodes: 4
  step_limit: 40
  evaluate_every: 2
  stop_on_convergence: false
"""


@pytest.fixture
def no_compiler(tmp_path, monkeypatch):
    """A PATH without cc or gcc, no CC, no EMULATOR_ENGINE, an empty translation cache; a tiny scenario."""
    empty = tmp_path / "bin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.delenv(ENGINE_ENV, raising=False)
    monkeypatch.setenv(DIRECTORY_ENV, str(tmp_path / "cache"))
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text(TINY)
    return scenario


def _errors(capsys) -> list[str]:
    return [line for line in capsys.readouterr().err.splitlines() if line.strip()]


def test_rig_run_takes_the_engine_for_its_emulated_board(no_compiler, tmp_path, capsys):
    out = tmp_path / "run.mcap"
    assert main(["run", str(no_compiler), "--out", str(out), "--engine", "native"]) == 2
    errors = _errors(capsys)
    assert len(errors) == 1 and NO_COMPILER in errors[0], errors
    assert not out.exists()
    assert main(["run", str(no_compiler), "--out", str(out), "--engine", "interp"]) == 0
    assert out.exists() and not any("running the interpreter" in line for line in _errors(capsys))


@pytest.mark.parametrize("argv, message", [
    (["--engine", "fast"], "--engine: 'fast': the engine must be one of interp, native"),
    (["--engine", "interp", "--port", "/dev/null"],
     "--engine picks the emulated board's engine; it cannot be used with --port"),
])
@pytest.mark.parametrize("command", ["run", "bench"])
def test_a_bad_engine_option_is_one_line_and_exit_2(no_compiler, tmp_path, capsys, command, argv, message):
    if command == "bench":
        sweep = tmp_path / "sweep.yaml"
        sweep.write_text("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1]\n")
        args = ["bench", str(sweep), "--out", str(tmp_path / "out")]
    else:
        args = ["run", str(no_compiler), "--out", str(tmp_path / "run.mcap")]
    assert main(args + argv) == 2
    errors = _errors(capsys)
    assert len(errors) == 1 and message in errors[0], errors
    assert not (tmp_path / "run.mcap").exists() and not (tmp_path / "out").exists()


def test_rig_bench_runs_every_run_on_the_engine_it_names(no_compiler, tmp_path):
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("scenarios: [tiny.yaml]\nmethods: [improved]\nseeds: [1, 2]\n")
    assert main(["bench", str(sweep), "--out", str(tmp_path / "native"), "--workers", "1",
                 "--engine", "native"]) == 1
    with open(tmp_path / "native" / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and all(NO_COMPILER in r["error"] for r in rows), rows
    assert main(["bench", str(sweep), "--out", str(tmp_path / "interp"), "--workers", "1",
                 "--engine", "interp"]) == 0
    with open(tmp_path / "interp" / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 and not any(r["error"] for r in rows), rows
