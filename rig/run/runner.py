"""The scenario runner: the episode loop, evaluations, battery cycles, EEPROM read-back.

One run = one scenario with one learning method on one board (emulated in process, an emulator behind a
pseudo-terminal, or the real robot), logged to one MCAP file (docs/log-format.md). The parts: this loop,
the connection to the board (rig/board/connection.py), the run's files (rig/run/runfiles.py) and the judge
(rig/judge/judge.py), which reads every message the loop logs and gives the verdicts. docs/scenarios.md
describes the loop; the protocol is docs/protocol.md.

``run_scenario(scenario, method, RunOptions(out=...))`` is the whole run; it returns a ``RunResult``
(verdicts, summary, log and EEPROM paths).
"""

from __future__ import annotations

import copy
import functools
import hashlib
import io
import platform
import struct
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from intelhex import IntelHex, IntelHexError

from rig import log as L
from rig.board import protocol as P
from rig.board.capabilities import Ability
from rig.board.connection import Connection, RigInputError
from rig.board.eeprom_layout import Q_FRAC_BITS, SLOT_ADDRS, SLOT_HEADER_LEN, Stats
from rig.board.link import LinkError, RobotReset, emu_url
from rig.board.mcu import CODE_SIZE
from rig.board.power import PowerError
from rig.board.protocol import (  # (the step loop: one lookup each)
    FLAG_AT_GOAL,
    FLAG_BUMP,
    FLAG_EPISODE_END,
    FLAG_EPISODE_START,
    N_ACTIONS,
)
from rig.files.inputs import InputError, read_hex
from rig.judge.judge import RESYNC_SUFFIX, Judge, RunFacts, Verdict, flag_names, stats_mismatches
from rig.log import channels as M
from rig.run.places import PARTIAL_SUFFIX, PlaceError
from rig.run.runfiles import RunFiles, run_inputs
from rig.world.grid import BATTERY_RESERVE, Tally, World, reward_from_energy
from rig.world.scenario import START_ERASED, Scenario

READING_EEPROM = "reading back EEPROM"  # Reporter.phase: the EEPROM image (32 KB over the link on a real board)


class RunAborted(Exception):
    """The robot misbehaved so that the run cannot go on (exit code 1)."""


@dataclass
class RunOptions:
    out: Path
    port: str | None = None  # None = the emulated board in process
    baud: int | None = None
    seed: int | None = None
    power: str = "rts"
    logging: bool = True
    validate_log: bool = False
    eeprom: Path | None = None  # override the scenario's EEPROM choice
    line_noise: float | None = None  # emulated board: fraction of the line's bytes damaged (docs/emulator.md)
    line_seed: int = 0
    engine: str | None = None  # emulated board: interp | native (emulator/engines.py); None: $EMULATOR_ENGINE, else the fastest
    # live sinks (rig/view/live.py): each log call goes to the log unchanged, then to them; () = no tap, no cost
    live: tuple = ()
    force: bool = False  # replace a file of another kind at an output's place (rig/files/outputs.py)


@dataclass
class Evaluation:
    index: int
    after_episode: int
    path: list[int]
    collisions: int
    reached_goal: bool
    t_s: float
    duration_s: float
    learn_steps: int  # learning moves done before it

    @property
    def length(self) -> int:
        return len(self.path) - 1


@dataclass
class RunResult:
    scenario: str
    method: str
    ok: bool
    expectations: list[Verdict]
    summary: dict
    log_path: Path | None
    eeprom_path: Path | None
    facts: RunFacts | None = None  # what the judge saw (None: the run was aborted before its end)

    @property
    def failed(self) -> list[str]:
        return [v.name for v in self.expectations if not v.ok]


class Reporter:
    """Progress callbacks (the CLI draws a rich progress bar; tests and benchmarks pass this no-op)."""

    # the topics whose messages go to record() as the runner emits them (logged or not; the messages of every
    # step, /world/state, /robot/sensors and /robot/action, are not offered)
    channels: frozenset[str] = frozenset()

    def episode_started(self, episode: int, total: int) -> None: ...
    def step(self, episode: int, steps: int, reward: int, energy: int, capacity: int) -> None: ...
    def message(self, text: str) -> None: ...
    def episode_ended(self, summary: dict) -> None: ...  # the /episode/summary message (logged or not)
    def record(self, topic: str, t_ns: int, data: dict) -> None: ...  # a message of `channels`
    def phase(self, what: str) -> None: ...  # a part of the run that may take long begins ("reading back EEPROM")


