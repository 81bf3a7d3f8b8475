"""``rig check LOG.mcap [--golden GOLDEN.mcap]``: the run's judge (rig/judge/judge.py, the one the runner fed live)
over a recorded log, and the first divergence from a golden log (docs/viewing-and-checks.md says what is
compared and within which tolerances on a real board). A verdict that differs from the one the rig logged
fails the check. Exit codes: 0 ok, 1 a failed expectation, a disagreement or a divergence, 2 bad input.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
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


def _judge(metadata: dict[str, dict[str, str]], sc: Scenario) -> Judge:
    coils = metadata.get(L.META_RUN, {}).get("board", "emulated") == "emulated"
    return Judge(sc.expect, sc.run.converged_after, coils_observed=coils)


def judge_log(log: L.LogData, sc: Scenario) -> Judge:
    """The run's judge fed the recorded stream, as the runner fed it live."""
    judge = _judge(log.metadata, sc)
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


def _real(metadata: dict[str, dict[str, str]]) -> bool:
    return metadata.get(L.META_RUN, {}).get("board") == "real"


def metadata_divergence(log: dict[str, dict[str, str]], golden: dict[str, dict[str, str]],
                        real: bool) -> Divergence | None:
    for name in sorted(set(log) | set(golden)):
        ignored = IGNORED_METADATA.get(name, set())
        if ignored is None:
            continue
        ignored = ignored | ({"board"} if real and name == L.META_RUN else set())
        g = {k: v for k, v in golden.get(name, {}).items() if k not in ignored}
        a = {k: v for k, v in log.get(name, {}).items() if k not in ignored}
        d = _first_difference(g, a, "", False)
        if d:
            return Divergence(f"metadata {name}", 1, None, "", *d)
    return None


def attachment_divergence(log: list[L.LogAttachment], golden: list[L.LogAttachment]) -> Divergence | None:
    ga, la = ({a.name: a for a in x} for x in (golden, log))
    for name in sorted(set(ga) | set(la)):
        if name not in ga or name not in la:
            return Divergence(f"attachment {name}", 0, None, "", "(presence)", name in ga, name in la)
        if ga[name].data != la[name].data:
            x, y = ga[name].data, la[name].data
            off = next((k for k in range(min(len(x), len(y))) if x[k] != y[k]), min(len(x), len(y)))
            return Divergence(f"attachment {name}", off, la[name].log_time, "", f"byte 0x{off:04x}",
                              x[off] if off < len(x) else "<end>", y[off] if off < len(y) else "<end>")
    return None


def _decoded(m: L.LogMessage) -> Any:
    return m.data if m.data is not None else L.decode_json(m.raw)


class _SerialStreams:
    """A real board's serial channel compared as one byte stream per log (the frames may be cut apart
    differently): the hex text of each side, kept only from the first byte not yet compared."""

    def __init__(self, topic: str):
        self.topic = topic
        self.text = {True: "", False: ""}  # golden?, actual
        self.base = 0  # the stream offset (hex digits) of text[...][0]
        self.ends: deque[tuple[int, int]] = deque()  # this log's messages not yet passed: (end offset, log time)
        self.passed = 0  # this log's messages wholly before `base`
        self.total = 0  # this log's messages
        self.last_time: int | None = None
        self.found: Divergence | None = None

    def add(self, golden: bool, m: L.LogMessage) -> None:
        if self.found is not None:
            return
        hex_ = _decoded(m)["hex"]
        self.text[golden] += hex_
        if not golden:
            self.total += 1
            self.last_time = m.log_time
            self.ends.append((self.base + len(self.text[False]), m.log_time))
        self._compare(end=False)

    def _compare(self, end: bool) -> None:
        gs, as_ = self.text[True], self.text[False]
        n = min(len(gs), len(as_))
        if gs[:n] != as_[:n]:
            i = next(k for k in range(n) if gs[k] != as_[k])
        elif end and len(gs) != len(as_):
            i = n
        else:  # what both have is equal: forget it
            self.text = {True: gs[n:], False: as_[n:]}
            self.base += n
            while self.ends and self.ends[0][0] <= self.base:
                self.ends.popleft()
                self.passed += 1
            return
        i -= i % 2
        at = self.base + i
        # the message of this log that holds the byte (or its last one): its number and time
        before = self.passed + sum(1 for e, _ in self.ends if e <= at)
        k = min(before + 1, self.total)
        held = [t for e, t in self.ends if e > at]
        t = held[0] if held and k == before + 1 else self.last_time
        self.found = Divergence(self.topic, k, t, "", f"byte {at // 2} of the stream",
                                gs[i:i + 2] or "<end>", as_[i:i + 2] or "<end>")

    def finish(self) -> Divergence | None:
        if self.found is None:
            self._compare(end=True)
        return self.found


