"""The plugin's hooks: the ``--rig-*`` options and scenario YAML files as test items (one per method,
passing exactly when ``rig run`` would exit 0).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from rig.pytest_plugin.fixtures import (
    RigRun,
    load_with_overrides,
    log_path_for_test,
    rig_options,
    run_log_path,
    run_one,
)

SCENARIO_KEYS = frozenset({"world", "robot", "learning"})
MARKER = "rig_scenario"


class RigScenarioFailure(Exception):
    """An item whose run failed; str() is what pytest prints (no traceback)."""


# ---- options, collection --------------------------------------------------------------------------------

def pytest_addoption(parser) -> None:
    g = parser.getgroup("rig", "qrobot-rig scenarios")
    g.addoption("--rig-image", metavar="IHX", help="firmware image for every scenario (default: each "
                "scenario's robot.firmware) and the default of the rig_board fixture")
    g.addoption("--rig-port", metavar="PORT", help="run on a real board at this serial device or pyserial URL")
    g.addoption("--rig-baud", type=int, metavar="BAUD", help="baud rate of --rig-port (default: the scenario's)")
    g.addoption("--rig-golden", metavar="DIR", help="compare every run log with the golden log in DIR")
    g.addoption("--rig-log-dir", metavar="DIR", help="keep the run logs in DIR (default: pytest's tmp dir)")


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", f"{MARKER}: a scenario YAML file run on the board (qrobot-rig)")


def _is_scenario(path: Path) -> bool:
    import yaml
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return isinstance(doc, dict) and SCENARIO_KEYS <= doc.keys()


def pytest_collect_file(file_path: Path, parent):
    if file_path.suffix in (".yaml", ".yml") and _is_scenario(file_path):
        return ScenarioFile.from_parent(parent, path=file_path)
    return None


class ScenarioFile(pytest.File):
    def collect(self) -> Iterator[ScenarioItem]:
        from rig.world.scenario import ScenarioError
        try:
            sc = load_with_overrides(self.path, self.config.getoption("rig_image"))
        except ScenarioError as e:
            raise self.CollectError(str(e)) from None
        for method in sc.learning.methods:
            yield ScenarioItem.from_parent(self, name=method, scenario=sc, method=method)


def junit_classname(nodeid: str) -> str:
    """The JUnit classname of a scenario item: its file's path in dots without the .yaml/.yml suffix (pytest's
    own keeps the suffix, so a CI report shows a class `yaml` in a package named after the file)."""
    import re
    return re.sub(r"\.ya?ml$", "", nodeid.split("::")[0]).replace("/", ".")


def _junit_classname(item) -> None:
    from _pytest.junitxml import xml_key  # what pytest's record_xml_attribute fixture uses
    xml = item.config.stash.get(xml_key, None)
    if xml is not None:
        xml.node_reporter(item.nodeid).add_attribute("classname", junit_classname(item.nodeid))


class ScenarioItem(pytest.Item):
    def __init__(self, *, scenario, method: str, **kw):
        super().__init__(**kw)
        self.scenario = scenario
        self.method = method
        self.add_marker(MARKER)
        self.rig: RigRun | None = None

    def runtest(self) -> None:
        o = rig_options(self.config)
        if o["log_dir"]:   # named by the test id: two items of one scenario never share a file
            out = log_path_for_test(o["log_dir"], self.nodeid, set())
        else:
            out = run_log_path(self.config._tmp_path_factory.mktemp(f"rig-{self.scenario.name}-{self.method}"),
                               self.scenario, self.method)
        _junit_classname(self)
        self.rig = run_one(self.scenario, self.method, out, port=o["port"], baud=o["baud"], golden_dir=o["golden"])
        self.user_properties.append(("rig_log", str(self.rig.log_path)))
        if not self.rig.ok:
            raise RigScenarioFailure("\n".join(self.rig.problems))

    def repr_failure(self, excinfo, style=None):
        if isinstance(excinfo.value, RigScenarioFailure):
            tail = f"\nlog: {self.rig.log_path}" if self.rig and self.rig.log_path else ""
            return f"{self.scenario.name} [{self.method}]:\n{excinfo.value}{tail}"
        return super().repr_failure(excinfo, style=style)

    def reportinfo(self):
        return self.path, None, f"scenario {self.scenario.name} [{self.method}]"