def firmware_info(path: Path) -> dict[str, str]:
    """The image's metadata for the log, from the file read with its bound and checked record by record
    (rig/files/inputs.py: an empty image, one cut short or with a bad checksum is refused, naming the line)."""
    try:
        raw = read_hex(path)
    except InputError as e:
        raise RigInputError(str(e).replace("no such firmware image", "firmware image not found")) from None
    extent = _hex_extent(raw)
    if isinstance(extent, str):
        raise RigInputError(f"{path}: not an Intel HEX image: {extent}")
    size, top = extent
    if top is not None and top >= CODE_SIZE:
        raise RigInputError(f"{path}: code up to {top:#06x} does not fit the {CODE_SIZE}-byte flash")
    return {"path": str(path), "sha256": hashlib.sha256(raw).hexdigest(), "size": str(size)}


@functools.lru_cache(maxsize=8)
def _hex_extent(raw: bytes) -> tuple[int, int | None] | str:
    """(bytes defined, highest address) of a HEX text, or why intelhex refuses it; cached by content, as the
    runs of a sweep read the same image."""
    try:
        ih = IntelHex(io.StringIO(raw.decode("ascii")))
    except (IntelHexError, ValueError) as e:
        return str(e).splitlines()[0] if str(e) else type(e).__name__
    return len(ih), ih.maxaddr()


