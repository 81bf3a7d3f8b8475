"""Sweep files (YAML, docs/paper-reproduction.md): which scenarios, methods, learning variants, seeds and
firmware images a `rig bench` runs, validated like scenarios (errors name file, line and field). How a
sweep expands into runs, each exactly a `rig run --seed` of its derived scenario file: docs/paper-reproduction.md.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import Any

import yaml

from rig.board import protocol as P
from rig.world.scenario import (
    LEARNING_PARAMS,
    Scenario,
    ScenarioError,
    _Doc,
    _Section,
    load_scenario,
    method_list,
    parse_scenario,
    read_source,
)

BASE_VARIANT = "base"  # the variant without overrides
SCENARIO_FIRMWARE = "scenario"  # the firmware name of a sweep that names no images: each scenario's own
TOP = ("scenarios", "mazes", "methods", "variants", "seeds", "firmwares", "episodes", "timeout_s")
DEFAULT_TIMEOUT_S = 900.0  # wall seconds one run may take before it becomes an error row
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")  # names that are safe in file names and CSV cells
_SEED_RANGE = re.compile(r"^\s*(\d+)\s*\.\.\s*(\d+)\s*$")


class SweepError(ScenarioError):
    """A malformed sweep file: ``str(e)`` is one line, ``FILE:LINE: FIELD: problem`` (exit code 2)."""


@dataclass(frozen=True)
class Variant:
    name: str
    common: dict[str, Any]  # learning overrides for every method
    per_method: dict[str, dict[str, Any]]  # learning overrides for one method only

    def for_method(self, method: str) -> dict[str, Any]:
        return {**self.common, **self.per_method.get(method, {})}


@dataclass(frozen=True)
class RunKey:
    """What identifies one run of a sweep (one row of results.csv)."""
    scenario: str  # the scenario's name
    method: str
    variant: str
    firmware: str
    seed: int

    def stem(self) -> str:
        return f"{self.scenario}-{self.method}-{self.variant}-{self.firmware}-s{self.seed}"


@dataclass(frozen=True)
class Job:
    """One run, as plain data (sent to a pool process or a Dask worker, which rebuilds the scenario)."""
    key: RunKey
    scenario_path: str
    source: Scenario  # the scenario as listed (a file's, or a generated maze's: rig/world/mazes.py)
    overrides: dict[str, Any]  # learning overrides of the variant for this method
    firmware_path: str | None  # None: the scenario's own image
    episodes: int | None  # the sweep's cap on learning episodes
    timeout_s: float

    def scenario(self) -> Scenario:
        return derive_scenario(self.source, self.key.method, self.overrides,
                               Path(self.firmware_path) if self.firmware_path else None, self.episodes)


@dataclass(frozen=True)
class Sweep:
    path: Path
    text: str
    scenarios: tuple[Path, ...]
    scenario_names: tuple[str, ...]
    loaded: tuple[Scenario, ...]  # the scenarios themselves, listed files first, then the generated mazes
    methods: tuple[str, ...]
    variants: tuple[Variant, ...]
    seeds: tuple[int, ...]
    firmwares: tuple[tuple[str, Path | None], ...]  # (name, image); one (SCENARIO_FIRMWARE, None) by default
    episodes: int | None  # cap on each run's learning episodes (None: each scenario's run.episodes)
    timeout_s: float

    def jobs(self) -> list[Job]:
        """Every run, in the canonical order of results.csv."""
        scenarios = zip(self.scenarios, self.scenario_names, self.loaded, strict=True)
        return [Job(RunKey(sc_name, method, v.name, fw_name, seed), str(sc_path), sc, v.for_method(method),
                    str(fw_path) if fw_path else None, self.episodes, self.timeout_s)
                for (sc_path, sc_name, sc), method, v, (fw_name, fw_path), seed
                in product(scenarios, self.methods, self.variants, self.firmwares, self.seeds)]


def derived_text(sc: Scenario, method: str, overrides: dict[str, Any], firmware: str | None,
                 episodes: int | None = None) -> str:
    """The scenario file of one run: one method, its own overrides folded in, the variant's on top, the
    firmware image named `firmware` (as written: relative to the directory the text is parsed in), and at
    most `episodes` learning episodes. The cap only cuts a run short: the runs are deterministic, so a run
    that converges within the cap converges at the same episode and step as without it."""
    d = yaml.safe_load(sc.text)
    learning = dict(d.get("learning") or {})
    learning.pop("methods", None)
    own = learning.get(method) if isinstance(learning.get(method), dict) else {}
    for m in P.METHOD_NAMES:
        learning.pop(m, None)
    learning["method"] = method
    learning.update(own)
    learning.update(overrides)
    d["learning"] = learning
    if firmware is not None:
        d.setdefault("robot", {})["firmware"] = firmware
    if episodes is not None and episodes < sc.run.episodes:
        run = d["run"]
        run["episodes"] = episodes
        run["evaluate_every"] = min(run["evaluate_every"], episodes)
        cycles = [c for c in run.get("battery", {}).get("cycle_at_episodes", []) if c <= episodes]
        if "battery" in run and "cycle_at_episodes" in run["battery"]:
            run["battery"]["cycle_at_episodes"] = cycles
        expect = d.get("expect") or {}
        if expect.get("converged_within", 0) > episodes:
            expect["converged_within"] = episodes
    return yaml.safe_dump(d, sort_keys=False)


def derive_scenario(sc: Scenario, method: str, overrides: dict[str, Any], firmware: Path | None,
                    episodes: int | None = None) -> Scenario:
    fw = str(firmware.resolve()) if firmware is not None else None
    return parse_scenario(derived_text(sc, method, overrides, fw, episodes), str(sc.path), sc.path.parent)


def _problem(e: ScenarioError) -> str:
    """A scenario error without its FILE:LINE: prefix (the sweep names its own place)."""
    return re.sub(r"^.*?:\d+: ", "", str(e), count=1)


def parse_seeds(text: str) -> tuple[int, ...]:
    """`FIRST..LAST` or `A,B,C` (the command line's --seeds); raises ValueError with the problem."""
    m = _SEED_RANGE.match(text)
    if m:
        lo, hi = int(m[1]), int(m[2])
        if lo > hi:
            raise ValueError(f"{text!r}: the first seed is larger than the last")
        seeds = tuple(range(lo, hi + 1))
    else:
        try:
            seeds = tuple(int(x) for x in text.split(","))
        except ValueError:
            raise ValueError(f"{text!r}: expected FIRST..LAST or A,B,C") from None
    if len(set(seeds)) != len(seeds) or not all(map(P.seed_in_range, seeds)):
        raise ValueError(f"{text!r}: seeds must be distinct, in 0..{P.SEED_MAX}")
    return seeds


def _seeds(doc: _Doc, v: Any) -> tuple[int, ...]:
    if isinstance(v, str):
        m = _SEED_RANGE.match(v)
        if not m:
            raise doc.error("seeds", f"expected FIRST..LAST or a list of integers, got {v!r}")
        lo, hi = int(m[1]), int(m[2])
        if lo > hi:
            raise doc.error("seeds", f"{v!r}: the first seed is larger than the last")
        seeds = list(range(lo, hi + 1))
    elif isinstance(v, list) and v:
        for i, s in enumerate(v):
            if isinstance(s, bool) or not isinstance(s, int):
                raise doc.error(f"seeds[{i}]", f"expected an integer seed, got {s!r}")
        seeds = list(v)
        if len(set(seeds)) != len(seeds):
            raise doc.error("seeds", "seeds must be distinct")
    else:
        raise doc.error("seeds", f"expected FIRST..LAST or a non-empty list of integers, got {v!r}")
    for s in seeds:
        if not P.seed_in_range(s):
            raise doc.error("seeds", f"seed {s} is outside 0..{P.SEED_MAX}")
    return tuple(seeds)


def _name(doc: _Doc, path: str, name: Any, what: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise doc.error(path, f"{name!r} cannot name a {what} (letters, digits, _ . + -)")
    return name


def _variants(doc: _Doc, top: _Section, methods: tuple[str, ...]) -> tuple[Variant, ...]:
    if not top.has("variants"):
        return (Variant(BASE_VARIANT, {}, {}),)
    raw = top.raw("variants")
    if not isinstance(raw, dict) or not raw:
        raise doc.error("variants", "expected a mapping of variant names to learning overrides")
    known = (*(k for k in LEARNING_PARAMS if k != "seed"), *P.METHOD_NAMES)
    out = []
    for name, body in raw.items():
        path = f"variants.{name}"
        _name(doc, path, name, "variant")
        s = _Section(doc, body, path, known, required=False)
        if name == BASE_VARIANT and s.value:
            raise doc.error(path, f"the variant {BASE_VARIANT!r} is the scenario as it is: no overrides")
        common = {k: v for k, v in s.value.items() if k not in P.METHOD_NAMES}
        per_method = {}
        for m in P.METHOD_NAMES:
            if s.has(m):
                if m not in methods:
                    raise doc.error(s.sub(m), f"overrides for {m}, which this sweep does not run")
                sub = _Section(doc, s.raw(m), s.sub(m), tuple(k for k in known if k not in P.METHOD_NAMES))
                per_method[m] = dict(sub.value)
        out.append(Variant(name, common, per_method))
    return tuple(out)


def parse_sweep(text: str, filename: str = "<sweep>", base_dir: Path | None = None) -> Sweep:
    doc = _Doc(filename, text)
    top = _Section(doc, doc.root, "", TOP)
    base = base_dir if base_dir is not None else Path(filename).parent
    # scenarios
    scs = top.raw("scenarios", [] if top.has("mazes") else ...)
    if not isinstance(scs, list) or not (scs or top.has("mazes")):
        raise doc.error("scenarios", "expected a non-empty list of scenario files (relative to the sweep file)")
    paths, names, loaded = [], [], []
    for i, p in enumerate(scs):
        where = f"scenarios[{i}]"
        if not isinstance(p, str):
            raise doc.error(where, f"expected a scenario file name, got {p!r}")
        sp = base / p
        try:
            sc = load_scenario(sp)
        except ScenarioError as e:
            raise doc.error(where, f"{p}: {str(e)}") from None
        if sc.name in names:
            raise doc.error(where, f"{p}: a second scenario named {sc.name!r} (names label the results)")
        paths.append(sp)
        names.append(sc.name)
        loaded.append(sc)
    if top.has("mazes"):  # generated mazes (rig/world/mazes.py), after the files
        from rig.world.mazes import SWEEP_FIELDS, sweep_scenarios
        for sc in sweep_scenarios(top.section("mazes", SWEEP_FIELDS), base, filename):
            if sc.name in names:
                raise doc.error("mazes", f"a second scenario named {sc.name!r} (names label the results)")
            paths.append(sc.path)
            names.append(sc.name)
            loaded.append(sc)
    # methods
    methods = method_list(doc, "methods", top.raw("methods"))
    variants = _variants(doc, top, methods)
    seeds = _seeds(doc, top.raw("seeds"))
    # firmwares
    firmwares: list[tuple[str, Path | None]] = [(SCENARIO_FIRMWARE, None)]
    if top.has("firmwares"):
        fws = top.raw("firmwares")
        if not isinstance(fws, dict) or not fws:
            raise doc.error("firmwares", "expected a mapping of names to firmware images (.ihx)")
        firmwares = []
        from rig.run.runner import RigInputError, firmware_info
        for name, p in fws.items():
            where = f"firmwares.{name}"
            _name(doc, where, name, "firmware")
            if not isinstance(p, str):
                raise doc.error(where, f"expected an image file name, got {p!r}")
            fp = base / p
            try:
                firmware_info(fp)
            except RigInputError as e:
                raise doc.error(where, str(e)) from None
            firmwares.append((name, fp))
    timeout = top.num("timeout_s", DEFAULT_TIMEOUT_S, lo=1, hi=86_400)
    episodes = top.int("episodes", None, lo=1, hi=100_000)
    for sc in loaded:
        if sc.robot.eeprom != "fresh":
            raise doc.error("scenarios", f"{sc.name}: robot.eeprom names a file: the runs of a sweep each start "
                            "from a fresh EEPROM (a shared file would carry one run's policy into the next)")
    # every run's scenario must be valid: its errors are the variant's
    for sc in loaded:
        for m in methods:
            for v in variants:
                try:
                    derive_scenario(sc, m, v.for_method(m), None, episodes)
                except ScenarioError as e:
                    where = f"variants.{v.name}" if v.name != BASE_VARIANT or top.has("variants") else "methods"
                    raise doc.error(where, f"{sc.name} [{m}]: {_problem(e)}") from None
    return Sweep(Path(filename), text, tuple(paths), tuple(names), tuple(loaded), methods, variants, seeds, tuple(firmwares),
                 episodes, timeout)


def load_sweep(path: str | Path) -> Sweep:
    p = Path(path)
    text = read_source(p, "sweep", SweepError)
    try:
        return parse_sweep(text, str(p), p.parent)
    except SweepError:
        raise
    except ScenarioError as e:  # raised through the shared YAML reader: same one-line form
        raise SweepError(str(e)) from None
