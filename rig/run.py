"""The scenario runner: the step loop, evaluations, battery cycles, EEPROM read-back and expectations.

One run = one scenario with one learning method on one board (emulated in process, an emulator behind a
pseudo-terminal, or the real robot), logged to one MCAP file (docs/log-format.md). docs/scenarios.md
describes the loop; the protocol is docs/protocol.md.
"""

from __future__ import annotations

import copy
import hashlib
import io
import os
import platform
import struct
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from intelhex import IntelHex, IntelHexError

from rig import log as L
from rig import protocol as P
from rig.check import RunFacts, evaluate_expectations, evaluation_passes
from rig.eeprom_layout import EEPROM_SIZE, SLOT_ADDRS, SLOT_SIZE, XRAM_Q_ADDR, PolicySlot, Stats
from rig.link import LinkError, RobotLink, RobotReset, SlotReply, emu_url, open_port
from rig.power import Power, PowerError, make_power
from rig.scenario import Scenario
from rig.world import BATTERY_RESERVE, Tally, World

CODE_SIZE = 8192  # AT89C52 on-chip flash
FIRMWARE_VERSION_MAJOR = P.FIRMWARE_VERSION_MAJOR  # the protocol version this rig speaks (HELLO must report it)
FLAG_NAMES = ((P.FLAG_BUMP, "BUMP"), (P.FLAG_AT_GOAL, "AT_GOAL"), (P.FLAG_EPISODE_START, "EPISODE_START"),
              (P.FLAG_EPISODE_END, "EPISODE_END"))
LEARN, EVAL = "learn", "eval"


class RigInputError(Exception):
    """Bad input to the rig (exit code 2): missing image or port, a board that does not speak the protocol."""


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
    expectations: list[tuple[str, bool, str]]
    summary: dict
    log_path: Path | None
    eeprom_path: Path | None

    @property
    def failed(self) -> list[str]:
        return [n for n, ok, _ in self.expectations if not ok]


class Reporter:
    """Progress callbacks (the CLI draws a rich progress bar; tests and benchmarks pass this no-op)."""

    def episode_started(self, episode: int, total: int) -> None: ...
    def step(self, episode: int, steps: int, reward: int, energy: int, capacity: int) -> None: ...
    def message(self, text: str) -> None: ...
    def episode_ended(self, summary: dict) -> None: ...  # the /episode/summary message (logged or not)


def firmware_info(path: Path) -> dict[str, str]:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise RigInputError(f"{path}: firmware image not found") from None
    except OSError as e:
        raise RigInputError(f"{path}: cannot read the firmware image: {e.strerror}") from None
    try:
        ih = IntelHex(io.StringIO(raw.decode("ascii")))
    except (IntelHexError, UnicodeDecodeError, ValueError) as e:
        raise RigInputError(f"{path}: not an Intel HEX image: {str(e).splitlines()[0] if str(e) else e}") from None
    if ih.maxaddr() is not None and ih.maxaddr() >= CODE_SIZE:
        raise RigInputError(f"{path}: code up to {ih.maxaddr():#06x} does not fit the {CODE_SIZE}-byte flash")
    size = len(ih)
    return {"path": str(path), "sha256": hashlib.sha256(raw).hexdigest(), "size": str(size)}


def versions() -> dict[str, str]:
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


def flag_names(flags: int) -> list[str]:
    return [n for bit, n in FLAG_NAMES if flags & bit]