class GoldenComparison:
    """The first divergence of a log from its golden, fed both logs' messages as they are read (each log in
    its own time order; rig check reads the two in lockstep, so what waits here for its counterpart stays
    small). The n-th message of a channel is compared with the golden's n-th: data (dotted path of the
    first differing field, sorted keys) then log time, within the timing tolerances when either log is a
    real board's. Messages that carry their raw JSON (LogMessage.raw) are compared by it first: equal bytes
    are equal data; only differing ones are decoded."""

    def __init__(self, real: bool):
        self.real = real
        self.order = {t: i for i, t in enumerate(L.CHANNELS)}
        # topic -> (the golden's waiting messages, this log's waiting messages, compared so far)
        self.waiting: dict[str, tuple[deque, deque, list[int]]] = {t: (deque(), deque(), [0]) for t in L.CHANNELS}
        self.serial = {t: _SerialStreams(t) for t in SERIAL_TOPICS} if real else {}
        self.diverged: dict[str, Divergence] = {}

    def golden(self, m: L.LogMessage) -> None:
        self._add(True, m)

    def same(self, m: L.LogMessage) -> None:
        """A message of this log known to equal the golden's counterpart (identical_chunks): counted only
        (the golden's is not read)."""
        w = self.waiting.get(m.topic)
        if w is not None:
            w[2][0] += 1

    def actual(self, m: L.LogMessage) -> None:
        self._add(False, m)

    def _add(self, golden: bool, m: L.LogMessage) -> None:
        topic = m.topic
        if topic in self.serial:
            self.serial[topic].add(golden, m)
            return
        w = self.waiting.get(topic)
        if w is None or topic in self.diverged:
            return
        gq, aq, count = w
        other = aq if golden else gq
        if not other:
            (gq if golden else aq).append(m)
            return
        g, a = (m, other.popleft()) if golden else (other.popleft(), m)
        count[0] += 1
        if g.raw and g.raw == a.raw and g.log_time == a.log_time:
            return
        gd, ad = _decoded(g), _decoded(a)
        skip = REAL_IGNORED_FIELDS.get(topic, set()) if self.real else set()
        if skip:
            gd = {k: v for k, v in gd.items() if k not in skip}
            ad = {k: v for k, v in ad.items() if k not in skip}
        d = _first_difference(gd, ad, "", self.real)
        if d is None and g.log_time != a.log_time and not (self.real and _within("log_time", g.log_time, a.log_time)):
            d = ("log_time", g.log_time, a.log_time)
        if d:
            self.diverged[topic] = Divergence(topic, count[0], a.log_time, _where(_decoded(a)), *d)
            gq.clear()
            aq.clear()

    def first(self) -> Divergence | None:
        """Once both logs are wholly fed: the earliest divergence (in the log's time) on any channel."""
        found = list(self.diverged.values())
        for topic, (gq, aq, count) in self.waiting.items():
            if topic not in self.diverged and (gq or aq):
                extra = (aq or gq)[0]
                n = count[0]
                found.append(Divergence(topic, n + 1, extra.log_time, _where(_decoded(extra)), "(message count)",
                                        n + len(gq), n + len(aq)))
        found += [d for d in (s.finish() for s in self.serial.values()) if d is not None]
        if not found:
            return None
        return min(found, key=lambda d: (d.log_time if d.log_time is not None else -1, self.order[d.channel]))


def compare_with_golden(log: L.LogData, golden: L.LogData) -> Divergence | None:
    """The earliest (in the log's time) divergence of log from golden, or None."""
    real = _real(log.metadata) or _real(golden.metadata)
    d = metadata_divergence(log.metadata, golden.metadata, real)
    if d is not None:
        return d
    cmp = GoldenComparison(real)
    lockstep(log.messages, golden.messages, cmp.actual, cmp.golden)
    return cmp.first() or attachment_divergence(log.attachments, golden.attachments)


