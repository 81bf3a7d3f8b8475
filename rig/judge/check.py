"""``rig check LOG.mcap [--golden GOLDEN.mcap]``: the run's judge (rig/judge/judge.py, the one the runner fed live)
over a recorded log, and the first divergence from a golden log (docs/viewing-and-checks.md says what is
compared and within which tolerances on a real board). A verdict that differs from the one the rig logged
fails the check. Exit codes: 0 ok, 1 a failed expectation, a disagreement or a divergence, 2 bad input.
"""

from __future__ import annotations

import os
from bisect import bisect_right
from dataclasses import dataclass, field
from itertools import accumulate
from pathlib import Path
from typing import Any

from rig import log as L
from rig.errors import UsageError
from rig.judge.judge import Judge, State, Verdict
from rig.log import channels as M
from rig.world.scenario import Scenario, ScenarioError, load_scenario, parse_scenario

# Real-board comparison: fields that depend on timing, and how far they may drift from the golden log.
TIMING_FIELDS = frozenset({"step_cycles", "max_step_cycles", "duration_s", "t_s", "t_start_s", "robot_time_s",
                           "converged_time_s", "timestamp", "sec", "nsec"})
TIMING_REL_TOL = 0.10  # 10 % of the golden value
TIMING_ABS_TOL = {"step_cycles": 50, "max_step_cycles": 50, "log_time": 250_000_000}  # cycles, ns
TIMING_ABS_TOL_S = 0.25  # seconds fields
SERIAL_TOPICS = tuple(c.topic for c in M.SERIAL)
# Real board: free text that quotes timing figures (the verdict itself, ``ok``, is still compared).
REAL_IGNORED_FIELDS = {M.EXPECTATION.topic: {"detail"}}
VERDICT_MARK = {State.HOLDS: "ok    ", State.FAILS: "FAILED", State.NOT_OBSERVABLE: "n/a   "}
# Metadata that may differ between a log and its golden: host software, where the image and port were, and
# the image itself (what matters is whether the board behaves the same; a different image is noted).
IGNORED_METADATA = {L.META_VERSIONS: None, L.META_FIRMWARE: None, L.META_RUN: {"port"},
                    L.META_SCENARIO: {"path"}}


class CheckError(UsageError):
    """Bad input to a check (exit 2): one line naming the file and the problem."""


# ---- the judge over a log ---------------------------------------------------------------------------------

def scenario_of(log: L.LogData) -> Scenario:
    meta = log.metadata.get(L.META_SCENARIO)
    if not meta or not meta.get("text"):
        raise CheckError(f"{log.path}: no scenario text in the log's metadata (not a rig run log)")
    name = meta.get("path") or "scenario.yaml"
    try:
        return parse_scenario(meta["text"], f"{log.path}[scenario {name}]", Path(name).parent)
    except ScenarioError as e:
        raise CheckError(f"{log.path}: the scenario in its metadata does not parse: {e}") from None


def judge_log(log: L.LogData, sc: Scenario) -> Judge:
    """The run's judge fed the recorded stream, as the runner fed it live."""
    coils = log.metadata.get(L.META_RUN, {}).get("board", "emulated") == "emulated"
    judge = Judge(sc.expect, sc.run.converged_after, coils_observed=coils)
    for m in log.messages:
        judge.feed(m.topic, m.log_time, m.data)
    for a in log.attachments:
        judge.attachment(a.name, a.data)
    return judge


# ---- golden comparison -----------------------------------------------------------------------------------

@dataclass
class Divergence:
    channel: str  # topic, "metadata <name>", "attachment <name>"
    index: int  # message number on that channel (1-based), or byte offset for attachments
    log_time: int | None
    where: str  # "episode 3 learn step 7" or ""
    field: str  # dotted path of the first differing field
    golden: Any
    actual: Any

    def __str__(self) -> str:
        at = f" at {self.where}" if self.where else ""
        t = f" (t={self.log_time / 1e9:.6f} s)" if self.log_time is not None else ""
        return (f"first divergence: {self.channel} message {self.index}{at}{t}: field {self.field}: "
                f"golden {_short(self.golden)}, this log {_short(self.actual)}")


def _short(v: Any, limit: int = 80) -> str:
    s = repr(v)
    return s if len(s) <= limit else s[:limit - 3] + "..."


def _where(d: Any) -> str:
    if not isinstance(d, dict) or "episode" not in d:
        return ""
    return " ".join([f"episode {d['episode']}", *([str(d["phase"])] if "phase" in d else []),
                     *([f"step {d['step']}"] if "step" in d else [])])