def versions() -> dict[str, str]:
    """The host software of the run (the log's `versions` metadata)."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:   # (once a process: importlib.metadata reads the installed packages' files)
    import mcap
    import numpy
    out = {"log_format": L.LOG_FORMAT_VERSION, "python": platform.python_version(),
           "mcap": getattr(mcap, "__version__", "?"), "numpy": numpy.__version__}
    try:
        from importlib.metadata import version
        out["rig"] = version("qrobot-rig")
        out["numba"] = version("numba")
    except Exception:  # noqa: BLE001 - an uninstalled checkout still runs
        out.setdefault("rig", "?")
    return out


def greedy(q: list[int]) -> list[int]:
    return [max(range(P.N_ACTIONS), key=lambda a, c=c: (q[c * P.N_ACTIONS + a], -a))
            for c in range(len(q) // P.N_ACTIONS)]


def stats_dict(s: Stats) -> dict:
    return {"episodes": s.episodes, "steps": s.steps, "collisions": s.collisions, "goals": s.goals,
            "reward_sum": s.reward_sum, "recent_episode_steps": s.recent_episode_steps(),
            "ring_head": s.ring_head, "ring_count": s.ring_count, "crc_ok": s.crc_ok}


_MOTORS_TOPIC = M.MOTORS.topic


class Runner:
    """The episode loop. Every message goes through ``emit``: to the log and to the judge."""

    def __init__(self, scenario: Scenario, method: str, opts: RunOptions, board: Connection,
                 log: L.LogWriter | L.NullLog, reporter: Reporter | None = None):
        self.sc, self.method, self.board, self.log = scenario, method, board, log
        self.link, self.caps = board.link, board.caps
        self.rep = reporter or Reporter()
        self._reported = self.rep.channels
        self._report_motors = M.MOTORS.topic in self._reported
        self.logging = opts.logging
        self.coils = self.caps.get(Ability.COILS) if self.caps.has(Ability.COILS) else None
        self.judge = Judge(scenario.expect, scenario.run.converged_after, coils_observed=self.coils is not None)
        self.world: World = scenario.world.make()
        self.shortest = self.world.shortest_path_length()
        self.config = scenario.config(method, scenario.learning.seed if opts.seed is None else opts.seed)
        self.capacity = scenario.run.battery_capacity
        self.tally = Tally()
        self.saved_tally = Tally()  # the counts as of the robot's last statistics write to EEPROM
        self.battery_cycle = 0
        self.episode = 0
        # Evaluations: how many, and only the last `converged_after` of them (the judge's convergence episode
        # is the first of that many passing in a row, so the converged one is among them): none kept per
        # evaluation beyond that.
        self.evaluation_count = 0
        self._recent: deque[Evaluation] = deque(maxlen=scenario.run.converged_after)
        self.converged: Evaluation | None = None
        self.learn_collisions = 0
        self._faults_seen = 0
        self._judge_motors = self.judge.handler(M.MOTORS.topic)
        self.erase_slots = False   # run_scenario: robot.start erased on an EEPROM that may hold a policy

    # ---- the message stream ----
    def t(self) -> int:
        return self.link.now_ns()

    def emit(self, channel: M.Channel, t_ns: int, body: dict) -> list[str]:
        """Log one message and show it to the judge (and to the reporter, if it asks for its channel); returns
        the protocol violations the judge saw in it."""
        if self.logging:
            self.log.message(channel.topic, t_ns, body)
        if channel.topic in self._reported:
            self.rep.record(channel.topic, t_ns, body)
        return self.judge.feed(channel.topic, t_ns, body)

    def attach(self, name: str, data: bytes) -> None:
        self.log.attachment(name, self.t(), data)
        self.judge.attachment(name, data)

    def info(self, text: str, level: int = L.LOG_INFO) -> None:
        t = self.t()
        self.emit(M.RIG_LOG, t, L.log_record(t, level, text))
        if level >= L.LOG_WARNING:
            self.rep.message(text)

    def violations(self, found: list[str]) -> None:
        for text in found:
            self.info(f"protocol violation: {text}", L.LOG_ERROR)

    def power_event(self, event: str, reason: str, **fields) -> list[str]:
        return self.emit(M.POWER, self.t(), {"event": event, "battery_cycle": self.battery_cycle, "reason": reason,
                                             **fields})

    @property
    def power_cycles(self) -> int:
        return self.judge.facts.power_cycles

    # ---- robot I/O with bookkeeping ----
    def handshake(self, reason: str):
        load = self.board.handshake(self.config)
        self.power_event("load", reason, slot=load.slot, generation=load.generation)
        return load

    def read_q(self, via_link: bool) -> bytes:
        return self.board.read_q(self.world.cells * 2 * P.N_ACTIONS, via_link)

    def log_q(self, phase: str) -> None:
        if not self.logging:
            return
        via_link = not self.caps.has(Ability.MEMORY)
        q = list(struct.unpack(f"<{self.world.cells * P.N_ACTIONS}h", self.read_q(via_link)))
        self.emit(M.Q_TABLE, self.t(), {
            "episode": self.episode, "phase": phase, "source": "q_read" if via_link else "xram",
            "width": self.world.width, "height": self.world.height, "frac_bits": Q_FRAC_BITS, "q": q,
            "greedy": greedy(q)})

    def check_stats(self, when: str) -> None:
        robot, world = stats_dict(Stats.decode(self.link.stats())), self.tally.as_dict()
        mism = stats_mismatches(robot, world)
        self.emit(M.EEPROM_STATS, self.t(), {"when": when, "battery_cycle": self.battery_cycle, "robot": robot,
                                             "world": world, "match": not mism, "mismatches": mism})
        if mism:
            self.info(f"EEPROM statistics at {when} differ from the world's counts: {'; '.join(mism)}",
                      L.LOG_ERROR)

    # ---- one episode or evaluation ----
    def drive(self, phase: str, step_limit: int) -> tuple[str, int, list[int], int, int]:
        """Drive the robot from the start until the goal, the step limit or a spent battery (or, learning, a
        reset of the robot: resynchronised, ended_by "reset", the counts of the moves made before it).
        Returns (ended_by, moves, path cells, collisions, reward sum)."""
        w = self.world
        w.begin_episode()
        learning = phase == M.LEARN
        coils = self.coils
        moves = collisions = reward_sum = 0
        path = [w.index(w.pos)]
        flags = FLAG_EPISODE_START
        prev_energy = w.energy
        episode, tally, sensor, now_ns = self.episode, self.tally, self.link.sensor, self.link.now_ns
        # emit, inlined for the messages of every step (thousands per run): to the log, then to the judge
        log = self.log.message if self.logging else None
        judge_sensors, judge_action = self.judge.handler(M.SENSORS.topic), self.judge.handler(M.ACTION.topic)
        state_topic, sensors_topic, action_topic = M.WORLD_STATE.topic, M.SENSORS.topic, M.ACTION.topic
        direction_names = P.DIRECTION_NAMES
        report_step, capacity = self.rep.step, self.capacity
        while True:
            if moves > 0:
                if w.at_goal:
                    flags |= FLAG_AT_GOAL
                elif moves >= step_limit:
                    flags |= FLAG_EPISODE_END
            cell, prox, energy = path[-1], w.proximity(), w.energy   # path[-1]: the cell the robot is on
            t_send = now_ns()
            body = {"episode": episode, "step": moves, "phase": phase, "cell": cell, "proximity": prox,
                    "flags": flags, "flag_names": flag_names(flags), "energy": energy}
            if log is not None:
                log(state_topic, t_send, self._state(phase, moves, cell, flags, collisions, reward_sum))
                log(sensors_topic, t_send, body)
            judge_sensors(body)
            before_steps = coils.motor_steps() if coils is not None else None
            try:
                action, mode, reward, step_cycles = sensor(cell, prox, flags, energy)
            except RobotReset as e:
                if not learning:
                    raise
                # the moves, bumps and rewards before the reset happened: the episode's summary counts them,
                # as the run's collision count does
                self.resync(e)
                return "reset", moves, path, collisions, reward_sum
            t_ack = now_ns()
            body = {"episode": episode, "step": moves, "phase": phase, "action": action,
                    "action_name": direction_names[action] if action < N_ACTIONS else "none", "mode": mode,
                    "reward": reward, "step_cycles": step_cycles}
            if log is not None:
                log(action_topic, t_ack, body)
            found = judge_action(body)
            if found:
                self.violations(found)
            if not flags & FLAG_EPISODE_START:
                expected_reward = reward_from_energy(prev_energy, energy)
                if learning:
                    tally.reward(expected_reward)
                reward_sum += expected_reward
            if flags & (FLAG_AT_GOAL | FLAG_EPISODE_END):
                return ("goal" if flags & FLAG_AT_GOAL else "step_limit"), moves, path, collisions, reward_sum
            if not 0 <= action < N_ACTIONS:
                raise RunAborted(f"robot answered action {action} to a step that needs a move")
            if coils is not None:
                self._motion(phase, moves, w.heading, action, before_steps, coils.motor_steps(), t_ack)
            prev_energy = w.energy
            bump = w.move(action)
            moves += 1
            path.append(w.index(w.pos))
            if bump:
                collisions += 1
                if learning:
                    self.learn_collisions += 1
            if learning:
                tally.move()
            flags = FLAG_BUMP if bump else 0
            report_step(episode, moves, reward_sum, w.energy, capacity)
            if w.battery_spent:
                if log is not None:
                    self.emit(M.WORLD_STATE, self.t(), self._state(phase, moves, path[-1], 0, collisions, reward_sum))
                return "power", moves, path, collisions, reward_sum

    def _state(self, phase: str, moves: int, cell: int, flags: int, collisions: int, reward_sum: int) -> dict:
        w = self.world
        pos = w.pos
        return {"episode": self.episode, "step": moves, "phase": phase, "cell": cell, "row": pos[0], "col": pos[1],
                "heading": w.heading, "energy": w.energy, "bump": bool(flags & P.FLAG_BUMP), "at_goal": w.at_goal,
                "moving_obstacles": [list(c) for c in w.moving_at(w.t)] if w.moving else [],
                "episode_collisions": collisions, "episode_reward": reward_sum}

    def _motion(self, phase, moves, heading, action, before, after, t_ack) -> None:
        exp = P.expected_motor_steps(heading, action)
        delta = (after[0] - before[0], after[1] - before[1])
        faults = self.coils.motor_faults()
        if len(faults) < self._faults_seen:  # the list restarted at a power-on
            self._faults_seen = 0
        new_faults = faults[self._faults_seen:]
        self._faults_seen = len(faults)
        body = {"episode": self.episode, "step": moves + 1, "phase": phase, "left": after[0], "right": after[1],
                "delta_left": delta[0], "delta_right": delta[1], "expected_left": exp[0], "expected_right": exp[1],
                "heading_before": heading, "ok": delta == exp and not new_faults, "faults": new_faults}
        # emit, inlined (a message every step): the judge's motor check finds no protocol violation
        if self.logging:
            self.log.message(_MOTORS_TOPIC, t_ack, body)
        if self._report_motors:
            self.rep.record(_MOTORS_TOPIC, t_ack, body)
        self._judge_motors(body)

    # ---- battery cycle ----
    def power_cycle(self, reason: str) -> None:
        q_before = self.read_q(via_link=True)
        save = self.link.save()
        self.saved_tally = copy.deepcopy(self.tally)
        self.power_event("save", reason, slot=save.slot, generation=save.generation)
        self.check_stats("power_off")
        self.rep.phase(READING_EEPROM)
        self.attach(M.eeprom_power_off(self.power_cycles + 1), self.board.eeprom_image())
        self.power_event("off", reason)
        self.log.flush()
        self.board.power_cut()
        self.battery_cycle += 1
        self.power_event("on", reason)
        boot = self.link.wait_boot(lost_ok=True)
        if boot is None:  # the BOOT frame was damaged on the line: HELLO tells the reset cause
            cause = self.link.hello().reset_cause
        else:
            cause = boot.payload[2] if len(boot.payload) > 2 else None
        self.violations(self.power_event("boot", reason, reset_cause=cause))
        load = self.handshake(reason)
        problems = self.judge.policy_cycle_problems(load.slot, load.generation, q_before, self.read_q(via_link=True))
        self.power_event("policy_check", reason, slot=load.slot, generation=load.generation,
                         policy_identical=not problems, detail="; ".join(problems))
        if problems:
            self.info(f"power cycle {self.power_cycles}: {'; '.join(problems)}", L.LOG_ERROR)
        else:
            self.info(f"power cycle {self.power_cycles} ({reason}): policy slot {load.slot} generation "
                      f"{load.generation} restored")
        self.link.start()
        self.world.energy = self.capacity  # a fresh battery

    def resync(self, e: RobotReset) -> None:
        """The robot reset on its own: its RAM (Q table, counts since the last EEPROM write) is gone.
        Resynchronise: HELLO, CONFIG, LOAD, START, and roll the world's counts back to the last write."""
        self.info(f"{e}{RESYNC_SUFFIX}", L.LOG_ERROR)
        self.tally = copy.deepcopy(self.saved_tally)
        self.handshake("resync")
        self.link.start()

    # ---- the run ----
    def evaluate(self) -> Evaluation:
        self.rep.phase("evaluation")
        t0 = self.link.now_s()
        self.link.stop()
        ended, moves, path, collisions, _ = self.drive(M.EVAL, self.sc.run.eval_step_limit)
        self.link.start()
        self.evaluation_count += 1
        ev = Evaluation(self.evaluation_count, self.episode, path, collisions, ended == "goal", t0,
                        self.link.now_s() - t0, self.tally.steps)
        self._recent.append(ev)
        self.emit(M.EVALUATION, self.t(), {
            "index": ev.index, "after_episode": ev.after_episode, "path": path, "path_length": ev.length,
            "shortest_path_length": self.shortest, "reached_goal": ev.reached_goal, "collisions": collisions,
            "optimal": ev.reached_goal and ev.length == self.shortest and collisions == 0,
            "converged": self.judge.converges_with(ev.reached_goal, ev.length), "t_s": t0,
            "duration_s": ev.duration_s})
        if self.converged is None and (episode := self.judge.facts.converged_episode) is not None:
            self.converged = next(e for e in self._recent if e.after_episode == episode)
        return ev

    def start(self) -> None:
        w = self.world
        self.emit(M.WORLD_MAP, self.t(), {
            "width": w.width, "height": w.height, "start": list(w.start), "goal": list(w.goal),
            "start_cell": w.index(w.start), "goal_cell": w.index(w.goal),
            "obstacles": sorted(list(c) for c in w.obstacles),
            "moving": [{"path": [list(c) for c in m.path], "period_steps": m.period_steps, "mode": m.mode}
                       for m in w.moving],
            "shortest_path": w.shortest_path(), "shortest_path_length": self.shortest})
        boot = self.board.first_boot()
        cause = boot.payload[2] if boot and len(boot.payload) > 2 else None
        self.power_event("boot", "start", reset_cause=cause)
        if self.erase_slots:
            self.erase_policy_slots()
        load = self.handshake("start")
        self.link.stats_clear()  # the run's statistics start from zero, like the world's counts
        self.link.start()
        w.energy = self.capacity
        self.info(f"{self.sc.name} [{self.method}]: robot booted (reset cause "
                  f"{cause if cause is not None else 'unknown'}), "
                  + ("fresh policy" if load.slot == 0xFF else
                     f"policy loaded from slot {'AB'[load.slot]} generation {load.generation}")
                  + f", shortest path {self.shortest} moves")

    def erase_policy_slots(self) -> None:
        """robot.start: erased on a board whose EEPROM may hold an earlier run's policy (a served or real
        board, a kept EEPROM file): both slot headers written erased (0xFF, as a blank chip), so LOAD finds none."""
        for addr in SLOT_ADDRS:
            self.link.ee_write(addr, b"\xff" * SLOT_HEADER_LEN)
        self.info("policy slots A and B erased (robot.start: erased; `robot.start: keep` loads what the EEPROM holds)")

    def run(self) -> RunResult:
        rs = self.sc.run
        self.start()
        while self.episode < rs.episodes:
            self.episode += 1
            self.rep.episode_started(self.episode, rs.episodes)
            t0 = self.link.now_s()
            ended, moves, _path, collisions, reward_sum = self.drive(M.LEARN, rs.step_limit)
            if ended in ("goal", "step_limit"):
                self.tally.episode_end(moves, ended == "goal")
                self.saved_tally = copy.deepcopy(self.tally)  # the robot writes its statistics now
            episode_summary = {
                "episode": self.episode, "steps": moves, "ended_by": ended, "reward_sum": reward_sum,
                "collisions": collisions, "reached_goal": ended == "goal", "energy": self.world.energy,
                "t_start_s": t0, "duration_s": self.link.now_s() - t0, "battery_cycle": self.battery_cycle,
                "max_step_cycles": self.judge.facts.max_step_cycles}
            self.emit(M.EPISODE_SUMMARY, self.t(), episode_summary)
            self.rep.episode_ended(episode_summary)
            self.log_q(M.LEARN)
            if ended == "power":
                self.power_cycle("battery")
            if self.episode % rs.evaluate_every == 0:
                if self.world.energy < BATTERY_RESERVE + rs.eval_step_limit * P.ENERGY_MOVE_COST:
                    self.power_cycle("battery")  # not enough for a whole evaluation: a fresh battery first
                self.evaluate()
                if self.judge.facts.converged_episode is not None and rs.stop_on_convergence:
                    break
            if self.episode in rs.cycle_at_episodes:
                self.power_cycle("scheduled")
            if self.world.battery_spent:
                self.power_cycle("battery")
            self.log.flush_if_pending()
        return self.finish()

    def finish(self) -> RunResult:
        self.rep.phase("saving the policy and checking it")
        save = self.link.save()
        self.saved_tally = copy.deepcopy(self.tally)
        self.power_event("save", "end", slot=save.slot, generation=save.generation)
        self.check_stats("end")
        # The policy downloaded with Q_READ must equal the live table (XRAM, when the board shows it) and
        # the slot just saved in the EEPROM image at the end.
        self.judge.final_policy(self.read_q(via_link=True),
                                self.read_q(via_link=False) if self.caps.has(Ability.MEMORY) else None)
        self.rep.phase(READING_EEPROM)
        self.attach(M.EEPROM_END, self.board.eeprom_image())
        expectations = self.judge.verdicts()
        f, last, conv = self.judge.facts, (self._recent[-1] if self._recent else None), self.converged
        failed = [v.name for v in expectations if not v.ok]
        summary = {
            "scenario": self.sc.name, "method": self.method, "episodes": self.episode, "steps": self.tally.steps,
            "robot_time_s": self.link.now_s(),
            "converged_episode": conv.after_episode if conv else None,
            "converged_steps": conv.learn_steps if conv else None,
            "converged_time_s": conv.t_s if conv else None,
            "eval_path_length": last.length if last else None, "shortest_path_length": self.shortest,
            "eval_collisions": last.collisions if last else None, "learning_collisions": self.learn_collisions,
            "power_cycles": self.power_cycles, "max_step_cycles": f.max_step_cycles,
            "motor_faults": f.motor_fault_count + len(f.motion_errors),
            "link": self.link.counters.as_dict(), "line_faults": self.board.line_faults,
            "ok": not failed, "failed": failed}
        self.emit(M.LINK_HEALTH, self.t(), {
            "event": "total", "command": None, "seq": None, "attempts": None, "reasons": [],
            "counters": summary["link"], "line_faults": summary["line_faults"]})
        for v in expectations:
            self.emit(M.EXPECTATION, self.t(), v.record())
            if not v.ok:
                self.info(f"expectation {v.name} failed: {v.detail}", L.LOG_ERROR)
        self.info(f"run {'passed' if summary['ok'] else 'failed'}: {self.episode} episodes, "
                  f"{self.tally.steps} learning steps, {summary['robot_time_s']:.1f} s robot time")
        self.emit(M.RUN_SUMMARY, self.t(), summary)
        return RunResult(self.sc.name, self.method, summary["ok"], expectations, summary, None, None, f)