def lockstep(log: Iterable[L.LogMessage], golden: Iterable[L.LogMessage], on_log: Callable[[L.LogMessage], None],
             on_golden: Callable[[L.LogMessage], None]) -> None:
    """Two logs' messages (each in time order) merged by log time, the golden's first at equal times."""
    more = iter(golden)
    g = next(more, None)
    for m in log:
        t = m.log_time
        while g is not None and g.log_time <= t:
            on_golden(g)
            g = next(more, None)
        on_log(m)
    while g is not None:
        on_golden(g)
        g = next(more, None)


def _open(path: str | os.PathLike, what: str, **kw) -> L.LogStream:
    p = Path(path)
    if not p.exists():
        raise CheckError(f"{p}: no such {what}")
    try:
        return L.LogStream(p, **kw).head()
    except L.LogError as e:
        raise CheckError(f"{what} {e}") from None


def _open_golden(golden: str | os.PathLike, log: L.LogStream) -> tuple[L.LogStream, int]:
    """The golden log as a stream that passes over the leading chunks it has byte for byte the same as the
    log (their messages are the log's: only counted, never decoded or compared), and how many those are.
    None are passed over when either log is a real board's (its serial traffic is compared as a byte
    stream) or the two have different time epochs (equal bytes, different log times)."""
    same = L.identical_chunks(log.path, golden)
    glog = _open(golden, "golden log", keep_raw=True, decode=False, skip_chunks=same)
    if same and (_real(log.metadata) or _real(glog.metadata) or glog.epoch_ns != log.epoch_ns):
        glog.close()
        same, glog = 0, _open(golden, "golden log", keep_raw=True, decode=False)
    return glog, same


def _messages(stream: L.LogStream, what: str) -> Iterator[L.LogMessage]:
    try:
        yield from stream
    except L.LogError as e:
        raise CheckError(f"{what} {e}") from None


def compare_logs(path: str | os.PathLike, golden: str | os.PathLike) -> Divergence | None:
    """compare_with_golden of two log files, read as streams in lockstep (memory that does not grow with
    the logs); raises CheckError for a file that cannot be read."""
    log = _open(path, "log", keep_raw=True, decode=False)
    glog, same = _open_golden(golden, log)
    real = _real(log.metadata) or _real(glog.metadata)
    cmp = GoldenComparison(real)

    def on_log(m: L.LogMessage) -> None:
        (cmp.same if log.chunks <= same else cmp.actual)(m)

    lockstep(_messages(log, "log"), _messages(glog, "golden log"), on_log, cmp.golden)
    return (metadata_divergence(log.metadata, glog.metadata, real) or cmp.first()
            or attachment_divergence(log.attachments, glog.attachments))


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