def _within(key: str, a: Any, b: Any) -> bool:
    if not isinstance(a, int | float) or not isinstance(b, int | float) or isinstance(a, bool) or isinstance(b, bool):
        return a == b
    abs_tol = TIMING_ABS_TOL.get(key, TIMING_ABS_TOL_S if key.endswith("_s") else 0)
    return abs(a - b) <= max(abs_tol, TIMING_REL_TOL * abs(a))


def _first_difference(golden: Any, actual: Any, path: str, tolerant: bool) -> tuple[str, Any, Any] | None:
    """The first differing field (dotted path, sorted keys) or None."""
    if isinstance(golden, dict) and isinstance(actual, dict):
        for k in sorted(set(golden) | set(actual)):
            sub = f"{path}.{k}" if path else k
            if k not in golden or k not in actual:
                return sub, golden.get(k, "<missing>"), actual.get(k, "<missing>")
            if tolerant and k in TIMING_FIELDS:
                if isinstance(golden[k], dict) or isinstance(actual[k], dict):
                    if all(_within(k, golden[k].get(x), actual[k].get(x)) for x in golden[k]):
                        continue
                elif _within(k, golden[k], actual[k]):
                    continue
                return sub, golden[k], actual[k]
            d = _first_difference(golden[k], actual[k], sub, tolerant)
            if d:
                return d
        return None
    if isinstance(golden, list) and isinstance(actual, list):
        for i, (g, a) in enumerate(zip(golden, actual, strict=False)):
            d = _first_difference(g, a, f"{path}[{i}]", tolerant)
            if d:
                return d
        if len(golden) != len(actual):
            return f"{path} (length)", len(golden), len(actual)
        return None
    if golden != actual or type(golden) is not type(actual):
        return (path or "(value)"), golden, actual
    return None


def compare_with_golden(log: L.LogData, golden: L.LogData) -> Divergence | None:
    """The earliest (in the log's time) divergence of log from golden, or None."""
    real = "real" in (log.metadata.get(L.META_RUN, {}).get("board"), golden.metadata.get(L.META_RUN, {}).get("board"))
    for name in sorted(set(log.metadata) | set(golden.metadata)):
        ignored = IGNORED_METADATA.get(name, set())
        if ignored is None:
            continue
        ignored = ignored | ({"board"} if real and name == L.META_RUN else set())
        g = {k: v for k, v in golden.metadata.get(name, {}).items() if k not in ignored}
        a = {k: v for k, v in log.metadata.get(name, {}).items() if k not in ignored}
        d = _first_difference(g, a, "", False)
        if d:
            return Divergence(f"metadata {name}", 1, None, "", *d)
    found: list[Divergence] = []
    for topic in L.CHANNELS:
        gm, am = golden.topic(topic), log.topic(topic)
        if real and topic in SERIAL_TOPICS:
            gs, as_ = "".join(m.data["hex"] for m in gm), "".join(m.data["hex"] for m in am)
            if gs != as_:
                i = next((k for k, (x, y) in enumerate(zip(gs, as_, strict=False)) if x != y), min(len(gs), len(as_)))
                i -= i % 2
                # the message of this log that holds the byte (or its last one): its number and time
                n = min(bisect_right(list(accumulate(len(m.data["hex"]) for m in am)), i) + 1, len(am))
                t = am[n - 1].log_time if am else None
                found.append(Divergence(topic, n, t, "", f"byte {i // 2} of the stream",
                                        gs[i:i + 2] or "<end>", as_[i:i + 2] or "<end>"))
            continue
        skip = REAL_IGNORED_FIELDS.get(topic, set()) if real else set()
        for i, (g, a) in enumerate(zip(gm, am, strict=False)):
            gd, ad = g.data, a.data
            if skip:
                gd = {k: v for k, v in gd.items() if k not in skip}
                ad = {k: v for k, v in ad.items() if k not in skip}
            d = _first_difference(gd, ad, "", real)
            if d is None and g.log_time != a.log_time and not (real and _within("log_time", g.log_time, a.log_time)):
                d = ("log_time", g.log_time, a.log_time)
            if d:
                found.append(Divergence(topic, i + 1, a.log_time, _where(a.data), *d))
                break
        else:
            if len(gm) != len(am):
                n = min(len(gm), len(am))
                extra = (am if len(am) > n else gm)[n]
                found.append(Divergence(topic, n + 1, extra.log_time, _where(extra.data), "(message count)",
                                        len(gm), len(am)))
    if found:
        return min(found, key=lambda d: (d.log_time if d.log_time is not None else -1, list(L.CHANNELS).index(d.channel)))
    ga, la = ({a.name: a for a in x.attachments} for x in (golden, log))
    for name in sorted(set(ga) | set(la)):
        if name not in ga or name not in la:
            return Divergence(f"attachment {name}", 0, None, "", "(presence)", name in ga, name in la)
        if ga[name].data != la[name].data:
            x, y = ga[name].data, la[name].data
            off = next((k for k in range(min(len(x), len(y))) if x[k] != y[k]), min(len(x), len(y)))
            return Divergence(f"attachment {name}", off, la[name].log_time, "", f"byte 0x{off:04x}",
                              x[off] if off < len(x) else "<end>", y[off] if off < len(y) else "<end>")
    return None