# ---- the whole run --------------------------------------------------------------------------------------

def run_scenario(sc: Scenario, method: str, opts: RunOptions, reporter: Reporter | None = None,
                 ask: Callable[[str], str] | None = None) -> RunResult:
    """Run one method of a scenario; the files are named and kept as rig/run/runfiles.py says. The places
    written are checked before the board is opened (rig/run/places.py); another run's .partial is never
    reused. A write error during the run ends it with RigInputError naming the file; the .partial then
    keeps every chunk completed before it."""
    fw = firmware_info(sc.robot.firmware)
    if opts.seed is not None and (problem := P.seed_problem(opts.seed)):
        raise RigInputError(f"--seed {problem}")
    if opts.line_noise and opts.port is not None:
        raise RigInputError("--line-noise damages the emulated line; it cannot be used with --port")
    if opts.engine is not None and opts.port is not None:
        raise RigInputError("--engine picks the emulated board's engine; it cannot be used with --port")
    seed = opts.seed if opts.seed is not None else sc.learning.seed
    try:
        files = RunFiles.plan(opts.out, opts.port is None, opts.eeprom, sc.robot.eeprom, opts.logging,
                              f"{sc.path}: robot.eeprom", run_inputs(sc), opts.force)
    except PlaceError as e:
        raise RigInputError(str(e)) from None
    rep = reporter or Reporter()
    if files.displaced is not None:
        rep.message(f"{files.displaced} is another run's log (killed or still running; `rig recover` "
                    f"it): this run writes {files.partial_log}")
    if opts.port is None:
        url = emu_url(sc.robot.firmware, files.eeprom, seed, opts.line_noise, opts.line_seed, opts.engine)
        port_desc = "emu://?image=" + str(sc.robot.firmware)
    else:
        url = port_desc = opts.port
    baud = opts.baud or sc.robot.baud
    log = _open_log(files, opts)
    if opts.live:
        from rig.view.live import LiveTap
        log = LiveTap(log, opts.live)
    try:  # a board that cannot be opened leaves nothing behind
        board = Connection(url, baud, opts.power, ask)
    except (LinkError, PowerError) as e:
        log.close()
        files.abandon()
        raise RigInputError(str(e)) from None
    result: RunResult | None = None
    failure: str | None = None   # a write error: reported once the files are in order
    try:
        _log_header(log, sc, method, opts, board, fw, port_desc, baud, seed)
        runner = Runner(sc, method, opts, board, log, rep)
        # a fresh emulated EEPROM is blank already: erasing it would only add traffic to the log
        runner.erase_slots = sc.robot.start == START_ERASED and (opts.port is not None or files.keep_eeprom)
        result = _judged_run(runner, port_desc)
    except (L.LogError, OSError) as e:   # the log or the EEPROM file could not be written
        failure = (f"{e}" if isinstance(e, L.LogError) else
                   f"{getattr(e, 'filename', None) or 'a file'}: write failed: {e.strerror or e}") + "; the run stopped"
    finally:
        result, failure, log_path = _close_run(board, log, files, opts, result, failure)
    if failure is not None:
        kept = (f"; {log_path} keeps what was written (rig recover {log_path})"
                if log_path is not None and log_path.suffix == PARTIAL_SUFFIX else "")
        raise RigInputError(failure + kept)
    return result


