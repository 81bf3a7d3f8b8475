"""`rig compare OLD.ihx NEW.ihx`: a firmware A/B gate for CI. The same scenarios and seeds on both images (a
sweep with two firmwares, run through rig/bench/engine.py), then one verdict:

- slower: the paired bootstrap interval (seeds resampled, both images together) of median learning steps
  new/old lies wholly above ``max_slowdown`` (a run that never converges counts as +inf steps, as in `rig bench`);
- a new failure: a run (scenario, seed) the old image passed and the new one fails (an expectation or an error);
- the new image no longer fits the chip's flash (rig/board/mcu.py CODE_SIZE), or one of its steps takes more
  than the 3 ms step budget (rig/board/mcu.py STEP_BUDGET_CYCLES);
any of them fails the gate (exit 1). Outputs: DIR/compare.md (the verdict line first, then the table),
DIR/compare.junit.xml, DIR/results.csv (one row per run, the bench's columns).
"""

from __future__ import annotations

import io
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from rig.bench import report as R
from rig.bench.compare_defaults import DEFAULT_MAX_SLOWDOWN, DEFAULT_METHOD, DEFAULT_SCENARIO, DEFAULT_SEEDS  # noqa: F401
from rig.bench.engine import RESULT_COLUMNS, BenchError, _write_csv_atomic, make_tasks, run_local
from rig.bench.sweep import BASE_VARIANT, Sweep, Variant
from rig.board.mcu import CODE_SIZE, STEP_BUDGET_CYCLES

OLD, NEW = "old", "new"   # the two images' names in results.csv's firmware column
RUN_TIMEOUT_S = 600.0
COMPARE_MD, COMPARE_JUNIT, RESULTS_CSV = "compare.md", "compare.junit.xml", "results.csv"
GITHUB_STEP_SUMMARY = "GITHUB_STEP_SUMMARY"


@dataclass
class ImageFacts:
    path: Path
    size: int          # bytes of code
    top: int | None    # the highest address written
    fits: bool


def image_facts(path: Path) -> ImageFacts:
    """An image's size and whether it fits the flash; BenchError (bad input) for a file that is not an image."""
    from intelhex import IntelHex, IntelHexError
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise BenchError(f"rig compare: {path}: {e.strerror or e}") from None
    try:
        ih = IntelHex(io.StringIO(raw.decode("ascii")))
    except (IntelHexError, UnicodeDecodeError, ValueError) as e:
        raise BenchError(f"rig compare: {path}: not an Intel HEX image ({str(e).splitlines()[0] if str(e) else e})") \
            from None
    if len(ih) == 0:
        raise BenchError(f"rig compare: {path}: an Intel HEX file with no data")
    top = ih.maxaddr()
    return ImageFacts(path, len(ih), top, top is None or top < CODE_SIZE)


def paired_ratio_ci(new: list[float], old: list[float], label: str) -> dict:
    """median(new) / median(old) for runs paired by seed: each resample draws seeds and takes both images' runs
    of them, so an image against itself gives exactly 1 (interval [1, 1])."""
    a, b = np.asarray(new, dtype=float), np.asarray(old, dtype=float)
    if len(a) == 0 or len(a) != len(b):
        return {"ratio": None, "ci": None}
    idx = R._rng(label).integers(0, len(a), size=(R.BOOTSTRAP_RESAMPLES, len(a)))
    with np.errstate(invalid="ignore", divide="ignore"):
        ma, mb = float(np.median(a)), float(np.median(b))
        samples = np.median(a[idx], axis=1) / np.median(b[idx], axis=1)
    samples[np.isinf(samples)] = np.inf   # a resample where the new image's median is not reached: slower
    point = ma / mb if math.isfinite(mb) and mb > 0 else None
    if point is not None and not math.isfinite(ma):
        point = math.inf
    return {"ratio": point, "ci": R._interval(samples)}


@dataclass
class ScenarioVerdict:
    scenario: str
    old_steps: dict
    new_steps: dict
    ratio: dict
    old_passed: int
    new_passed: int
    runs: int
    regressions: list[str]            # "seed N: what failed"
    old_max_cycles: int | None
    new_max_cycles: int | None
    problems: list[str] = field(default_factory=list)


@dataclass
class Comparison:
    old: ImageFacts
    new: ImageFacts
    max_slowdown: float
    seeds: tuple[int, ...]
    method: str
    scenarios: list[ScenarioVerdict]
    wall_s: float
    problems: list[str]   # every reason the gate fails; none = passes

    @property
    def ok(self) -> bool:
        return not self.problems


def _steps(row: dict) -> float:
    return float(row["learning_steps"]) if row["converged"] in ("True", True) else math.inf


