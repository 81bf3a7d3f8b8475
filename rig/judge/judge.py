"""The run's verdicts: one judge for the live run and for ``rig check`` (docs/viewing-and-checks.md lists the
facts and where each comes from). It consumes exactly what goes to the log, in order: the runner feeds it as
it logs (with logging off too), ``rig check`` feeds it a recorded log, so every rule is written here once.
A verdict that is not observable is logged ``ok: true`` with a "not observable ..." detail, so the emulated
board's logs are as before.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from enum import Enum

from rig.board import protocol as P
from rig.board.eeprom_layout import SLOT_ADDRS, SLOT_SIZE, PolicySlot
from rig.log import channels as M
from rig.world.grid import reward_from_energy
from rig.world.scenario import ExpectSpec

MAX_LISTED_ERRORS = 20  # a broken robot must not flood the report
FLAG_NAMES = ((P.FLAG_BUMP, "BUMP"), (P.FLAG_AT_GOAL, "AT_GOAL"), (P.FLAG_EPISODE_START, "EPISODE_START"),
              (P.FLAG_EPISODE_END, "EPISODE_END"))
EXPECTED_MODE = {M.LEARN: P.MODE_LEARNING, M.EVAL: P.MODE_BEHAVING}
RESYNC_SUFFIX = ": resynchronising"  # the runner's log line when the robot reset on its own
NOT_OBSERVABLE = "not observable"


def _flag_names(flags: int) -> list[str]:
    return [n for bit, n in FLAG_NAMES if flags & bit]


_FLAG_NAME_LISTS = tuple(tuple(_flag_names(flags)) for flags in range(16))   # every SENSOR frame names its flags


def flag_names(flags: int) -> list[str]:
    return list(_FLAG_NAME_LISTS[flags]) if 0 <= flags < 16 else _flag_names(flags)


def stats_mismatches(robot: dict, world: dict) -> list[str]:
    """The robot's statistics record (decoded) against the world's counts."""
    out = [f"{k}: robot {robot[k]} != world {world[k]}" for k in world if robot[k] != world[k]]
    if not robot["crc_ok"]:
        out.append("statistics record CRC is bad")
    return out


class State(Enum):
    HOLDS = "holds"
    FAILS = "fails"
    NOT_OBSERVABLE = NOT_OBSERVABLE


@dataclass(frozen=True)
class Verdict:
    name: str
    state: State
    detail: str

    @property
    def ok(self) -> bool:
        """Not failed (a verdict that cannot be observed does not fail the run)."""
        return self.state is not State.FAILS

    def record(self) -> dict:
        """The /run/expectation message."""
        return {"name": self.name, "ok": self.ok, "detail": self.detail}

    @classmethod
    def of(cls, name: str, ok: bool, detail: str) -> Verdict:
        return cls(name, State.HOLDS if ok else State.FAILS, detail)


@dataclass
class RunFacts:
    """What the expectations are judged on, gathered from the message stream."""

    coils_observed: bool  # the board's coil probe drove /robot/motors (the emulator)
    episodes: int = 0  # learning episodes done
    shortest: int | None = None
    protocol_errors: list[str] = field(default_factory=list)
    unexpected_resets: list[str] = field(default_factory=list)
    reward_errors: list[str] = field(default_factory=list)
    policy_problems: list[str] = field(default_factory=list)  # the final SAVE/Q_READ consistency
    motion_errors: list[str] = field(default_factory=list)
    motor_faults: list[str] = field(default_factory=list)  # the first MAX_LISTED_ERRORS illegal coil sequences
    motor_fault_count: int = 0  # all of them
    converged_episode: int | None = None
    last_eval: tuple[int, bool, int] | None = None  # (moves, reached goal, collisions)
    stats_checks: list[tuple[str, list[str]]] = field(default_factory=list)  # (when, mismatches)
    policy_checks: list[tuple[int, bool, str]] = field(default_factory=list)  # (power cycle, identical, detail)
    max_step_cycles: int = 0
    power_cycles: int = 0


def _ignore(data: dict) -> None:
    return None


def _add(errors: list[str], text: str) -> None:
    if len(errors) < MAX_LISTED_ERRORS:
        errors.append(text)


class Judge:
    def __init__(self, expect: ExpectSpec, converged_after: int, coils_observed: bool):
        self.expect = expect
        self.converged_after = converged_after
        self.facts = RunFacts(coils_observed)
        self._sensor: dict | None = None
        self._prev_sensor: dict | None = None
        self._last_action: dict | None = None
        # the evaluations passed in a row: how many, and the first (its episode is the convergence point);
        # a count, not a list, so a long run evaluating often keeps nothing per evaluation
        self._streak_len = 0
        self._streak_start: int | None = None
        self._last_save: dict | None = None
        self._final_save: dict | None = None
        self._final_image: bytes | None = None
        self._last_q: dict | None = None
        self._final_q: tuple[list[int], str] | None = None  # (table, what it is) when the runner read it
        self._xram_problem: str | None = None
        self._on = {M.WORLD_MAP.topic: self._map, M.SENSORS.topic: self._sensors, M.ACTION.topic: self._action,
                    M.MOTORS.topic: self._motors, M.Q_TABLE.topic: self._q, M.EPISODE_SUMMARY.topic: self._summary,
                    M.EVALUATION.topic: self._evaluation, M.EEPROM_STATS.topic: self._stats,
                    M.POWER.topic: self._power, M.RIG_LOG.topic: self._rig_log}

    # ---- the stream ----
    def feed(self, topic: str, t_ns: int, data: dict) -> list[str]:
        """Consume one message; returns the protocol violations it shows (the runner logs them)."""
        handler = self._on.get(topic)
        return (handler(data) or []) if handler is not None else []

    def handler(self, topic: str):
        """What feed does with a message of `topic`, as one callable (data -> the violations found, or None):
        the runner calls it directly for the messages of every step."""
        return self._on.get(topic) or _ignore

    def attachment(self, name: str, data: bytes) -> None:
        if name == M.EEPROM_END:
            self._final_image = bytes(data)

    def _violations(self, found: list[str]) -> list[str]:
        for text in found:
            _add(self.facts.protocol_errors, text)
        return found

    def _map(self, d: dict) -> None:
        self.facts.shortest = d["shortest_path_length"]

    def _sensors(self, d: dict) -> None:
        s = self._sensor
        self._prev_sensor = s if s is not None and not d["flags"] & P.FLAG_EPISODE_START else None
        self._sensor = d

    def _action(self, d: dict) -> list[str]:
        f = self.facts
        self._last_action = d
        if d["step_cycles"] > f.max_step_cycles:
            f.max_step_cycles = d["step_cycles"]
        found = []
        want = EXPECTED_MODE[d["phase"]]
        if d["mode"] != want:
            found.append(f"robot reports mode {d['mode']} during {d['phase']} (expected {want})")
        s = self._sensor
        if s is not None and (s["episode"], s["step"], s["phase"]) == (d["episode"], d["step"], d["phase"]):
            flags, prev = s["flags"], self._prev_sensor
            if not flags & P.FLAG_EPISODE_START and prev is not None:
                before, after = prev["energy"], s["energy"]
                exp = reward_from_energy(before, after)
                if d["reward"] != exp:
                    _add(f.reward_errors, f"episode {d['episode']} {d['phase']} step {d['step']}: robot reward "
                                          f"{d['reward']}, energy {before}->{after} gives {exp}")
            if flags & (P.FLAG_AT_GOAL | P.FLAG_EPISODE_END):
                if d["action"] != P.ACTION_NONE:
                    found.append(f"robot moved ({d['action']}) after {flag_names(flags)}")
            elif not 0 <= d["action"] < P.N_ACTIONS:
                found.append(f"robot answered action {d['action']} to a step that needs a move")
        return self._violations(found) if found else found

    def _motors(self, d: dict) -> None:
        a = self._last_action
        moved = a is not None and 0 <= a["action"] < P.N_ACTIONS
        exp = P.expected_motor_steps(d["heading_before"], a["action"]) if moved else \
            (d["expected_left"], d["expected_right"])
        delta = (d["delta_left"], d["delta_right"])
        for fault in d["faults"]:
            _add(self.facts.motor_faults, fault)
        self.facts.motor_fault_count += len(d["faults"])
        if delta != exp:
            act = P.DIRECTION_NAMES[a["action"]] if moved else "?"
            _add(self.facts.motion_errors, f"episode {d['episode']} {d['phase']} step {d['step']}: action {act} "
                                           f"from heading {P.DIRECTION_NAMES[d['heading_before']]} drove {delta}, "
                                           f"expected {exp}")

    def _q(self, d: dict) -> None:
        self._last_q = d

    def _summary(self, d: dict) -> None:
        self.facts.episodes = max(self.facts.episodes, d["episode"])

    def evaluation_passes(self, reached_goal: bool, length: int) -> bool:
        slack = self.expect.eval_path_within or 0
        return reached_goal and self.facts.shortest is not None and length <= self.facts.shortest + slack

    @property
    def streak_start(self) -> int | None:
        """The episode after which the current streak of passing evaluations began (None: no streak)."""
        return self._streak_start

    def converges_with(self, reached_goal: bool, length: int) -> bool:
        """Whether the run counts as converged once an evaluation with this outcome is in (the /evaluation
        message's ``converged``)."""
        return self.evaluation_passes(reached_goal, length) and (
            self.facts.converged_episode is not None or self._streak_len + 1 >= self.converged_after)

    def _evaluation(self, d: dict) -> None:
        f = self.facts
        if self.evaluation_passes(d["reached_goal"], d["path_length"]):
            if self._streak_len == 0:
                self._streak_start = d["after_episode"]
            self._streak_len += 1
        else:
            self._streak_len, self._streak_start = 0, None
        if f.converged_episode is None and self._streak_len >= self.converged_after:
            f.converged_episode = self._streak_start
        f.last_eval = (d["path_length"], d["reached_goal"], d["collisions"])

    def _stats(self, d: dict) -> None:
        self.facts.stats_checks.append((f"{d['when']} (battery cycle {d['battery_cycle']})",
                                        stats_mismatches(d["robot"], d["world"])))

    def policy_cycle_problems(self, load_slot: int, load_generation: int, q_before: bytes, q_after: bytes) -> list[str]:
        """A power cycle keeps the policy: LOAD takes what the last SAVE wrote, and the table read back
        after LOAD is the one read before SAVE."""
        problems = [p for p in (self._slot_problem(load_slot, load_generation),) if p]
        if q_after != q_before:
            diff = sum(a != b for a, b in zip(q_before, q_after, strict=True))
            problems.append(f"policy after LOAD differs from the one before SAVE in {diff} byte(s)")
        return problems

    def _slot_problem(self, slot: int | None, generation: int | None) -> str | None:
        s = self._last_save
        if s is None or (slot, generation) == (s.get("slot"), s.get("generation")):
            return None
        return (f"LOAD took slot {slot} generation {generation}, SAVE wrote slot {s.get('slot')} generation "
                f"{s.get('generation')}")

    def _power(self, d: dict) -> list[str] | None:
        f, event = self.facts, d["event"]
        if event == "save":
            self._last_save = d
            if d["reason"] == "end":
                self._final_save = d
        elif event == "on":
            f.power_cycles += 1
        elif event == "boot" and d["reason"] not in ("start", "resync") and d.get("reset_cause") != P.RESET_POWER_ON:
            return self._violations([f"BOOT after a power cycle reports reset cause {d.get('reset_cause')}, "
                                     f"expected POWER_ON"])
        elif event == "policy_check":
            problems = d["detail"].split("; ") if d.get("detail") else []
            slot = self._slot_problem(d.get("slot"), d.get("generation"))
            if slot and slot not in problems:
                problems.append(slot)
            if not d.get("policy_identical") and not problems:
                problems.append("policy after LOAD differs from the one before SAVE")
            f.policy_checks.append((f.power_cycles, not problems, "; ".join(problems)))
        return None

    def _rig_log(self, d: dict) -> None:
        text = d["message"]
        if text.endswith(RESYNC_SUFFIX):  # the episode in progress is the one after the last summary
            self.facts.unexpected_resets.append(f"episode {self.facts.episodes + 1}: "
                                                f"{text.removesuffix(RESYNC_SUFFIX)}")

    # ---- the end ----
    def final_policy(self, q_read: bytes, xram: bytes | None) -> None:
        """The runner's last look at the table (Q_READ, and XRAM when the board has a memory probe): the
        final slot is then compared with it instead of with the last table logged."""
        self._final_q = (list(struct.unpack(f"<{len(q_read) // 2}h", q_read)), "the downloaded Q table")
        self._xram_problem = "Q_READ differs from the Q table in XRAM" if xram is not None and xram != q_read else None

    def _final_policy_problems(self) -> list[str]:
        """The slot the final SAVE wrote (in the EEPROM image at the end) must be valid and hold the last Q
        table (evaluations do not learn, so it does not change after the last learning episode)."""
        if self._final_save is None:
            return ["no final SAVE in the log"]
        problems = [self._xram_problem] if self._xram_problem else []
        slot = self._final_save.get("slot")
        if slot not in (0, 1):
            return [*problems, f"SAVE reported slot {slot}"]
        if self._final_image is None:
            return [*problems, f"no {M.EEPROM_END} attachment"]
        ps = PolicySlot.decode(slot, self._final_image[SLOT_ADDRS[slot]:SLOT_ADDRS[slot] + SLOT_SIZE])
        q = self._final_q
        if q is None and self._last_q is not None:
            q = (self._last_q["q"], f"the last Q table logged (episode {self._last_q['episode']})")
        if not ps.valid:
            problems.append(f"EEPROM slot {'AB'[slot]} just saved is not valid ({ps.reason})")
        elif q is not None and [v for row in ps.q for v in row] != q[0]:
            problems.append(f"EEPROM slot {'AB'[slot]} differs from {q[1]}")
        return problems

    def verdicts(self) -> list[Verdict]:
        """The always-checked properties and every expectation the scenario names."""
        f, ex = self.facts, self.expect
        f.policy_problems = self._final_policy_problems()
        out = [Verdict.of("protocol", not f.protocol_errors and not f.unexpected_resets,
                          "; ".join(f.protocol_errors + f.unexpected_resets) or "no violations, no unexpected reset"),
               Verdict.of("rewards_match_energy", not f.reward_errors,
                          "; ".join(f.reward_errors[:3]) or "every reward matched the change of energy"),
               Verdict.of("final_policy_consistent", not f.policy_problems,
                          "; ".join(f.policy_problems) or "Q_READ, XRAM and the saved EEPROM slot agree")]
        if f.coils_observed:
            bad = f.motion_errors + f.motor_faults
            out.append(Verdict.of("motion_matches_actions", not bad,
                                  "; ".join(bad[:3]) or "every move drove the expected half-steps, no coil faults"))
        if ex.converged_within is not None:
            c = f.converged_episode
            out.append(Verdict.of("converged_within", c is not None and c <= ex.converged_within,
                                  f"converged after episode {c} (<= {ex.converged_within})" if c is not None else
                                  f"no convergence in {f.episodes} episodes"))
        last = f.last_eval
        if ex.eval_path_shortest or ex.eval_path_within is not None:
            want = f"at most shortest + {ex.eval_path_within}" if ex.eval_path_within else "the shortest"
            out.append(Verdict.of("eval_path", last is not None and self.evaluation_passes(last[1], last[0]),
                                  "no evaluation ran" if last is None else
                                  f"last evaluation {last[0]} moves ({'reached' if last[1] else 'missed'} the "
                                  f"goal), shortest {f.shortest}, wanted {want}"))
        if ex.eval_no_collisions:
            out.append(Verdict.of("eval_no_collisions", last is not None and last[2] == 0,
                                  "no evaluation ran" if last is None else
                                  f"{last[2]} collision(s) in the last evaluation"))
        if ex.eeprom_stats_match:
            bad = [f"{when}: {'; '.join(m)}" for when, m in f.stats_checks if m]
            out.append(Verdict.of("eeprom_stats_match", not bad,
                                  "; ".join(bad) or f"{len(f.stats_checks)} read-back(s) equal to the world's counts"))
        if ex.policy_preserved:
            bad = [f"cycle {n}: {d}" for n, ok, d in f.policy_checks if not ok]
            out.append(Verdict.of("policy_preserved", bool(f.policy_checks) and not bad,
                                  "; ".join(bad) if bad else (f"identical across {len(f.policy_checks)} power cycle(s)"
                                                              if f.policy_checks else "no power cycle happened")))
        if ex.step_cycles_max is not None:
            out.append(Verdict.of("step_cycles_max", f.max_step_cycles <= ex.step_cycles_max,
                                  f"max step_cycles {f.max_step_cycles} (<= {ex.step_cycles_max})"))
        if ex.power_cycles_min is not None:
            out.append(Verdict.of("power_cycles_min", f.power_cycles >= ex.power_cycles_min,
                                  f"{f.power_cycles} power cycle(s) (>= {ex.power_cycles_min})"))
        if ex.no_motor_faults and not f.coils_observed:
            out.append(Verdict("no_motor_faults", State.NOT_OBSERVABLE,
                               f"{NOT_OBSERVABLE} on a real board (no coil probe)"))
        elif ex.no_motor_faults:
            out.append(Verdict.of("no_motor_faults", not f.motor_fault_count,
                                  f"{f.motor_fault_count} illegal coil sequence(s)"))
        return out