def _open_log(files: RunFiles, opts: RunOptions) -> L.LogWriter | L.NullLog:
    """The log, its header written: a disk that cannot take it fails before the board runs."""
    try:
        return L.LogWriter(files.partial_log, validate=opts.validate_log) if opts.logging else L.NullLog()
    except L.LogError as e:
        files.abandon()
        raise RigInputError(f"--out {opts.out}: {e}") from None


def _log_header(log, sc: Scenario, method: str, opts: RunOptions, board: Connection, fw: dict, port_desc: str,
                baud: int, seed: int) -> None:
    """The link's traffic to the log (with logging on), and the run's metadata records."""
    link = board.link
    if opts.logging:   # (twice every step: the topics and the writer's method looked up once)
        message, tx, rx = log.message, M.SERIAL_TX.topic, M.SERIAL_RX.topic
        link.on_tx = lambda t, b: message(tx, t, {"hex": b.hex(), "length": len(b)})
        link.on_rx = lambda t, b: message(rx, t, {"hex": b.hex(), "length": len(b)})
        link.on_retry = lambda t, d: log.message(M.LINK_HEALTH.topic, t, {"event": "retry", **d,
                                                                           "line_faults": None})
    log.metadata(L.META_SCENARIO, {"name": sc.name, "path": str(sc.path), "text": sc.text,
                                   "sha256": sc.sha256, "method": method})
    log.metadata(L.META_FIRMWARE, fw)
    log.metadata(L.META_VERSIONS, versions())
    log.metadata(L.META_RUN, {"board": board.caps.board, "port": port_desc, "baud": str(baud),
                              "power": opts.power, "seed": str(seed),
                              "clock_hz": str(board.clock_hz or sc.robot.clock_hz),
                              **({"line_noise": repr(opts.line_noise), "line_seed": str(opts.line_seed)}
                                 if opts.line_noise else {})})