def _passed(row: dict) -> bool:
    return not row["error"] and not row["failed"]


def _cycles(rows: list[dict]) -> int | None:
    vals = [int(r["max_step_cycles"]) for r in rows if r.get("max_step_cycles") not in (None, "")]
    return max(vals) if vals else None


def judge(rows: list[dict], scenario: str, max_slowdown: float) -> ScenarioVerdict:
    """The verdict of one scenario from its rows (results.csv's, both images)."""
    by = {(r["firmware"], int(r["seed"])): r for r in rows if r["scenario"] == scenario}
    seeds = sorted({s for _, s in by})
    old = [by[(OLD, s)] for s in seeds if (OLD, s) in by and (NEW, s) in by]
    new = [by[(NEW, s)] for s in seeds if (OLD, s) in by and (NEW, s) in by]
    label = f"compare/{scenario}"
    v = ScenarioVerdict(
        scenario, R.median_ci([_steps(r) for r in old], f"{label}/old"),
        R.median_ci([_steps(r) for r in new], f"{label}/new"),
        paired_ratio_ci([_steps(r) for r in new], [_steps(r) for r in old], label),
        sum(map(_passed, old)), sum(map(_passed, new)), len(old), [], _cycles(old), _cycles(new))
    for o, n in zip(old, new, strict=True):
        if _passed(o) and not _passed(n):
            v.regressions.append(f"seed {n['seed']}: {n['error'] or n['failed']}")
    ci, ratio = v.ratio["ci"], v.ratio["ratio"]
    if ratio is not None and math.isinf(ratio):
        v.problems.append(f"{scenario}: the new image's median run does not converge (the old one's does)")
    elif ci is not None and ci[0] > max_slowdown:
        v.problems.append(f"{scenario}: learns slower: learning steps new/old {ratio:.3f} "
                          f"[{ci[0]:.3f}, {ci[1]:.3f}] lies above {max_slowdown:g}")
    if v.regressions:
        v.problems.append(f"{scenario}: {len(v.regressions)} run(s) the old image passed fail on the new one "
                          f"({'; '.join(v.regressions[:3])}{'; ...' if len(v.regressions) > 3 else ''})")
    if v.new_max_cycles is not None and v.new_max_cycles > STEP_BUDGET_CYCLES:
        v.problems.append(f"{scenario}: a step takes {v.new_max_cycles} machine cycles on the new image, over the "
                          f"{STEP_BUDGET_CYCLES}-cycle (3 ms) budget")
    return v


def compare(old: Path, new: Path, scenarios: list[Path], seeds: tuple[int, ...], out: Path,
            max_slowdown: float = DEFAULT_MAX_SLOWDOWN, method: str = DEFAULT_METHOD,
            workers: int | None = None, progress=None) -> Comparison:
    """Run the paired sweep and judge it; writes DIR/results.csv, compare.md and compare.junit.xml."""
    from rig.world.scenario import load_scenario
    if not max_slowdown > 0 or not math.isfinite(max_slowdown):
        raise BenchError(f"rig compare: --max-slowdown {max_slowdown}: expected a ratio above 0 (e.g. 1.05)")
    if not seeds:
        raise BenchError("rig compare: --seeds: no seed")
    facts_old, facts_new = image_facts(old), image_facts(new)
    if not facts_old.fits:
        raise BenchError(f"rig compare: {old}: the old image does not fit the {CODE_SIZE}-byte flash "
                         f"(code up to {facts_old.top:#06x}): nothing to compare against")
    loaded = [load_scenario(p) for p in scenarios]   # ScenarioError: bad input, file:line
    names = [sc.name for sc in loaded]
    if len(set(names)) != len(names):
        raise BenchError(f"rig compare: --scenario: two files with the scenario name {sorted(names)}")
    out.mkdir(parents=True, exist_ok=True)
    problems: list[str] = []
    t0 = time.monotonic()
    rows: list[dict] = []
    if not facts_new.fits:
        problems.append(f"{new}: does not fit the {CODE_SIZE}-byte flash (code up to {facts_new.top:#06x})")
    else:
        sweep = Sweep(path=Path("<rig compare>"), text="", scenarios=tuple(sc.path for sc in loaded),
                      scenario_names=tuple(names), loaded=tuple(loaded), methods=(method,),
                      variants=(Variant(BASE_VARIANT, {}, {}),), seeds=tuple(seeds),
                      firmwares=((OLD, old), (NEW, new)), episodes=None, timeout_s=RUN_TIMEOUT_S)
        tasks = make_tasks(sweep, keep_logs=False)
        order = {t.key: i for i, t in enumerate(tasks)}
        done = []
        for i, res in enumerate(run_local(tasks, workers or os.cpu_count() or 1), 1):
            done.append(res)
            if progress is not None:
                progress(res, i, len(tasks))
        done.sort(key=lambda r: order[_key(r.row)])
        rows = [{c: _cell(r.row.get(c, "")) for c in RESULT_COLUMNS} for r in done]
        _write_csv_atomic(out / RESULTS_CSV, RESULT_COLUMNS, rows)
    verdicts = [judge(rows, n, max_slowdown) for n in names] if rows else []
    for v in verdicts:
        problems += v.problems
    c = Comparison(facts_old, facts_new, max_slowdown, tuple(seeds), method, verdicts, time.monotonic() - t0, problems)
    md = markdown(c)
    (out / COMPARE_MD).write_text(md)
    summary = os.environ.get(GITHUB_STEP_SUMMARY)
    if summary:
        with open(summary, "a") as f:
            f.write(md + "\n")
    (out / COMPARE_JUNIT).write_bytes(junit(c))
    return c


