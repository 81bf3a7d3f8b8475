"""TEST DATA: small synthetic run logs written through the real writer (rig/log/writer.py) and channel schemas.

Nothing here talks to a board. A plain tabular Q-learner in Python drives the real grid world (rig/world/grid.py)
through the message sequence the runner writes (docs/log-format.md), so the viewer, the plots and the checks
can be tested before (and independently of) the firmware and the emulator. The log says so itself: the
firmware record's path is ``synthetic-test-data`` and the run record's port is ``synthetic://``.
"""

from __future__ import annotations

import random
import struct
from pathlib import Path

from rig import log as L
from rig.board import protocol as P
from rig.board.eeprom_layout import EEPROM_SIZE, Q_FRAC_BITS, SLOT_ADDRS, SLOT_HEADER_LEN
from rig.board.link import LinkCounters
from rig.board.mcu import CLOCK_HZ, STEP_BUDGET_CYCLES
from rig.judge.judge import NOT_OBSERVABLE, flag_names
from rig.log import channels as M
from rig.world.grid import Tally, reward_from_energy
from rig.world.scenario import parse_scenario

SCENARIO_TEXT = """\
# TEST DATA for tests/support/synthlog.py: a 5x5 world with one obstacle.
name: synthetic-5x5
description: synthetic test scenario (no board)
world:
  map: |
    ....G
    .....
    ..#..
    .....
    S....
robot:
  firmware: synthetic.ihx
  baud: 57600
learning:
  method: improved
  alpha: 0.5
  gamma: 0.9
  temperature: 0.125
  seed: 1
  shaping: 0.25
run:
  episodes: 40
  step_limit: 40
  evaluate_every: 5
  converged_after: 1
  battery:
    capacity: 400
    cycle_at_episodes: [10]
expect:
  converged_within: 40
  eval_path: shortest
  eval_no_collisions: true
  eeprom_stats_match: true
  policy_preserved: true
  step_cycles_max: {budget}
  no_motor_faults: true
""".replace("{budget}", str(STEP_BUDGET_CYCLES))

Q_ONE = 4096  # Q3.12
STEP_NS = 180_000_000  # emulated time a step takes (SENSOR write to ACK and the move)
BASE_STEP_CYCLES = 1900
LEARNER_STEP_COST = 0.05  # the synthetic learner's own cost per move, so that it prefers short paths