# ---- the check -------------------------------------------------------------------------------------------

@dataclass
class CheckReport:
    path: str
    scenario: str
    method: str
    board: str
    truncated: bool
    expectations: list[Verdict]
    logged: dict[str, bool]  # the verdicts the rig logged
    disagreements: list[str]
    divergence: Divergence | None = None
    golden_path: str | None = None
    golden_tolerant: bool = False  # a real-board log: timing compared within tolerances
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return (not self.truncated and all(v.ok for v in self.expectations) and not self.disagreements
                and self.divergence is None)

    @property
    def failed(self) -> list[str]:
        return [v.name for v in self.expectations if not v.ok]

    def lines(self) -> list[str]:
        out = [f"{self.path}: scenario {self.scenario} [{self.method}], {self.board} board"]
        if self.truncated:
            out.append("FAILED log_complete: the log is truncated (the run was killed)")
        out += [f"{VERDICT_MARK[v.state]} {v.name}: {v.detail}" for v in self.expectations]
        out += [f"FAILED logged verdict: {d}" for d in self.disagreements]
        out += [f"note: {n}" for n in self.notes]
        if self.golden_path is not None:
            out.append(f"golden {self.golden_path}: " + (("matches within the timing tolerances" if self.golden_tolerant else "identical")
                                                         if self.divergence is None else
                                                         f"DIVERGES, {self.divergence}"))
        out.append("PASS" if self.ok else "FAIL")
        return out


def _read(path: str | os.PathLike, what: str, validate: bool) -> L.LogData:
    p = Path(path)
    if not p.exists():
        raise CheckError(f"{p}: no such {what}")
    try:
        log = L.read_log(p, validate=validate)
    except L.LogError as e:
        raise CheckError(f"{what} {e}") from None
    if not log.data(M.WORLD_MAP.topic):
        raise CheckError(f"{p}: no /world/map message (not a rig run log)")
    return log


def check_log(path: str | os.PathLike, golden: str | os.PathLike | None = None,
              scenario: str | os.PathLike | None = None, validate: bool = True) -> CheckReport:
    """Evaluate a log's expectations (with another scenario file's expectations when given) and compare it
    with a golden log; raises CheckError on bad input. With validate, every message of the log (not of the
    golden, validated when it was recorded) is checked against its schema."""
    log = _read(path, "log", validate)
    if scenario is not None:
        try:
            sc = load_scenario(scenario)
        except ScenarioError as e:
            raise CheckError(str(e)) from None
    else:
        sc = scenario_of(log)
    expectations = judge_log(log, sc).verdicts()
    logged = {d["name"]: d["ok"] for d in log.data(M.EXPECTATION.topic)}
    disagreements = []
    if scenario is None:  # the rig judged the same expectations: it must have come to the same verdicts
        mine = {v.name: v.ok for v in expectations}
        for name, ok in logged.items():
            if name in mine and mine[name] != ok:
                disagreements.append(f"{name}: the rig logged {'ok' if ok else 'failed'}, the log's data say "
                                     f"{'ok' if mine[name] else 'failed'}")
            elif name not in mine and not ok:
                disagreements.append(f"{name}: the rig logged failed")  # e.g. run_completed after an abort
    report = CheckReport(str(path), sc.name, log.metadata.get(L.META_SCENARIO, {}).get("method", "?"),
                         log.metadata.get(L.META_RUN, {}).get("board", "?"), log.truncated, expectations, logged,
                         disagreements)
    if golden is not None:
        report.golden_path = str(golden)
        glog = _read(golden, "golden log", False)
        report.golden_tolerant = "real" in (report.board, glog.metadata.get(L.META_RUN, {}).get("board"))
        report.divergence = compare_with_golden(log, glog)
        mine, theirs = (x.metadata.get(L.META_FIRMWARE, {}).get("sha256") for x in (log, glog))
        if mine != theirs:
            report.notes.append(f"the firmware image differs from the golden log's (sha256 {str(mine)[:12]} "
                                f"against {str(theirs)[:12]})")
    return report


# ---- CLI -------------------------------------------------------------------------------------------------