def _key(row: dict):
    from rig.bench.sweep import RunKey
    return RunKey(row["scenario"], row["method"], row["variant"], row["firmware"], int(row["seed"]))


def _cell(v) -> str:
    return "" if v is None else str(v)


def _num(d: dict, key: str) -> str:
    x = d.get(key)
    if x is None:
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "not reached"
    ci = d.get("ci")
    ci_text = "" if ci is None else f" [{_fmt(ci[0])}, {_fmt(ci[1])}]"
    return f"{_fmt(x)}{ci_text}"


def _fmt(x: float) -> str:
    if math.isinf(x):
        return "inf"
    return f"{x:.3f}" if abs(x) < 10 else f"{x:.0f}"


def verdict_line(c: Comparison) -> str:
    if c.ok:
        return (f"PASS: {c.new.path.name} against {c.old.path.name}: no significant slowdown (limit "
                f"{c.max_slowdown:g}), no new failure, fits the flash and the step budget")
    return f"FAIL: {c.new.path.name} against {c.old.path.name}: " + "; ".join(c.problems)


def markdown(c: Comparison) -> str:
    seeds = f"{c.seeds[0]}..{c.seeds[-1]}" if list(c.seeds) == list(range(c.seeds[0], c.seeds[-1] + 1)) \
        else ",".join(map(str, c.seeds))
    lines = [verdict_line(c), "",
             f"`rig compare {c.old.path} {c.new.path}`: method {c.method}, seeds {seeds}, paired by seed; "
             f"95 % paired bootstrap intervals; {c.wall_s:.0f} s.", "",
             "| scenario | learning steps old | learning steps new | new/old | passed old | passed new | "
             "max step cycles old / new (budget) |",
             "|---|---|---|---|---|---|---|"]
    for v in c.scenarios:
        lines.append(f"| {v.scenario} | {_num(v.old_steps, 'median')} | {_num(v.new_steps, 'median')} | "
                     f"{_num(v.ratio, 'ratio')} | {v.old_passed}/{v.runs} | {v.new_passed}/{v.runs} | "
                     f"{v.old_max_cycles} / {v.new_max_cycles} ({STEP_BUDGET_CYCLES}) |")
    lines += ["", f"| image | code bytes | fits {CODE_SIZE} bytes |", "|---|---|---|",
              f"| old {c.old.path} | {c.old.size} | {'yes' if c.old.fits else 'no'} |",
              f"| new {c.new.path} | {c.new.size} | {'yes' if c.new.fits else 'no'} |"]
    return "\n".join(lines) + "\n"


def junit(c: Comparison) -> bytes:
    """One test case per check (and scenario): a CI system shows which one failed."""
    suite = ET.Element("testsuite", name="rig compare", tests="0", failures="0", time=f"{c.wall_s:.1f}")
    cases: list[tuple[str, str, list[str]]] = [("image", "fits the flash", [p for p in c.problems
                                                                            if "does not fit" in p])]
    for v in c.scenarios:
        slow = [p for p in v.problems if "slower" in p or "does not converge" in p]
        fail = [p for p in v.problems if "fail on the new one" in p]
        budget = [p for p in v.problems if "budget" in p]
        cases += [(v.scenario, "learns as fast", slow), (v.scenario, "no new failure", fail),
                  (v.scenario, "step budget", budget)]
    for classname, name, problems in cases:
        tc = ET.SubElement(suite, "testcase", classname=f"rig.compare.{classname}", name=name)
        if problems:
            ET.SubElement(tc, "failure", message=problems[0]).text = "\n".join(problems)
    suite.set("tests", str(len(cases)))
    suite.set("failures", str(sum(1 for *_, p in cases if p)))
    return ET.tostring(suite, encoding="utf-8", xml_declaration=True)