def _greedy(q: list[int]) -> list[int]:
    return [max(range(P.N_ACTIONS), key=lambda a, c=c: (q[c * 8 + a], -a)) for c in range(len(q) // 8)]


def write_synthetic_log(path: str | Path, *, scenario_text: str = SCENARIO_TEXT, method: str = "improved",
                        seed: int = 7, board: str = "emulated", stats_fault_at_episode: int | None = None,
                        motor_fault_at_episode: int | None = None, step_cycles_jitter: int = 0,
                        learn_rate: float = 0.5, lie_about: tuple[str, ...] = (), validate: bool = False) -> Path:
    """Write a synthetic run log; returns its path. The faults make the matching expectation fail:
    stats_fault_at_episode makes the robot's EEPROM statistics miss one episode from then on,
    motor_fault_at_episode makes one move of that episode drive a wrong half-step count; lie_about names
    expectations whose logged verdict is inverted (a rig that judged wrongly).

    The verdicts it logs are what this synthetic run knows of itself (the faults it injected, its own
    evaluations, counts and cycles), written here without the rig's judge, so `rig check` re-judging the log
    is compared with an independent record."""
    path = Path(path)
    sc = parse_scenario(scenario_text, "scenarios/synthetic-5x5.yaml")
    world = sc.world.make()
    rs = sc.run
    rng = random.Random(seed)
    jitter = random.Random(seed + 1)  # timing noise of a real board, independent of the learner's choices
    shortest = world.shortest_path_length()
    n = world.cells * P.N_ACTIONS
    qf = [0.0] * n
    tally = Tally()
    t = [1_000_000]
    tx_seq = [0]
    motors = [0, 0]

    def now() -> int:
        return t[0]

    def advance(ns: int = STEP_NS) -> None:
        t[0] += ns

    def qraw() -> list[int]:
        return [max(-32768, min(32767, round(v * Q_ONE))) for v in qf]

    truth = {"motion_faults": 0, "stats_mismatches": 0, "streak": 0, "streak_start": None, "converged": None,
             "last_eval": None}  # what this run did, for the verdicts it logs
    with L.LogWriter(path, validate=validate) as w:
        def emit(channel: M.Channel, t_ns: int, data: dict) -> None:
            w.message(channel.topic, t_ns, data)

        w.metadata(L.META_SCENARIO, {"name": sc.name, "path": str(sc.path), "text": sc.text, "sha256": sc.sha256,
                                     "method": method})
        w.metadata(L.META_FIRMWARE, {"path": "synthetic-test-data", "sha256": "0" * 64, "size": "0"})
        w.metadata(L.META_VERSIONS, {"log_format": L.LOG_FORMAT_VERSION, "rig": "test"})
        w.metadata(L.META_RUN, {"board": board, "port": "synthetic://", "baud": "57600", "seed": str(seed),
                                "clock_hz": str(CLOCK_HZ)})
        emit(M.WORLD_MAP, now(), {
            "width": world.width, "height": world.height, "start": list(world.start), "goal": list(world.goal),
            "start_cell": world.index(world.start), "goal_cell": world.index(world.goal),
            "obstacles": sorted(list(c) for c in world.obstacles),
            "moving": [{"path": [list(c) for c in m.path], "period_steps": m.period_steps, "mode": m.mode}
                       for m in world.moving],
            "shortest_path": world.shortest_path(), "shortest_path_length": shortest})
        emit(M.POWER, now(), {"event": "boot", "battery_cycle": 0, "reason": "start", "reset_cause": 1})
        emit(M.POWER, now(), {"event": "load", "battery_cycle": 0, "reason": "start", "slot": 255,
                                    "generation": 0})
        w.log(now(), L.LOG_INFO, "synthetic run started")
        world.energy = rs.battery_capacity
        episode = 0
        battery_cycle = 0
        power_cycles = 0
        max_cycles = 0
        converged = False
        stats_offset = 0

        def serial(payload: bytes) -> None:
            tx_seq[0] = tx_seq[0] % 255 + 1
            frame = P.encode_frame(P.T_SENSOR, tx_seq[0], payload)
            emit(M.SERIAL_TX, now(), {"hex": frame.hex(), "length": len(frame)})

        def drive(phase: str, limit: int) -> tuple[str, int, list[int], int, int]:
            nonlocal max_cycles
            world.begin_episode()
            moves = collisions = reward_sum = 0
            path = [world.index(world.pos)]
            flags = P.FLAG_EPISODE_START
            prev_energy = world.energy
            prev_cell = prev_action = None
            while True:
                if moves > 0:
                    if world.at_goal:
                        flags |= P.FLAG_AT_GOAL
                    elif moves >= limit:
                        flags |= P.FLAG_EPISODE_END
                cell, energy = world.index(world.pos), world.energy
                emit(M.WORLD_STATE, now(), {
                    "episode": episode, "step": moves, "phase": phase, "cell": cell, "row": world.pos[0],
                    "col": world.pos[1], "heading": world.heading, "energy": energy,
                    "bump": bool(flags & P.FLAG_BUMP), "at_goal": world.at_goal,
                    "moving_obstacles": [list(c) for c in world.moving_at(world.t)],
                    "episode_collisions": collisions, "episode_reward": reward_sum})
                emit(M.SENSORS, now(), {
                    "episode": episode, "step": moves, "phase": phase, "cell": cell, "proximity": world.proximity(),
                    "flags": flags, "flag_names": flag_names(flags),
                    "energy": energy})
                serial(P.encode_sensor(cell, world.proximity(), flags, energy))
                reward = 0
                if not flags & P.FLAG_EPISODE_START:
                    reward = reward_from_energy(prev_energy, energy)
                    reward_sum += reward
                    if phase == "learn":
                        tally.reward(reward)
                        target = reward - LEARNER_STEP_COST + sc.learning.gamma * max(qf[cell * 8:cell * 8 + 8])
                        i = prev_cell * 8 + prev_action
                        qf[i] += learn_rate * (target - qf[i])
                end = bool(flags & (P.FLAG_AT_GOAL | P.FLAG_EPISODE_END))
                if end:
                    action = P.ACTION_NONE
                elif phase == "learn" and rng.random() < 0.3:
                    action = rng.randrange(P.N_ACTIONS)
                else:
                    row = qf[cell * 8:cell * 8 + 8]
                    best = max(row)
                    action = min(a for a in range(8) if row[a] == best) if phase == "eval" else \
                        rng.choice([a for a in range(8) if row[a] == best])
                cycles = BASE_STEP_CYCLES + (jitter.randrange(step_cycles_jitter + 1) if step_cycles_jitter else 0) + \
                    (cell % 7) * 11
                max_cycles = max(max_cycles, cycles)
                advance()
                emit(M.ACTION, now(), {
                    "episode": episode, "step": moves, "phase": phase, "action": action,
                    "action_name": P.DIRECTION_NAMES[action] if action < 8 else "none",
                    "mode": P.MODE_LEARNING if phase == "learn" else P.MODE_BEHAVING, "reward": reward,
                    "step_cycles": cycles})
                emit(M.SERIAL_RX, now(), {"hex": f"7e04810{tx_seq[0] % 10}{action:02x}", "length": 5})
                if end:
                    return ("goal" if flags & P.FLAG_AT_GOAL else "step_limit"), moves, path, collisions, reward_sum
                exp = P.expected_motor_steps(world.heading, action)
                delta = exp
                if motor_fault_at_episode == episode and moves == 2:
                    delta = (exp[0] + 1, exp[1])
                motors[0] += delta[0]
                motors[1] += delta[1]
                ok = delta == exp
                truth["motion_faults"] += not ok
                emit(M.MOTORS, now(), {
                    "episode": episode, "step": moves + 1, "phase": phase, "left": motors[0], "right": motors[1],
                    "delta_left": delta[0], "delta_right": delta[1], "expected_left": exp[0],
                    "expected_right": exp[1], "heading_before": world.heading, "ok": ok, "faults": []})
                prev_energy = world.energy
                prev_cell, prev_action = cell, action
                res = world.step(action)
                moves += 1
                path.append(world.index(world.pos))
                if res.bump:
                    collisions += 1
                if phase == "learn":
                    tally.move()
                flags = P.FLAG_BUMP if res.bump else 0

        def stats(when: str) -> None:
            world_counts = tally.as_dict()
            robot = dict(world_counts, ring_head=len(tally.ring) % 8, ring_count=len(tally.ring), crc_ok=True)
            robot["episodes"] -= stats_offset
            mism = [f"{k}: robot {robot[k]} != world {world_counts[k]}" for k in world_counts
                    if robot[k] != world_counts[k]]
            truth["stats_mismatches"] += bool(mism)
            emit(M.EEPROM_STATS, now(), {"when": when, "battery_cycle": battery_cycle, "robot": robot,
                                               "world": world_counts, "match": not mism, "mismatches": mism})

        def image(slot: int, generation: int) -> bytes:
            """An EEPROM image holding the current table in a valid policy slot (docs/eeprom-layout.md)."""
            cells = world.cells
            data = struct.pack(f"<{n}h", *qraw()) + bytes(cells * 8) + bytes(cells)
            head = struct.pack("<HHBBBB", generation, len(data), world.width, world.height, 1, 0)
            slot_bytes = head + struct.pack("<H", P.crc16(head + data)) + bytes(SLOT_HEADER_LEN - 10) + data
            img = bytearray(b"\xff" * EEPROM_SIZE)
            img[SLOT_ADDRS[slot]:SLOT_ADDRS[slot] + len(slot_bytes)] = slot_bytes
            return bytes(img)

        evaluations = []
        while episode < rs.episodes:
            episode += 1
            t0 = now()
            ended, moves, _path, collisions, reward_sum = drive("learn", rs.step_limit)
            tally.episode_end(moves, ended == "goal")
            if stats_fault_at_episode is not None and episode >= stats_fault_at_episode:
                stats_offset = 1
            emit(M.EPISODE_SUMMARY, now(), {
                "episode": episode, "steps": moves, "ended_by": ended, "reward_sum": reward_sum,
                "collisions": collisions, "reached_goal": ended == "goal", "energy": world.energy,
                "t_start_s": t0 / 1e9, "duration_s": (now() - t0) / 1e9, "battery_cycle": battery_cycle,
                "max_step_cycles": max_cycles})
            q = qraw()
            emit(M.Q_TABLE, now(), {"episode": episode, "phase": "learn", "source": "xram",
                                             "width": world.width, "height": world.height, "frac_bits": Q_FRAC_BITS,
                                             "q": q, "greedy": _greedy(q)})
            if episode % rs.evaluate_every == 0:
                t_ev = now()
                ended, moves, eval_path, collisions, _ = drive("eval", rs.eval_step_limit)
                passed = ended == "goal" and moves <= shortest + (sc.expect.eval_path_within or 0)
                converged = converged or passed
                evaluations.append(passed)
                # convergence: the first of converged_after passing evaluations in a row (docs/scenarios.md)
                if passed:
                    truth["streak_start"] = episode if truth["streak"] == 0 else truth["streak_start"]
                    truth["streak"] += 1
                else:
                    truth["streak"], truth["streak_start"] = 0, None
                if truth["converged"] is None and truth["streak"] >= rs.converged_after:
                    truth["converged"] = truth["streak_start"]
                truth["last_eval"] = (moves, passed, collisions)
                emit(M.EVALUATION, now(), {
                    "index": len(evaluations), "after_episode": episode, "path": eval_path, "path_length": moves,
                    "shortest_path_length": shortest, "reached_goal": ended == "goal", "collisions": collisions,
                    "optimal": passed and collisions == 0, "converged": converged and passed,
                    "t_s": t_ev / 1e9, "duration_s": (now() - t_ev) / 1e9})
                if converged and rs.stop_on_convergence and passed:
                    break
            if episode in rs.cycle_at_episodes:
                emit(M.POWER, now(), {"event": "save", "battery_cycle": battery_cycle, "reason": "scheduled",
                                            "slot": power_cycles % 2, "generation": power_cycles + 1})
                stats("power_off")
                w.attachment(M.eeprom_power_off(power_cycles + 1), now(), image(power_cycles % 2, power_cycles + 1))
                emit(M.POWER, now(), {"event": "off", "battery_cycle": battery_cycle, "reason": "scheduled"})
                advance(500_000_000)
                power_cycles += 1
                battery_cycle += 1
                for ev in ("on", "boot", "load", "policy_check"):
                    extra = {"reset_cause": 1} if ev == "boot" else {}
                    if ev in ("load", "policy_check"):
                        extra = {"slot": (power_cycles - 1) % 2, "generation": power_cycles}
                    if ev == "policy_check":
                        extra.update(policy_identical=True, detail="")
                    emit(M.POWER, now(), {"event": ev, "battery_cycle": battery_cycle, "reason": "scheduled",
                                                **extra})
                w.log(now(), L.LOG_INFO, f"power cycle {power_cycles} (scheduled): policy restored")
                world.energy = rs.battery_capacity
            w.flush_if_pending()
        end_slot = power_cycles % 2
        emit(M.POWER, now(), {"event": "save", "battery_cycle": battery_cycle, "reason": "end",
                                    "slot": end_slot, "generation": power_cycles + 1})
        stats("end")
        end_image = image(end_slot, power_cycles + 1)
        w.attachment(M.EEPROM_END, now(), end_image)
        expectations = _verdicts(sc, board, truth, max_cycles, power_cycles, episode)
        for name, ok, detail in expectations:
            emit(M.EXPECTATION, now(), {"name": name, "ok": ok != (name in lie_about), "detail": detail})
        last = truth["last_eval"]
        emit(M.RUN_SUMMARY, now(), {
            "scenario": sc.name, "method": method, "episodes": episode, "steps": tally.steps,
            "robot_time_s": now() / 1e9, "converged_episode": truth["converged"], "converged_steps": None,
            "converged_time_s": None, "eval_path_length": last[0] if last else None,
            "shortest_path_length": shortest, "eval_collisions": last[2] if last else None,
            "learning_collisions": tally.collisions, "power_cycles": power_cycles, "max_step_cycles": max_cycles,
            "motor_faults": truth["motion_faults"], "ok": all(ok for _, ok, _ in expectations),
            "failed": [name for name, ok, _ in expectations if not ok], "link": LinkCounters().as_dict(),
            "line_faults": None})
        w.log(now(), L.LOG_INFO, "synthetic run finished")
    return path


def _verdicts(sc, board: str, truth: dict, max_cycles: int, power_cycles: int,
              episodes: int) -> list[tuple[str, bool, str]]:
    """(name, ok, detail) of every expectation, in the rig's order, from what the synthetic run did: its robot
    never breaks the protocol, rewards as the energy says and saves its last table; the injected faults
    and its own evaluations decide the rest."""
    ex = sc.expect
    out = [("protocol", True, "synthetic robot: no violations"),
           ("rewards_match_energy", True, "synthetic robot: rewards from the energy"),
           ("final_policy_consistent", True, "synthetic robot: the last table saved")]
    if board == "emulated":
        out.append(("motion_matches_actions", not truth["motion_faults"],
                    f"{truth['motion_faults']} move(s) drove a wrong half-step count"))
    if ex.converged_within is not None:
        c = truth["converged"]
        out.append(("converged_within", c is not None and c <= ex.converged_within,
                    f"converged after episode {c}" if c is not None else f"no convergence in {episodes} episodes"))
    last = truth["last_eval"]
    if ex.eval_path_shortest or ex.eval_path_within is not None:
        out.append(("eval_path", last is not None and last[1], f"last evaluation {last and last[0]} moves"))
    if ex.eval_no_collisions:
        out.append(("eval_no_collisions", last is not None and last[2] == 0,
                    f"{last and last[2]} collision(s) in the last evaluation"))
    if ex.eeprom_stats_match:
        out.append(("eeprom_stats_match", not truth["stats_mismatches"],
                    f"{truth['stats_mismatches']} read-back(s) differ from the world's counts"))
    if ex.policy_preserved:
        out.append(("policy_preserved", power_cycles > 0, f"identical across {power_cycles} power cycle(s)"))
    if ex.step_cycles_max is not None:
        out.append(("step_cycles_max", max_cycles <= ex.step_cycles_max, f"max step_cycles {max_cycles}"))
    if ex.power_cycles_min is not None:
        out.append(("power_cycles_min", power_cycles >= ex.power_cycles_min, f"{power_cycles} power cycle(s)"))
    if ex.no_motor_faults:
        out.append(("no_motor_faults", True, "0 illegal coil sequence(s)" if board == "emulated" else
                    f"{NOT_OBSERVABLE} on a real board (no coil probe)"))
    return out
