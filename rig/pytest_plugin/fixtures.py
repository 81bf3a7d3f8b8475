"""The plugin's runs and fixtures: ``rig_run`` (one method of a scenario file, run and judged as `rig run`
and `rig check --golden` would) and ``rig_board`` (an open board), and the run that the scenario items of
rig/pytest_plugin/hooks.py make.

Importing this module is cheap: the rig's modules are imported when a run or a board is asked for.
"""

from __future__ import annotations

import dataclasses
import os
import sys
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

    def __repr__(self) -> str:  # a test's assertion message shows this, not every verdict and the whole summary
        state = "ok" if self.ok else f"FAILED {', '.join(self.failed) or '; '.join(self.errors)[:120]}"
        steps = f", {self.summary['steps']} steps" if self.summary.get("steps") is not None else ""
        return f"<RigRun {self.scenario} [{self.method}]: {state}{steps}, log {self.log_path}>"

    @property
    def evaluation_path(self) -> list[tuple[int, int]] | None:
        """The last greedy evaluation's path, (row, col) cells from the start (read from the log), or None."""
        if self.log_path is None:
            return None
        from rig.log import channels as M
        from rig.log import read_log
        d = read_log(self.log_path)
        evals, maps = d.data(M.EVALUATION.topic), d.data(M.WORLD_MAP.topic)
        if not evals or not maps:
            return None
        width = maps[0]["width"]
        return [divmod(cell, width) for cell in evals[-1]["path"]]


def rig_options(config) -> dict[str, Any]:
    get = config.getoption
    return {"image": get("rig_image"), "port": get("rig_port"), "baud": get("rig_baud"),
            "golden": get("rig_golden"), "log_dir": get("rig_log_dir")}


def load_with_overrides(path: str | os.PathLike, image: str | os.PathLike | None = None,
                        overrides: dict[str, Any] | None = None, where: str | None = None):
    """The scenario of a file, with dotted-key overrides applied to its YAML and another firmware image. An error
    is placed where the user wrote the thing: in an overridden field at ``where`` (the rig_run call), in any
    other at its line of the scenario file (not of the re-dumped text the overrides were applied to)."""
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
        try:
            sc = parse_scenario(yaml.safe_dump(doc, sort_keys=False), str(path), path.parent)
        except ScenarioError as e:
            raise _placed(e, path, overrides, where) from None
    else:
        sc = load_scenario(path)
    if image is not None:
        sc = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, firmware=Path(image).resolve()))
    return sc


def _placed(e, path: Path, overrides: dict[str, Any], where: str | None):
    """A ScenarioError of the re-dumped text (``FILE:LINE: FIELD: problem``) placed in the user's files."""
    import re

    import yaml

    from rig.world.scenario import ScenarioError
    m = re.match(r"^(.*?):(\d+): (\S+?): (.*)$", str(e))
    if m is None:
        return e
    field, problem = m.group(3), m.group(4)
    for key in overrides:
        if field == key or field.startswith(key + ".") or field.startswith(key + "[") or key.startswith(field + "."):
            return ScenarioError(f"{where or path}: overrides[{key!r}]: {field}: {problem}")
    line = None
    try:   # the field's line in the file as written
        node = yaml.compose(path.read_text())
        for part in re.findall(r"[^.\[\]]+", field):
            if isinstance(node, yaml.MappingNode):
                node = next(v for k, v in node.value if k.value == part)
            elif isinstance(node, yaml.SequenceNode) and part.isdigit():
                node = node.value[int(part)]
            else:
                break
        line = node.start_mark.line + 1
    except (StopIteration, IndexError, OSError, yaml.YAMLError, AttributeError):
        pass
    return ScenarioError(f"{path}:{line if line is not None else 1}: {field}: {problem}")


def run_log_path(out_dir: str | os.PathLike, sc, method: str) -> Path:
    """Where a run of one method logs: named like `rig run`'s logs."""
    from rig.run.runfiles import output_paths
    return output_paths(Path(out_dir) / f"{sc.name}.mcap", method, len(sc.learning.methods) > 1)


def record_golden_command(sc, golden_dir: str | os.PathLike) -> str:
    """The command that records the golden log(s) of a scenario into golden_dir (quoted for a POSIX shell)."""
    import shlex
    return f"rig record-golden {shlex.quote(str(sc.path))} --golden-dir {shlex.quote(str(golden_dir))}"


def _safe_name(test_id: str) -> str:
    """A test id as a file name: path separators, '::' and brackets become '-' (one per run of them)."""
    import re
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", test_id).strip("-.") or "test"


def log_path_for_test(log_dir: str | os.PathLike, test_id: str, taken: set[Path]) -> Path:
    """--rig-log-dir: a log named by its test id (a second run in one test gets -2, -3, ...)."""
    base = Path(log_dir) / _safe_name(test_id)
    path, n = base.with_name(base.name + ".mcap"), 1
    while path in taken:
        n += 1
        path = base.with_name(f"{base.name}-{n}.mcap")
    taken.add(path)
    return path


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
            run.errors.append(f"no golden log {run.golden}: record it with "
                              f"`{record_golden_command(sc, golden_dir)}`")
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
    overrides=None, golden=None)``; golden is a directory of golden logs (default ``--rig-golden``; False: no
    golden for this call). With --rig-log-dir the log is named by the test's id."""
    o = rig_options(request.config)

    taken: set[Path] = set()

    def run(scenario: str | os.PathLike, method: str | None = None, *, image: str | os.PathLike | None = None,
            seed: int | None = None, overrides: dict[str, Any] | None = None,
            golden: str | os.PathLike | bool | None = None) -> RigRun:
        caller = sys._getframe(1)
        sc = load_with_overrides(scenario, image if image is not None else o["image"], overrides,
                                 where=f"{caller.f_code.co_filename}:{caller.f_lineno}")
        methods = sc.learning.methods
        if method is None:
            if len(methods) != 1:
                raise ValueError(f"{scenario}: a comparison scenario; name one of {', '.join(methods)}")
            method = methods[0]
        elif method not in methods:
            raise ValueError(f"{scenario}: no method {method!r} (it runs {', '.join(methods)})")
        out = (log_path_for_test(o["log_dir"], request.node.nodeid, taken) if o["log_dir"]
               else run_log_path(tmp_path, sc, method))
        if golden is True:
            raise ValueError("rig_run: golden=True: name the directory of golden logs, or False for none")
        golden_dir = None if golden is False else golden if golden is not None else o["golden"]
        result = run_one(sc, method, out, port=o["port"], baud=o["baud"], seed=seed, golden_dir=golden_dir)
        if result.log_path is not None:
            request.node.user_properties.append(("rig_log", str(result.log_path)))
        return result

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