def _judged_run(runner: Runner, port_desc: str) -> RunResult:
    """The runner's run; a run the robot aborted is a failed run, a link that failed is bad input."""
    log, link = runner.log, runner.link
    try:
        return runner.run()
    except RunAborted as e:
        log.log(link.now_ns(), L.LOG_FATAL, f"run aborted: {e}")
        return RunResult(runner.sc.name, runner.method, False, [Verdict.of("run_completed", False, str(e))], {},
                         None, None)
    except (LinkError, PowerError) as e:
        log.log(link.now_ns(), L.LOG_FATAL, f"link failure: {e}")
        raise RigInputError(f"{port_desc}: {e}") from None
    except KeyboardInterrupt:
        log.log(link.now_ns(), L.LOG_FATAL, "interrupted")
        raise


def _close_run(board: Connection, log, files: RunFiles, opts: RunOptions, result: RunResult | None,
               failure: str | None) -> tuple[RunResult | None, str | None, Path | None]:
    """Close the board (the emulated board saves its EEPROM file now) and the log, and put the files where
    rig/run/runfiles.py says: (the result, or None after a write error; the failure; the log's path)."""
    not_saved = board.close()
    if not_saved and failure is None and files.keep_eeprom and files.eeprom is not None:
        failure = f"{files.eeprom}: the EEPROM file was not saved: {not_saved}"
    log.close()
    write_error = getattr(log, "write_error", None)
    if write_error:
        result = None
        failure = failure or f"{files.partial_log}: {write_error}; the run stopped"
    passed = result is not None and result.ok
    log_path, eeprom_path = files.finish(opts.logging, passed, keep_partial=bool(write_error))
    if result is not None:
        result.log_path, result.eeprom_path = log_path, eeprom_path
    return result, failure, log_path