def check_log(path: str | os.PathLike, golden: str | os.PathLike | None = None,
              scenario: str | os.PathLike | None = None, validate: bool = True) -> CheckReport:
    """Evaluate a log's expectations (with another scenario file's expectations when given) and compare it
    with a golden log; raises CheckError on bad input. With validate, every message of the log (not of the
    golden, validated when it was recorded) is checked against its schema. The log (and the golden) are
    read once, as streams: the judge and the comparison are fed message by message."""
    log = _open(path, "log", validate=validate, keep_raw=golden is not None)
    sc: Scenario | None = None
    if scenario is not None:
        try:
            sc = load_scenario(scenario)
        except ScenarioError as e:
            raise CheckError(str(e)) from None
    glog = cmp = None
    same = 0  # the leading chunks the golden has the same (_open_golden)
    if golden is not None:
        glog, same = _open_golden(golden, log)
        cmp = GoldenComparison(_real(log.metadata) or _real(glog.metadata))
    judge: Judge | None = None
    early: list[L.LogMessage] = []  # messages before the scenario's metadata (a rig run log has none)
    logged: dict[str, bool] = {}
    maps = 0
    map_topic, expectation_topic = M.WORLD_MAP.topic, M.EXPECTATION.topic
    golden_maps = [0]

    def on_golden(m: L.LogMessage) -> None:
        if m.topic == map_topic:
            golden_maps[0] += 1
        cmp.golden(m)

    def on_log(m: L.LogMessage) -> None:
        nonlocal judge, early, maps
        topic = m.topic
        if cmp is not None:
            if log.chunks <= same:  # the golden's counterpart is this very message
                cmp.same(m)
                golden_maps[0] += topic == map_topic
            else:
                cmp.actual(m)
        if topic == map_topic:
            maps += 1
        elif topic == expectation_topic:
            logged[m.data["name"]] = m.data["ok"]
        if judge is None:
            if sc is None and L.META_SCENARIO not in log.metadata:
                early.append(m)
                return
            judge = _judge(log.metadata, sc or scenario_of(log))
            for e in early:
                judge.feed(e.topic, e.log_time, e.data)
            early = []
        handler = handlers.get(topic)  # judge.feed without its frame: the judge's handler of each topic
        if handler is None:
            handler = handlers[topic] = judge.handler(topic)
        handler(m.data)

    handlers: dict[str, Callable[[Any], Any]] = {}
    _read_logs(log, glog, on_log, on_golden)
    if not maps:
        raise CheckError(f"{Path(path)}: no /world/map message (not a rig run log)")
    if glog is not None and not golden_maps[0]:
        raise CheckError(f"{Path(golden)}: no /world/map message (not a rig run log)")
    if sc is None:
        sc = scenario_of(log)
    if judge is None:
        judge = _judge(log.metadata, sc)
        for e in early:
            judge.feed(e.topic, e.log_time, e.data)
    for a in log.attachments:
        judge.attachment(a.name, a.data)
    expectations = judge.verdicts()
    disagreements = _disagreements(expectations, logged) if scenario is None else []
    report = CheckReport(str(path), sc.name, log.metadata.get(L.META_SCENARIO, {}).get("method", "?"),
                         log.metadata.get(L.META_RUN, {}).get("board", "?"), log.truncated, expectations, logged,
                         disagreements)
    if glog is not None:
        _golden_report(report, log, glog, cmp, golden)
    return report


def _read_logs(log: L.LogStream, glog: L.LogStream | None, on_log: Callable[[L.LogMessage], None],
               on_golden: Callable[[L.LogMessage], None]) -> None:
    """The log's messages to on_log, and with a golden log the two in lockstep; CheckError for a file that
    cannot be read."""
    if glog is not None and not glog.done:  # (a golden passed over whole, identical_chunks: the log alone)
        lockstep(_messages(log, "log"), _messages(glog, "golden log"), on_log, on_golden)
        return
    try:  # (_messages' conversion of the error, without its generator between the stream and on_log)
        for m in log:
            on_log(m)
    except L.LogError as e:
        raise CheckError(f"log {e}") from None


def _disagreements(expectations: list, logged: dict[str, bool]) -> list[str]:
    """The rig judged the same expectations when it ran: where its logged verdicts and the log's data differ."""
    mine = {v.name: v.ok for v in expectations}
    out = []
    for name, ok in logged.items():
        if name in mine and mine[name] != ok:
            out.append(f"{name}: the rig logged {'ok' if ok else 'failed'}, the log's data say "
                       f"{'ok' if mine[name] else 'failed'}")
        elif name not in mine and not ok:
            out.append(f"{name}: the rig logged failed")  # e.g. run_completed after an abort
    return out


def _golden_report(report: CheckReport, log, glog, cmp, golden) -> None:
    """The comparison with the golden log: its first divergence and what differs in the firmware."""
    report.golden_path = str(golden)
    report.golden_tolerant = "real" in (report.board, glog.metadata.get(L.META_RUN, {}).get("board"))
    report.divergence = (metadata_divergence(log.metadata, glog.metadata, cmp.real) or cmp.first()
                         or attachment_divergence(log.attachments, glog.attachments))
    mine, theirs = (x.metadata.get(L.META_FIRMWARE, {}).get("sha256") for x in (log, glog))
    if mine != theirs:
        report.notes.append(f"the firmware image differs from the golden log's (sha256 {str(mine)[:12]} "
                            f"against {str(theirs)[:12]})")


# ---- CLI -------------------------------------------------------------------------------------------------