def greedy(q: list[int]) -> list[int]:
    return [max(range(P.N_ACTIONS), key=lambda a, c=c: (q[c * 8 + a], -a)) for c in range(len(q) // 8)]


def stats_dict(s: Stats) -> dict:
    return {"episodes": s.episodes, "steps": s.steps, "collisions": s.collisions, "goals": s.goals,
            "reward_sum": s.reward_sum, "recent_episode_steps": s.recent_episode_steps(),
            "ring_head": s.ring_head, "ring_count": s.ring_count, "crc_ok": s.crc_ok}


def compare_stats(robot: dict, world: dict) -> list[str]:
    out = [f"{k}: robot {robot[k]} != world {world[k]}" for k in world if robot[k] != world[k]]
    if not robot["crc_ok"]:
        out.append("statistics record CRC is bad")
    return out


class Runner:
    def __init__(self, scenario: Scenario, method: str, opts: RunOptions, link: RobotLink, power: Power,
                 log: L.LogWriter | L.NullLog, reporter: Reporter | None = None):
        self.sc, self.method, self.opts = scenario, method, opts
        self.link, self.power, self.log = link, power, log
        self.rep = reporter or Reporter()
        self.logging = opts.logging
        self.world: World = scenario.world.make()
        self.shortest = self.world.shortest_path_length()
        self.seed = scenario.learning.seed if opts.seed is None else opts.seed
        self.config = scenario.config(method, self.seed)
        self.capacity = scenario.run.battery_capacity
        self.tally = Tally()
        self.saved_tally = Tally()  # the counts as of the robot's last statistics write to EEPROM
        self.battery_cycle = 0
        self.power_cycles = 0
        self.episode = 0
        self.evaluations: list[Evaluation] = []
        self.converged: Evaluation | None = None
        self.streak: list[Evaluation] = []
        self.max_step_cycles = 0
        self.motor_faults: list[str] = []
        self.motion_errors: list[str] = []
        self.reward_errors: list[str] = []
        self.protocol_errors: list[str] = []
        self.stats_checks: list[tuple[str, list[str]]] = []
        self.policy_checks: list[tuple[int, bool, str]] = []
        self.unexpected_resets: list[str] = []
        self.learn_collisions = 0
        self._faults_seen = 0

    # ---- logging helpers ----
    def t(self) -> int:
        return self.link.now_ns()

    def info(self, text: str, level: int = L.LOG_INFO) -> None:
        self.log.log(self.t(), level, text)
        if level >= L.LOG_WARNING:
            self.rep.message(text)

    # ---- robot I/O with bookkeeping ----
    def handshake(self, reason: str) -> SlotReply:
        """After power-on or reset (BOOT seen): HELLO, CONFIG, LOAD. Returns the LOAD reply."""
        hello = self.link.hello()
        if hello.version_major != FIRMWARE_VERSION_MAJOR:
            raise RigInputError(f"the robot speaks protocol {hello.version_major}.{hello.version_minor}, "
                                f"this rig {FIRMWARE_VERSION_MAJOR}.x")
        self.link.configure(self.config)
        load = self.link.load()
        self.log.message("/power", self.t(), {"event": "load", "battery_cycle": self.battery_cycle,
                                              "reason": reason, "slot": load.slot, "generation": load.generation})
        return load

    def read_q(self, via_link: bool) -> bytes:
        n = self.world.cells * 2 * P.N_ACTIONS
        if not via_link and self.link.probe is not None:
            return self.link.probe.read_xram(XRAM_Q_ADDR, n)
        return self.link.q_read(0, n)

    def log_q(self, phase: str) -> None:
        if not self.logging:
            return
        via_link = self.link.probe is None
        raw = self.read_q(via_link)
        q = list(struct.unpack(f"<{len(raw) // 2}h", raw))
        self.log.message("/learning/q", self.t(), {
            "episode": self.episode, "phase": phase, "source": "q_read" if via_link else "xram",
            "width": self.world.width, "height": self.world.height, "frac_bits": 12, "q": q, "greedy": greedy(q)})

    def eeprom_image(self) -> bytes:
        if self.link.probe is not None:
            return self.link.probe.eeprom_image()
        return self.link.ee_read(0, EEPROM_SIZE)

    def check_stats(self, when: str) -> None:
        robot = stats_dict(Stats.decode(self.link.stats()))
        world = self.tally.as_dict()
        mism = compare_stats(robot, world)
        self.stats_checks.append((f"{when} (battery cycle {self.battery_cycle})", mism))
        self.log.message("/eeprom/stats", self.t(), {"when": when, "battery_cycle": self.battery_cycle,
                                                     "robot": robot, "world": world, "match": not mism,
                                                     "mismatches": mism})
        if mism:
            self.info(f"EEPROM statistics at {when} differ from the world's counts: {'; '.join(mism)}",
                      L.LOG_ERROR)

    # ---- one episode or evaluation ----
    def drive(self, phase: str, step_limit: int) -> tuple[str, int, list[int], int, int]:
        """Drive the robot from the start until the goal, the step limit or a spent battery.
        Returns (ended_by, moves, path cells, collisions, reward sum)."""
        w = self.world
        w.begin_episode()
        learning = phase == LEARN
        expected_mode = P.MODE_LEARNING if learning else P.MODE_BEHAVING
        probe = self.link.probe
        moves = collisions = reward_sum = 0
        path = [w.index(w.pos)]
        flags = P.FLAG_EPISODE_START
        prev_energy = w.energy
        while True:
            if moves > 0:
                if w.at_goal:
                    flags |= P.FLAG_AT_GOAL
                elif moves >= step_limit:
                    flags |= P.FLAG_EPISODE_END
            cell, prox, energy = w.index(w.pos), w.proximity(), w.energy
            t_send = self.t()
            if self.logging:
                self.log.message("/world/state", t_send, self._state(phase, moves, flags, collisions, reward_sum))
                self.log.message("/robot/sensors", t_send, {
                    "episode": self.episode, "step": moves, "phase": phase, "cell": cell, "proximity": prox,
                    "flags": flags, "flag_names": flag_names(flags), "energy": energy})
            before_steps = probe.motor_steps() if probe is not None else None
            reply = self.link.sensor(cell, prox, flags, energy)
            t_ack = self.t()
            self.max_step_cycles = max(self.max_step_cycles, reply.step_cycles)
            if self.logging:
                self.log.message("/robot/action", t_ack, {
                    "episode": self.episode, "step": moves, "phase": phase, "action": reply.action,
                    "action_name": P.DIRECTION_NAMES[reply.action] if reply.action < P.N_ACTIONS else "none",
                    "mode": reply.mode, "reward": reply.reward, "step_cycles": reply.step_cycles})
            if reply.mode != expected_mode:
                self._violation(f"robot reports mode {reply.mode} during {phase} (expected {expected_mode})")
            if not flags & P.FLAG_EPISODE_START:
                expected_reward = (1 if energy > prev_energy else
                                   -1 if energy - prev_energy <= -P.ENERGY_COLLISION_THRESHOLD else 0)
                if reply.reward != expected_reward and len(self.reward_errors) < 20:
                    self.reward_errors.append(f"episode {self.episode} {phase} step {moves}: robot reward "
                                              f"{reply.reward}, energy {prev_energy}->{energy} gives {expected_reward}")
                if learning:
                    self.tally.reward(expected_reward)
                reward_sum += expected_reward
            if flags & (P.FLAG_AT_GOAL | P.FLAG_EPISODE_END):
                if reply.action != P.ACTION_NONE:
                    self._violation(f"robot moved ({reply.action}) after {flag_names(flags)}")
                return ("goal" if flags & P.FLAG_AT_GOAL else "step_limit"), moves, path, collisions, reward_sum
            if not 0 <= reply.action < P.N_ACTIONS:
                self._violation(f"robot answered action {reply.action} to a step that needs a move", abort=True)
            heading = w.heading
            if probe is not None:
                self._check_motion(phase, moves, heading, reply.action, before_steps, probe.motor_steps(), t_ack)
            prev_energy = w.energy
            res = w.step(reply.action)
            moves += 1
            path.append(w.index(w.pos))
            if res.bump:
                collisions += 1
                if learning:
                    self.learn_collisions += 1
            if learning:
                self.tally.move()
            flags = P.FLAG_BUMP if res.bump else 0
            self.rep.step(self.episode, moves, reward_sum, w.energy, self.capacity)
            if w.battery_spent:
                if self.logging:
                    self.log.message("/world/state", self.t(), self._state(phase, moves, 0, collisions, reward_sum))
                return "power", moves, path, collisions, reward_sum

    def _state(self, phase: str, moves: int, flags: int, collisions: int, reward_sum: int) -> dict:
        w = self.world
        return {"episode": self.episode, "step": moves, "phase": phase, "cell": w.index(w.pos), "row": w.pos[0],
                "col": w.pos[1], "heading": w.heading, "energy": w.energy, "bump": bool(flags & P.FLAG_BUMP),
                "at_goal": w.at_goal, "moving_obstacles": [list(c) for c in w.moving_at(w.t)],
                "episode_collisions": collisions, "episode_reward": reward_sum}

    def _check_motion(self, phase, moves, heading, action, before, after, t_ack) -> None:
        exp = P.expected_motor_steps(heading, action)
        delta = (after[0] - before[0], after[1] - before[1])
        faults = self.link.probe.motor_faults()
        if len(faults) < self._faults_seen:  # the list restarted at a power-on
            self._faults_seen = 0
        new_faults = faults[self._faults_seen:]
        self._faults_seen = len(faults)
        ok = delta == exp and not new_faults
        if not ok:
            self.motor_faults.extend(new_faults)
            if delta != exp and len(self.motion_errors) < 20:
                self.motion_errors.append(f"episode {self.episode} {phase} step {moves + 1}: action "
                                          f"{P.DIRECTION_NAMES[action]} from heading {P.DIRECTION_NAMES[heading]} "
                                          f"drove {delta}, expected {exp}")
        if self.logging:
            self.log.message("/robot/motors", t_ack, {
                "episode": self.episode, "step": moves + 1, "phase": phase, "left": after[0], "right": after[1],
                "delta_left": delta[0], "delta_right": delta[1], "expected_left": exp[0],
                "expected_right": exp[1], "heading_before": heading, "ok": ok, "faults": new_faults})

    def _violation(self, text: str, abort: bool = False) -> None:
        if len(self.protocol_errors) < 20:
            self.protocol_errors.append(text)
        self.info(f"protocol violation: {text}", L.LOG_ERROR)
        if abort:
            raise RunAborted(text)

    # ---- battery cycle ----
    def power_cycle(self, reason: str) -> None:
        q_before = self.read_q(via_link=True)
        save = self.link.save()
        self.saved_tally = copy.deepcopy(self.tally)
        self.log.message("/power", self.t(), {"event": "save", "battery_cycle": self.battery_cycle,
                                              "reason": reason, "slot": save.slot, "generation": save.generation})
        self.check_stats("power_off")
        self.log.attachment(f"eeprom-power-off-{self.power_cycles + 1}.bin", self.t(), self.eeprom_image())
        self.log.message("/power", self.t(), {"event": "off", "battery_cycle": self.battery_cycle, "reason": reason})
        self.log.flush()
        self.power.off()
        self.power._wait_off()
        self.link.discard_input()
        self.power.on()
        self.power_cycles += 1
        self.battery_cycle += 1
        self.log.message("/power", self.t(), {"event": "on", "battery_cycle": self.battery_cycle, "reason": reason})
        boot = self.link.wait_boot()
        cause = boot.payload[2] if len(boot.payload) > 2 else None
        self.log.message("/power", self.t(), {"event": "boot", "battery_cycle": self.battery_cycle,
                                              "reason": reason, "reset_cause": cause})
        if cause != P.RESET_POWER_ON:
            self._violation(f"BOOT after a power cycle reports reset cause {cause}, expected POWER_ON")
        load = self.handshake(reason)
        q_after = self.read_q(via_link=True)
        problems = []
        if load.slot != save.slot or load.generation != save.generation:
            problems.append(f"LOAD took slot {load.slot} generation {load.generation}, SAVE wrote slot "
                            f"{save.slot} generation {save.generation}")
        if q_after != q_before:
            diff = sum(a != b for a, b in zip(q_before, q_after, strict=True))
            problems.append(f"policy after LOAD differs from the one before SAVE in {diff} byte(s)")
        identical = not problems
        self.policy_checks.append((self.power_cycles, identical, "; ".join(problems)))
        self.log.message("/power", self.t(), {"event": "policy_check", "battery_cycle": self.battery_cycle,
                                              "reason": reason, "slot": load.slot, "generation": load.generation,
                                              "policy_identical": identical, "detail": "; ".join(problems)})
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
        self.unexpected_resets.append(f"episode {self.episode}: {e}")
        self.info(f"{e}: resynchronising", L.LOG_ERROR)
        self.tally = copy.deepcopy(self.saved_tally)
        self.handshake("resync")
        self.link.start()

    # ---- the run ----
    def evaluate(self) -> Evaluation:
        t0 = self.link.now_s()
        self.link.stop()
        ended, moves, path, collisions, _ = self.drive(EVAL, self.sc.run.eval_step_limit)
        self.link.start()
        ev = Evaluation(len(self.evaluations) + 1, self.episode, path, collisions, ended == "goal", t0,
                        self.link.now_s() - t0, self.tally.steps)
        self.evaluations.append(ev)
        passed = self.evaluation_passes(ev)
        self.streak = [*self.streak, ev] if passed else []
        if self.converged is None and len(self.streak) >= self.sc.run.converged_after:
            self.converged = self.streak[0]
        self.log.message("/evaluation", self.t(), {
            "index": ev.index, "after_episode": ev.after_episode, "path": path, "path_length": ev.length,
            "shortest_path_length": self.shortest, "reached_goal": ev.reached_goal, "collisions": collisions,
            "optimal": ev.reached_goal and ev.length == self.shortest and collisions == 0,
            "converged": self.converged is not None and passed, "t_s": t0, "duration_s": ev.duration_s})
        return ev

    def evaluation_passes(self, ev: Evaluation) -> bool:
        return evaluation_passes(ev.reached_goal, ev.length, self.shortest, self.sc.expect)

    def start(self) -> None:
        w = self.world
        self.log.message("/world/map", self.t(), {
            "width": w.width, "height": w.height, "start": list(w.start), "goal": list(w.goal),
            "start_cell": w.index(w.start), "goal_cell": w.index(w.goal),
            "obstacles": sorted(list(c) for c in w.obstacles),
            "moving": [{"path": [list(c) for c in m.path], "period_steps": m.period_steps, "mode": m.mode}
                       for m in w.moving],
            "shortest_path": w.shortest_path(), "shortest_path_length": self.shortest})
        if self.link.probe is not None:
            boot = self.link.wait_boot()
        else:
            try:  # a real board may have booted long before the rig opened the port
                boot = self.link.wait_boot(0.5)
            except LinkError:
                boot = None
        self.log.message("/power", self.t(), {"event": "boot", "battery_cycle": 0, "reason": "start",
                                              "reset_cause": boot.payload[2] if boot and len(boot.payload) > 2
                                              else None})
        load = self.handshake("start")
        self.link.stats_clear()  # the run's statistics start from zero, like the world's counts
        self.link.start()
        w.energy = self.capacity
        self.info(f"{self.sc.name} [{self.method}]: robot booted (reset cause "
                  f"{boot.payload[2] if boot and len(boot.payload) > 2 else 'unknown'}), "
                  + ("fresh policy" if load.slot == 0xFF else
                     f"policy loaded from slot {'AB'[load.slot]} generation {load.generation}")
                  + f", shortest path {self.shortest} moves")

    def run(self) -> RunResult:
        rs = self.sc.run
        self.start()
        while self.episode < rs.episodes:
            self.episode += 1
            self.rep.episode_started(self.episode, rs.episodes)
            t0 = self.link.now_s()
            try:
                ended, moves, _path, collisions, reward_sum = self.drive(LEARN, rs.step_limit)
            except RobotReset as e:
                self.resync(e)
                ended, moves, collisions, reward_sum = "reset", 0, 0, 0
            if ended in ("goal", "step_limit"):
                self.tally.episode_end(moves, ended == "goal")
                self.saved_tally = copy.deepcopy(self.tally)  # the robot writes its statistics now
            episode_summary = {
                "episode": self.episode, "steps": moves, "ended_by": ended, "reward_sum": reward_sum,
                "collisions": collisions, "reached_goal": ended == "goal", "energy": self.world.energy,
                "t_start_s": t0, "duration_s": self.link.now_s() - t0, "battery_cycle": self.battery_cycle,
                "max_step_cycles": self.max_step_cycles}
            self.log.message("/episode/summary", self.t(), episode_summary)
            self.rep.episode_ended(episode_summary)
            self.log_q(LEARN)
            if ended == "power":
                self.power_cycle("battery")
            if self.episode % rs.evaluate_every == 0:
                if self.world.energy < BATTERY_RESERVE + rs.eval_step_limit * P.ENERGY_MOVE_COST:
                    self.power_cycle("battery")  # not enough for a whole evaluation: a fresh battery first
                self.evaluate()
                if self.converged is not None and rs.stop_on_convergence:
                    break
            if self.episode in rs.cycle_at_episodes:
                self.power_cycle("scheduled")
            if self.world.battery_spent:
                self.power_cycle("battery")
            self.log.flush_if_pending()
        return self.finish()

    def finish(self) -> RunResult:
        save = self.link.save()
        self.saved_tally = copy.deepcopy(self.tally)
        self.log.message("/power", self.t(), {"event": "save", "battery_cycle": self.battery_cycle, "reason": "end",
                                              "slot": save.slot, "generation": save.generation})
        self.check_stats("end")
        policy_problems = self.check_final_policy(save.slot)
        self.log.attachment("eeprom-end.bin", self.t(), self.eeprom_image())
        expectations = self.expectations(policy_problems)
        last = self.evaluations[-1] if self.evaluations else None
        conv = self.converged
        summary = {
            "scenario": self.sc.name, "method": self.method, "episodes": self.episode, "steps": self.tally.steps,
            "robot_time_s": self.link.now_s(),
            "converged_episode": conv.after_episode if conv else None,
            "converged_steps": conv.learn_steps if conv else None,
            "converged_time_s": conv.t_s if conv else None,
            "eval_path_length": last.length if last else None, "shortest_path_length": self.shortest,
            "eval_collisions": last.collisions if last else None, "learning_collisions": self.learn_collisions,
            "power_cycles": self.power_cycles, "max_step_cycles": self.max_step_cycles,
            "motor_faults": len(self.motor_faults) + len(self.motion_errors),
            "ok": all(ok for _, ok, _ in expectations), "failed": [n for n, ok, _ in expectations if not ok]}
        for name, ok, detail in expectations:
            self.log.message("/run/expectation", self.t(), {"name": name, "ok": ok, "detail": detail})
            if not ok:
                self.info(f"expectation {name} failed: {detail}", L.LOG_ERROR)
        self.info(f"run {'passed' if summary['ok'] else 'failed'}: {self.episode} episodes, "
                  f"{self.tally.steps} learning steps, {summary['robot_time_s']:.1f} s robot time")
        self.log.message("/run/summary", self.t(), summary)
        return RunResult(self.sc.name, self.method, summary["ok"], expectations, summary, None, None)

    def check_final_policy(self, slot: int) -> list[str]:
        """The policy downloaded with Q_READ must equal the live table (XRAM, emulated) and the slot just
        saved in EEPROM."""
        problems = []
        q = self.read_q(via_link=True)
        if self.link.probe is not None and q != self.read_q(via_link=False):
            problems.append("Q_READ differs from the Q table in XRAM")
        if slot in (0, 1):
            image = self.eeprom_image()
            base = SLOT_ADDRS[slot]
            ps = PolicySlot.decode(slot, image[base:base + SLOT_SIZE])
            if not ps.valid:
                problems.append(f"EEPROM slot {'AB'[slot]} just saved is not valid ({ps.reason})")
            elif [v for row in ps.q for v in row] != list(struct.unpack(f"<{len(q) // 2}h", q)):
                problems.append(f"EEPROM slot {'AB'[slot]} differs from the downloaded Q table")
        else:
            problems.append(f"SAVE reported slot {slot}")
        return problems

    def expectations(self, policy_problems: list[str]) -> list[tuple[str, bool, str]]:
        """Judged by rig.check.evaluate_expectations, the same function `rig check` applies to a log."""
        last = self.evaluations[-1] if self.evaluations else None
        facts = RunFacts(
            emulated=self.link.probe is not None, episodes=self.episode, shortest=self.shortest,
            protocol_errors=self.protocol_errors, unexpected_resets=self.unexpected_resets,
            reward_errors=self.reward_errors, policy_problems=policy_problems, motion_errors=self.motion_errors,
            motor_faults=self.motor_faults,
            converged_episode=self.converged.after_episode if self.converged else None,
            last_eval=(last.length, last.reached_goal, last.collisions) if last else None,
            stats_checks=self.stats_checks, policy_checks=self.policy_checks,
            max_step_cycles=self.max_step_cycles, power_cycles=self.power_cycles)
        return evaluate_expectations(self.sc.expect, facts)


# ---- files and the whole run --------------------------------------------------------------------------

def _free_name(path: Path) -> Path:
    """path, or the first path-N.ext that does not exist."""
    if not path.exists():
        return path
    n = 2
    while True:
        cand = path.with_name(f"{path.stem}-{n}{path.suffix}")
        if not cand.exists():
            return cand
        n += 1


def output_paths(out: Path, method: str, comparison: bool) -> Path:
    return out.with_name(f"{out.stem}-{method}{out.suffix}") if comparison else out


def run_scenario(sc: Scenario, method: str, opts: RunOptions, reporter: Reporter | None = None,
                 ask: Callable[[str], str] | None = None) -> RunResult:
    """Run one method of a scenario. The log is written to <out>.partial and renamed at the end: over <out>
    when the run passed (or <out> does not exist yet), otherwise to a free <out-stem>.failed[-N].mcap, so
    an existing log is never replaced by a failed run."""
    out = opts.out
    fw = firmware_info(sc.robot.firmware)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_name(out.name + ".partial")
    eeprom_partial = out.with_name(out.stem + ".eeprom.partial")
    if opts.port is None:
        if opts.eeprom is not None:
            eeprom_file, keep_eeprom = opts.eeprom, True
        elif sc.robot.eeprom != "fresh":
            eeprom_file, keep_eeprom = Path(sc.robot.eeprom), True
        else:
            eeprom_file, keep_eeprom = eeprom_partial, False
            if eeprom_partial.exists():
                eeprom_partial.unlink()  # our own leftover from a killed run: a fresh chip is erased
        url = emu_url(sc.robot.firmware, eeprom_file, opts.seed if opts.seed is not None else sc.learning.seed)
        port_desc = "emu://?image=" + str(sc.robot.firmware)
    else:
        url, port_desc, eeprom_file, keep_eeprom = opts.port, opts.port, None, True
    baud = opts.baud or sc.robot.baud
    try:  # before any file is created: a board that cannot be opened leaves nothing behind
        port = open_port(url, baud)
    except LinkError as e:
        if not keep_eeprom and eeprom_partial.exists():
            eeprom_partial.unlink()
        raise RigInputError(str(e)) from None
    log: L.LogWriter | L.NullLog = L.LogWriter(partial, validate=opts.validate_log) if opts.logging else L.NullLog()
    result: RunResult | None = None
    try:
        link = RobotLink(port)
        if opts.logging:
            link.on_tx = lambda t, b: log.message("/serial/tx", t, {"hex": b.hex(), "length": len(b)})
            link.on_rx = lambda t, b: log.message("/serial/rx", t, {"hex": b.hex(), "length": len(b)})
        power = make_power(opts.power, port)
        if ask is not None and hasattr(power, "ask"):
            power.ask = ask
        log.metadata(L.META_SCENARIO, {"name": sc.name, "path": str(sc.path), "text": sc.text,
                                       "sha256": sc.sha256, "method": method})
        log.metadata(L.META_FIRMWARE, fw)
        log.metadata(L.META_VERSIONS, versions())
        log.metadata(L.META_RUN, {"board": "emulated" if link.probe is not None else "real", "port": port_desc,
                                  "baud": str(baud), "power": opts.power,
                                  "seed": str(opts.seed if opts.seed is not None else sc.learning.seed),
                                  "clock_hz": str(link.probe.clock_hz if link.probe is not None else sc.robot.clock_hz)})
        runner = Runner(sc, method, opts, link, power, log, reporter)
        try:
            result = runner.run()
        except RunAborted as e:
            log.log(link.now_ns(), L.LOG_FATAL, f"run aborted: {e}")
            result = RunResult(sc.name, method, False, [("run_completed", False, str(e))], {}, None, None)
        except (LinkError, PowerError) as e:
            log.log(link.now_ns(), L.LOG_FATAL, f"link failure: {e}")
            raise RigInputError(f"{port_desc}: {e}") from None
        except KeyboardInterrupt:
            log.log(link.now_ns(), L.LOG_FATAL, "interrupted")
            raise
    finally:
        try:
            port.close()
        except Exception:  # noqa: BLE001 - closing must not hide the run's outcome
            pass
        log.close()
        final_log = final_eeprom = None
        if opts.logging and partial.exists():
            if result is not None and result.ok:
                final_log = out
            else:
                final_log = out if not out.exists() else _free_name(out.with_name(out.stem + ".failed" + out.suffix))
            os.replace(partial, final_log)
        if not keep_eeprom and eeprom_partial.exists():
            target = (final_log or out).with_suffix(".eeprom.bin")
            if target.exists() and not (result is not None and result.ok):
                target = _free_name(target)
            os.replace(eeprom_partial, target)
            final_eeprom = target
        elif keep_eeprom and eeprom_file is not None:
            final_eeprom = Path(eeprom_file)
        if result is not None:
            result.log_path, result.eeprom_path = final_log, final_eeprom
    return result
