"""The plugin's runs and fixtures: ``rig_run`` (one method of a scenario file, run and judged as `rig run`
and `rig check --golden` would) and ``rig_board`` (an open board), and the run that the scenario items of
rig/pytest_plugin/hooks.py make.

Importing this module is cheap: the rig's modules are imported when a run or a board is asked for.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest


@dataclasses.dataclass
class RigRun:
    """One method of a scenario, run: what `rig run` and `rig check --golden` would say."""

    scenario: str
    method: str
    verdicts: list  # rig.judge.judge.Verdict (name, state, detail) of each expectation, as the runner judged them
    log_path: Path | None
    summary: dict
    report: Any = None  # rig.judge.check report against the golden log, when one was given
    golden: Path | None = None
    # What fails it besides an expectation, one line each: an input or link error (`rig run` exits 2), and
    # with a golden: a truncated log, rig check disagreeing with the run, the first divergence.
    errors: list[str] = dataclasses.field(default_factory=list)

    @property
    def failed(self) -> list[str]:
        return [v.name for v in self.verdicts if not v.ok]

    @property
    def problems(self) -> list[str]:
        return [f"FAILED {v.name}: {v.detail}" for v in self.verdicts if not v.ok] + self.errors

    @property
    def ok(self) -> bool:
        """`rig run` exits 0 (and, with a golden, `rig check --golden` agrees and finds no divergence)."""
        return not self.problems


def rig_options(config) -> dict[str, Any]:
    get = config.getoption
    return {"image": get("rig_image"), "port": get("rig_port"), "baud": get("rig_baud"),
            "golden": get("rig_golden"), "log_dir": get("rig_log_dir")}


def load_with_overrides(path: str | os.PathLike, image: str | os.PathLike | None = None,
                        overrides: dict[str, Any] | None = None):
    """The scenario of a file, with dotted-key overrides applied to its YAML and another firmware image."""
    from rig.world.scenario import ScenarioError, load_scenario, parse_scenario
    path = Path(path)
    if overrides:
        import yaml
        doc = yaml.safe_load(path.read_text())
        for dotted, value in overrides.items():
            node = doc
            *parents, leaf = dotted.split(".")
            for key in parents:
                node = node.setdefault(key, {})
                if not isinstance(node, dict):
                    raise ScenarioError(f"{path}:1: {dotted}: {key} is not a mapping")
            node[leaf] = value
        sc = parse_scenario(yaml.safe_dump(doc, sort_keys=False), str(path), path.parent)
    else:
        sc = load_scenario(path)
    if image is not None:
        sc = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, firmware=Path(image).resolve()))
    return sc


def run_log_path(out_dir: str | os.PathLike, sc, method: str) -> Path:
    """Where a run of one method logs: named like `rig run`'s logs."""
    from rig.run.runfiles import output_paths
    return output_paths(Path(out_dir) / f"{sc.name}.mcap", method, len(sc.learning.methods) > 1)


def run_one(sc, method: str, out: Path, *, port: str | None = None, baud: int | None = None,
            seed: int | None = None, golden_dir: str | os.PathLike | None = None) -> RigRun:
    """Run one method of a scenario as `rig run` does and judge it as the items do."""
    from rig.errors import RigError
    from rig.judge.check import check_log
    from rig.judge.golden import golden_path
    from rig.run import RunOptions, run_scenario

    try:
        res = run_scenario(sc, method, RunOptions(out=out, port=port, baud=baud, seed=seed))
    except RigError as e:  # `rig run` exits 2
        return RigRun(sc.name, method, [], None, {}, errors=[f"rig run: {e}"])
    run = RigRun(sc.name, method, list(res.expectations), res.log_path, res.summary)
    if golden_dir is not None and res.log_path is not None:
        run.golden = golden_path(sc.name, method, len(sc.learning.methods) > 1, Path(golden_dir))
        if not run.golden.exists():
            run.errors.append(f"no golden log {run.golden}: record it with `rig record-golden`")
            return run
        run.report = report = check_log(res.log_path, golden=run.golden, validate=False)
        if report.truncated:
            run.errors.append("the log is truncated")
        run.errors += [f"rig check disagrees with the run: {d}" for d in report.disagreements]
        if set(report.failed) != set(run.failed):
            run.errors.append(f"rig check fails {sorted(report.failed)}, the run failed {sorted(run.failed)}")
        if report.divergence is not None:
            run.errors.append(f"golden {run.golden.name}: {report.divergence}")
    return run


@pytest.fixture
def rig_run(request, tmp_path) -> Callable[..., RigRun]:
    """Run one method of a scenario file: ``rig_run(path, method=None, *, image=None, seed=None,
    overrides=None, golden=None)``; golden is a directory of golden logs (default ``--rig-golden``)."""
    o = rig_options(request.config)

    def run(scenario: str | os.PathLike, method: str | None = None, *, image: str | os.PathLike | None = None,
            seed: int | None = None, overrides: dict[str, Any] | None = None,
            golden: str | os.PathLike | None = None) -> RigRun:
        sc = load_with_overrides(scenario, image if image is not None else o["image"], overrides)
        methods = sc.learning.methods
        if method is None:
            if len(methods) != 1:
                raise ValueError(f"{scenario}: a comparison scenario; name one of {', '.join(methods)}")
            method = methods[0]
        elif method not in methods:
            raise ValueError(f"{scenario}: no method {method!r} (it runs {', '.join(methods)})")
        return run_one(sc, method, run_log_path(o["log_dir"] or tmp_path, sc, method), port=o["port"], baud=o["baud"], seed=seed,
                       golden_dir=golden if golden is not None else o["golden"])

    return run


@pytest.fixture
def rig_board(request) -> Iterator[Callable[..., Any]]:
    """Open a board: ``rig_board(image=None, *, eeprom=None, seed=0)`` -> RobotLink, BOOT already read. The
    emulated board runs ``image`` (default ``--rig-image``); with ``--rig-port`` it is the real board."""
    from rig.board.link import RobotLink, emu_url, open_port
    from rig.board.protocol import DEFAULT_BAUD
    o = rig_options(request.config)
    links: list[RobotLink] = []

    def open_board(image: str | os.PathLike | None = None, *, eeprom: str | os.PathLike | None = None,
                   seed: int = 0) -> RobotLink:
        if o["port"]:
            link = RobotLink(open_port(o["port"], o["baud"] or DEFAULT_BAUD))
            links.append(link)
            return link
        image = image if image is not None else o["image"]
        if image is None:
            raise ValueError("rig_board: no firmware image (pass one, or --rig-image)")
        link = RobotLink(open_port(emu_url(Path(image).resolve(), eeprom, seed), DEFAULT_BAUD))
        links.append(link)
        link.wait_boot()
        return link

    yield open_board
    for link in links:
        link.close()
