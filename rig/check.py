"""Regression checks on recorded run logs, without a board (docs/viewing-and-checks.md).

``rig check LOG.mcap`` re-derives the facts of a run from the log's step channels (modes, rewards against
the change of energy, motor half-steps, EEPROM statistics, power cycles, evaluations, the EEPROM image at the
end) and evaluates the scenario's expectations on them (the scenario text is in the log's metadata) with
``evaluate_expectations``, the function the runner uses too, so a check and a run judge alike. It also
compares its verdicts with the ones the rig logged (``/run/expectation``): a disagreement fails.

``rig check LOG.mcap --golden GOLDEN.mcap`` also reports the first divergence from a golden recording:
channel, episode/step/phase and field. Logs of the emulated board must match exactly (emulated time is
deterministic); when either log comes from a real board (metadata ``run.board == real``), timing fields are
compared within tolerances and the serial traffic as one byte stream per direction (host reads split it
at arbitrary points).

Exit codes: 0 ok, 1 a failed expectation, a disagreement or a divergence, 2 bad input (one line).
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rig import log as L
from rig import protocol as P
from rig.eeprom_layout import SLOT_ADDRS, SLOT_SIZE, PolicySlot
from rig.scenario import ExpectSpec, Scenario, ScenarioError, parse_scenario

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
MAX_LISTED_ERRORS = 20  # like the runner: a broken robot must not flood the report
FLAG_NAMES = ((P.FLAG_BUMP, "BUMP"), (P.FLAG_AT_GOAL, "AT_GOAL"), (P.FLAG_EPISODE_START, "EPISODE_START"),
              (P.FLAG_EPISODE_END, "EPISODE_END"))
PROTOCOL_VIOLATION_PREFIX = "protocol violation: "
RESYNC_SUFFIX = ": resynchronising"

# Real-board comparison: fields that depend on timing, and how far they may drift from the golden log.
TIMING_FIELDS = frozenset({"step_cycles", "max_step_cycles", "duration_s", "t_s", "t_start_s", "robot_time_s",
                           "converged_time_s", "timestamp", "sec", "nsec"})
TIMING_REL_TOL = 0.10  # 10 % of the golden value
TIMING_ABS_TOL = {"step_cycles": 50, "max_step_cycles": 50, "log_time": 250_000_000}  # cycles, ns
TIMING_ABS_TOL_S = 0.25  # seconds fields
SERIAL_TOPICS = ("/serial/tx", "/serial/rx")
# Real board: free text that quotes timing figures (the verdict itself, ``ok``, is still compared).
REAL_IGNORED_FIELDS = {"/run/expectation": {"detail"}}
# Metadata that may differ between a log and its golden: host software, where the image and port were, and
# the image itself (what matters is whether the board behaves the same; a different image is noted).
IGNORED_METADATA = {L.META_VERSIONS: None, L.META_FIRMWARE: None, L.META_RUN: {"port"},
                    L.META_SCENARIO: {"path"}}


class CheckError(Exception):
    """Bad input to a check (exit 2): one line naming the file and the problem."""


# ---- the shared evaluation -------------------------------------------------------------------------------

@dataclass
class RunFacts:
    """What the expectations are judged on; the runner fills it from its live state, ``facts_from_log``
    from a recorded log."""

    emulated: bool  # the board has a memory/coil probe (the emulator)
    episodes: int  # learning episodes done
    shortest: int | None
    protocol_errors: list[str] = field(default_factory=list)
    unexpected_resets: list[str] = field(default_factory=list)
    reward_errors: list[str] = field(default_factory=list)
    policy_problems: list[str] = field(default_factory=list)  # the final SAVE/Q_READ consistency
    motion_errors: list[str] = field(default_factory=list)
    motor_faults: list[str] = field(default_factory=list)
    converged_episode: int | None = None
    last_eval: tuple[int, bool, int] | None = None  # (moves, reached goal, collisions)
    stats_checks: list[tuple[str, list[str]]] = field(default_factory=list)  # (when, mismatches)
    policy_checks: list[tuple[int, bool, str]] = field(default_factory=list)  # (power cycle, identical, detail)
    max_step_cycles: int = 0
    power_cycles: int = 0


def evaluate_expectations(ex: ExpectSpec, f: RunFacts) -> list[tuple[str, bool, str]]:
    """(name, ok, detail) of the always-checked properties and of every expectation the scenario names."""
    out: list[tuple[str, bool, str]] = []
    # Always checked: the robot keeps the protocol, moves the way it says, rewards the way the energy says.
    out.append(("protocol", not f.protocol_errors and not f.unexpected_resets,
                "; ".join(f.protocol_errors + f.unexpected_resets) or "no violations, no unexpected reset"))
    out.append(("rewards_match_energy", not f.reward_errors,
                "; ".join(f.reward_errors[:3]) or "every reward matched the change of energy"))
    out.append(("final_policy_consistent", not f.policy_problems,
                "; ".join(f.policy_problems) or "Q_READ, XRAM and the saved EEPROM slot agree"))
    if f.emulated:
        bad = f.motion_errors + f.motor_faults
        out.append(("motion_matches_actions", not bad,
                    "; ".join(bad[:3]) or "every move drove the expected half-steps, no coil faults"))
    if ex.converged_within is not None:
        c = f.converged_episode
        out.append(("converged_within", c is not None and c <= ex.converged_within,
                    f"converged after episode {c} (<= {ex.converged_within})" if c is not None else
                    f"no convergence in {f.episodes} episodes"))
    last = f.last_eval
    if ex.eval_path_shortest or ex.eval_path_within is not None:
        slack = ex.eval_path_within or 0
        ok = last is not None and last[1] and last[0] <= (f.shortest or 0) + slack
        want = "the shortest" if not slack else f"at most shortest + {slack}"
        out.append(("eval_path", ok, "no evaluation ran" if last is None else
                    f"last evaluation {last[0]} moves ({'reached' if last[1] else 'missed'} the "
                    f"goal), shortest {f.shortest}, wanted {want}"))
    if ex.eval_no_collisions:
        ok = last is not None and last[2] == 0
        out.append(("eval_no_collisions", ok, "no evaluation ran" if last is None else
                    f"{last[2]} collision(s) in the last evaluation"))
    if ex.eeprom_stats_match:
        bad = [f"{when}: {'; '.join(m)}" for when, m in f.stats_checks if m]
        out.append(("eeprom_stats_match", not bad,
                    "; ".join(bad) or f"{len(f.stats_checks)} read-back(s) equal to the world's counts"))
    if ex.policy_preserved:
        bad = [f"cycle {n}: {d}" for n, ok, d in f.policy_checks if not ok]
        out.append(("policy_preserved", bool(f.policy_checks) and not bad,
                    "; ".join(bad) if bad else (f"identical across {len(f.policy_checks)} power cycle(s)"
                                                if f.policy_checks else "no power cycle happened")))
    if ex.step_cycles_max is not None:
        out.append(("step_cycles_max", f.max_step_cycles <= ex.step_cycles_max,
                    f"max step_cycles {f.max_step_cycles} (<= {ex.step_cycles_max})"))
    if ex.power_cycles_min is not None:
        out.append(("power_cycles_min", f.power_cycles >= ex.power_cycles_min,
                    f"{f.power_cycles} power cycle(s) (>= {ex.power_cycles_min})"))
    if ex.no_motor_faults and not f.emulated:
        out.append(("no_motor_faults", True, "not observable on a real board (no coil probe)"))
    elif ex.no_motor_faults:
        out.append(("no_motor_faults", not f.motor_faults, f"{len(f.motor_faults)} illegal coil sequence(s)"))
    return out


def evaluation_passes(reached_goal: bool, length: int, shortest: int | None, ex: ExpectSpec) -> bool:
    slack = ex.eval_path_within or 0
    return reached_goal and shortest is not None and length <= shortest + slack


# ---- facts from a log ------------------------------------------------------------------------------------

def _flag_names(flags: int) -> list[str]:
    return [n for bit, n in FLAG_NAMES if flags & bit]


def _add(errors: list[str], text: str) -> None:
    if len(errors) < MAX_LISTED_ERRORS and text not in errors:
        errors.append(text)


def scenario_of(log: L.LogData) -> Scenario:
    meta = log.metadata.get(L.META_SCENARIO)
    if not meta or not meta.get("text"):
        raise CheckError(f"{log.path}: no scenario text in the log's metadata (not a rig run log)")
    name = meta.get("path") or "scenario.yaml"
    try:
        return parse_scenario(meta["text"], f"{log.path}[scenario {name}]", Path(name).parent)
    except ScenarioError as e:
        raise CheckError(f"{log.path}: the scenario in its metadata does not parse: {e}") from None


def facts_from_log(log: L.LogData, sc: Scenario) -> RunFacts:
    emulated = log.metadata.get(L.META_RUN, {}).get("board", "emulated") == "emulated"
    maps = log.data("/world/map")
    shortest = maps[0]["shortest_path_length"] if maps else None
    summaries = log.data("/episode/summary")
    f = RunFacts(emulated=emulated, episodes=max((s["episode"] for s in summaries), default=0), shortest=shortest)
    expected_mode = {"learn": P.MODE_LEARNING, "eval": P.MODE_BEHAVING}

    # Step channels in time order: pair each ACK with the SENSOR frame it answers.
    sensor = prev_sensor = None
    last_action = None
    for m in log.messages:
        d = m.data
        if m.topic == "/robot/sensors":
            prev_sensor = sensor if sensor is not None and not d["flags"] & P.FLAG_EPISODE_START else None
            sensor = d
        elif m.topic == "/robot/action":
            last_action = d
            f.max_step_cycles = max(f.max_step_cycles, d["step_cycles"])
            want = expected_mode[d["phase"]]
            if d["mode"] != want:
                _add(f.protocol_errors, f"robot reports mode {d['mode']} during {d['phase']} (expected {want})")
            if sensor is None or (sensor["episode"], sensor["step"], sensor["phase"]) != \
                    (d["episode"], d["step"], d["phase"]):
                continue
            flags = sensor["flags"]
            if not flags & P.FLAG_EPISODE_START and prev_sensor is not None:
                before, after = prev_sensor["energy"], sensor["energy"]
                exp = 1 if after > before else -1 if after - before <= -P.ENERGY_COLLISION_THRESHOLD else 0
                if d["reward"] != exp:
                    _add(f.reward_errors, f"episode {d['episode']} {d['phase']} step {d['step']}: robot reward "
                                          f"{d['reward']}, energy {before}->{after} gives {exp}")
            if flags & (P.FLAG_AT_GOAL | P.FLAG_EPISODE_END):
                if d["action"] != P.ACTION_NONE:
                    _add(f.protocol_errors, f"robot moved ({d['action']}) after {_flag_names(flags)}")
            elif not 0 <= d["action"] < P.N_ACTIONS:
                _add(f.protocol_errors, f"robot answered action {d['action']} to a step that needs a move")
        elif m.topic == "/robot/motors":
            exp = P.expected_motor_steps(d["heading_before"], last_action["action"]) if last_action and \
                0 <= last_action["action"] < P.N_ACTIONS else (d["expected_left"], d["expected_right"])
            delta = (d["delta_left"], d["delta_right"])
            f.motor_faults.extend(d["faults"])
            if delta != exp:
                act = P.DIRECTION_NAMES[last_action["action"]] if last_action and \
                    0 <= last_action["action"] < P.N_ACTIONS else "?"
                _add(f.motion_errors, f"episode {d['episode']} {d['phase']} step {d['step']}: action {act} from "
                                      f"heading {P.DIRECTION_NAMES[d['heading_before']]} drove {delta}, "
                                      f"expected {exp}")
        elif m.topic == "/rig/log":
            text = d["message"]
            if text.startswith(PROTOCOL_VIOLATION_PREFIX):
                _add(f.protocol_errors, text.removeprefix(PROTOCOL_VIOLATION_PREFIX))

    # Power cycles: each on; the BOOT after it must say POWER_ON; LOAD must take what SAVE wrote.
    last_save = None
    episode_at = _episode_clock(log)
    for m in log.topic("/power"):
        d = m.data
        if d["event"] == "save":
            last_save = d
        elif d["event"] == "on":
            f.power_cycles += 1
        elif d["event"] == "boot" and d["reason"] not in ("start", "resync") and d.get("reset_cause") != \
                P.RESET_POWER_ON:
            _add(f.protocol_errors, f"BOOT after a power cycle reports reset cause {d.get('reset_cause')}, "
                                    f"expected POWER_ON")
        elif d["event"] == "load" and d["reason"] == "resync":
            f.unexpected_resets.append(f"episode {episode_at(m.log_time)}: robot reset, resynchronised")
        elif d["event"] == "policy_check":
            problems = [d["detail"]] if d.get("detail") else []
            if not d.get("policy_identical") and not problems:
                problems.append("policy after LOAD differs from the one before SAVE")
            if last_save is not None and (d.get("slot"), d.get("generation")) != \
                    (last_save.get("slot"), last_save.get("generation")):
                text = (f"LOAD took slot {d.get('slot')} generation {d.get('generation')}, SAVE wrote slot "
                        f"{last_save.get('slot')} generation {last_save.get('generation')}")
                if text not in problems:
                    problems.append(text)
            f.policy_checks.append((f.power_cycles, not problems, "; ".join(problems)))

    # Convergence and the last evaluation, recomputed from the evaluations.
    streak: list[dict] = []
    for e in log.data("/evaluation"):
        if evaluation_passes(e["reached_goal"], e["path_length"], shortest, sc.expect):
            streak.append(e)
        else:
            streak = []
        if f.converged_episode is None and len(streak) >= sc.run.converged_after:
            f.converged_episode = streak[0]["after_episode"]
        f.last_eval = (e["path_length"], e["reached_goal"], e["collisions"])

    from rig.run import compare_stats  # the runner's own comparison of the statistics record
    for d in log.data("/eeprom/stats"):
        f.stats_checks.append((f"{d['when']} (battery cycle {d['battery_cycle']})", compare_stats(d["robot"], d["world"])))

    f.policy_problems = _final_policy_problems(log)
    return f


def _episode_clock(log: L.LogData):
    times = [(m.log_time, m.data["episode"]) for m in log.topic("/robot/sensors")]

    def at(t_ns: int) -> int:
        ep = 0
        for t, e in times:
            if t > t_ns:
                break
            ep = e
        return ep
    return at


def _final_policy_problems(log: L.LogData) -> list[str]:
    """The slot the final SAVE wrote (in the EEPROM image at the end) must be valid and hold the last Q table
    logged (evaluations do not learn, so the table does not change after it)."""
    saves = [d for d in log.data("/power") if d["event"] == "save" and d["reason"] == "end"]
    if not saves:
        return ["no final SAVE in the log"]
    slot = saves[-1].get("slot")
    if slot not in (0, 1):
        return [f"SAVE reported slot {slot}"]
    image = log.attachment("eeprom-end.bin")
    if image is None:
        return ["no eeprom-end.bin attachment"]
    base = SLOT_ADDRS[slot]
    ps = PolicySlot.decode(slot, image.data[base:base + SLOT_SIZE])
    if not ps.valid:
        return [f"EEPROM slot {'AB'[slot]} just saved is not valid ({ps.reason})"]
    qs = log.data("/learning/q")
    if qs and [v for row in ps.q for v in row] != qs[-1]["q"]:
        return [f"EEPROM slot {'AB'[slot]} differs from the last Q table logged (episode {qs[-1]['episode']})"]
    return []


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
    if isinstance(d, dict) and "episode" in d:
        parts = [f"episode {d['episode']}"]
        if "phase" in d:
            parts.append(str(d["phase"]))
        if "step" in d:
            parts.append(f"step {d['step']}")
        return " ".join(parts)
    return ""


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
        if name in IGNORED_METADATA and IGNORED_METADATA[name] is None:
            continue
        ignored = IGNORED_METADATA.get(name) or set()
        if real and name == L.META_RUN:
            ignored = ignored | {"board"}
        g = {k: v for k, v in golden.metadata.get(name, {}).items() if k not in ignored}
        a = {k: v for k, v in log.metadata.get(name, {}).items() if k not in ignored}
        d = _first_difference(g, a, "", False)
        if d:
            return Divergence(f"metadata {name}", 1, None, "", d[0], d[1], d[2])
    found: list[Divergence] = []
    for topic in L.CHANNELS:
        gm, am = golden.topic(topic), log.topic(topic)
        if real and topic in SERIAL_TOPICS:
            gs, as_ = "".join(m.data["hex"] for m in gm), "".join(m.data["hex"] for m in am)
            if gs != as_:
                i = next((k for k, (x, y) in enumerate(zip(gs, as_, strict=False)) if x != y), min(len(gs), len(as_)))
                i -= i % 2
                # the message of this log that holds the byte (or its last one): its number and time
                n, pos = len(am), 0
                for k, m in enumerate(am):
                    pos += len(m.data["hex"])
                    if pos > i:
                        n = k + 1
                        break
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
                found.append(Divergence(topic, i + 1, a.log_time, _where(a.data), d[0], d[1], d[2]))
                break
        else:
            if len(gm) != len(am):
                n = min(len(gm), len(am))
                extra = (am if len(am) > n else gm)[n]
                found.append(Divergence(topic, n + 1, extra.log_time, _where(extra.data), "(message count)",
                                        len(gm), len(am)))
    if found:
        return min(found, key=lambda d: (d.log_time if d.log_time is not None else -1, list(L.CHANNELS).index(d.channel)))
    ga = {a.name: a for a in golden.attachments}
    la = {a.name: a for a in log.attachments}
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
    expectations: list[tuple[str, bool, str]]
    logged: dict[str, bool]  # the verdicts the rig logged
    disagreements: list[str]
    divergence: Divergence | None = None
    golden_path: str | None = None
    golden_tolerant: bool = False  # a real-board log: timing compared within tolerances
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return (not self.truncated and all(ok for _, ok, _ in self.expectations) and not self.disagreements
                and self.divergence is None)

    @property
    def failed(self) -> list[str]:
        return [n for n, ok, _ in self.expectations if not ok]

    def lines(self) -> list[str]:
        out = [f"{self.path}: scenario {self.scenario} [{self.method}], {self.board} board"]
        if self.truncated:
            out.append("FAILED log_complete: the log is truncated (the run was killed)")
        for name, ok, detail in self.expectations:
            out.append(f"{'ok    ' if ok else 'FAILED'} {name}: {detail}")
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
    if not log.data("/world/map"):
        raise CheckError(f"{p}: no /world/map message (not a rig run log)")
    return log


def check_log(path: str | os.PathLike, golden: str | os.PathLike | None = None,
              scenario: str | os.PathLike | None = None, validate: bool = True) -> CheckReport:
    """Evaluate a log's expectations (with another scenario file's expectations when given) and compare
    it with a golden log. Raises CheckError on bad input. With validate, every message of the log is
    checked against its schema (jsonschema: about 0.1-0.3 ms a message); the golden log is not (it was
    validated when it was recorded)."""
    log = _read(path, "log", validate)
    if scenario is not None:
        from rig.scenario import load_scenario
        try:
            sc = load_scenario(scenario)
        except ScenarioError as e:
            raise CheckError(str(e)) from None
    else:
        sc = scenario_of(log)
    facts = facts_from_log(log, sc)
    expectations = evaluate_expectations(sc.expect, facts)
    logged = {d["name"]: d["ok"] for d in log.data("/run/expectation")}
    disagreements = []
    if scenario is None:  # the rig judged the same expectations: it must have come to the same verdicts
        mine = {n: ok for n, ok, _ in expectations}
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

def cmd_check(args) -> int:
    try:
        report = check_log(args.log, args.golden, args.scenario, validate=not args.no_validate)
    except CheckError as e:
        print(f"rig check: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print("\n".join(report.lines()))
    return EXIT_OK if report.ok else EXIT_FAILED


def register(sub) -> None:
    c = sub.add_parser("check", help="evaluate a recorded log's expectations; compare with a golden log")
    c.add_argument("log", metavar="LOG.mcap")
    c.add_argument("--golden", help="golden log to compare with (first divergence: channel, step, field)")
    c.add_argument("--scenario", help="judge with this scenario file's expectations instead of the logged one")
    c.add_argument("--no-validate", action="store_true",
                   help="skip checking every message against its schema (the slow part for long logs)")
    c.set_defaults(func=cmd_check)
