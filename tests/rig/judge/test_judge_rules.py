"""Every rule of the judge (rig/judge/judge.py) from hand-written message streams, with the verdict written
here: holds, fails or not observable. The expected figures come from docs/protocol.md (reward from the
change of energy, the motion table), docs/eeprom-layout.md (the policy slot, its CRC) and docs/scenarios.md
(the expectations), never from the judge's own helpers; the slot bytes and their CRC are built here.
"""

from __future__ import annotations

import struct

import pytest

from rig.judge.judge import MAX_LISTED_ERRORS, Judge, State, Verdict
from rig.log import channels as M
from rig.world.scenario import ExpectSpec

# docs/protocol.md: flags bit0 BUMP, bit1 AT_GOAL, bit2 EPISODE_START, bit3 EPISODE_END; action 0xFF = no move;
# mode 1 LEARNING, 2 BEHAVING; reset cause 1 = power-on, 2 = reset pin
BUMP, AT_GOAL, EPISODE_START, EPISODE_END = 0x01, 0x02, 0x04, 0x08
NO_MOVE = 0xFF
LEARNING, BEHAVING = 1, 2
POWER_ON, PIN = 1, 2
# docs/eeprom-layout.md: slot A at 0x0100, slot B at 0x2100, each 0x2000 bytes; a 32 KB chip
SLOT_A, SLOT_B, SLOT_BYTES, CHIP = 0x0100, 0x2100, 0x2000, 0x8000


def crc_ccitt_false(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection), written from its definition."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_the_tests_crc_is_the_catalogued_one():
    assert crc_ccitt_false(b"123456789") == 0x29B1  # the CRC catalogue's check value


def slot_image(slot: int, generation: int, q: list[int], width: int = 1, height: int = 1) -> bytes:
    """A 24C256 image (erased, 0xFF) holding one valid policy slot with table q (docs/eeprom-layout.md)."""
    cells = width * height
    assert len(q) == cells * 8
    data = struct.pack(f"<{cells * 8}h", *q) + bytes(cells * 8) + bytes(cells)
    head = struct.pack("<HHBBBB", generation, cells * 25, width, height, 7, 0)
    raw = head + struct.pack("<H", crc_ccitt_false(head + data)) + bytes(6) + data
    img = bytearray(b"\xff" * CHIP)
    base = (SLOT_A, SLOT_B)[slot]
    img[base:base + len(raw)] = raw
    return bytes(img)


Q = [100, -200, 300, 0, 0, 0, 0, 4096]  # a 1x1 table


class Stream:
    """A judge and a hand-written message stream for it."""

    def __init__(self, coils: bool = True, converged_after: int = 2, **expect):
        self.judge = Judge(ExpectSpec(**expect), converged_after, coils_observed=coils)
        self.t = 0
        self.found: list[list[str]] = []

    def send(self, channel: M.Channel, **data) -> list[str]:
        self.t += 1000
        found = self.judge.feed(channel.topic, self.t, data)
        self.found.append(found)
        return found

    def sensor(self, step: int, flags: int, energy: int, episode: int = 1, phase: str = "learn") -> None:
        self.send(M.SENSORS, episode=episode, step=step, phase=phase, cell=0, proximity=0, flags=flags,
                  energy=energy)

    def action(self, step: int, action: int, reward: int = 0, mode: int = LEARNING, episode: int = 1,
               phase: str = "learn", cycles: int = 1000) -> list[str]:
        return self.send(M.ACTION, episode=episode, step=step, phase=phase, action=action, mode=mode,
                         reward=reward, step_cycles=cycles)

    def motors(self, heading: int, left: int, right: int, step: int = 1, faults: tuple[str, ...] = (),
               exp: tuple[int, int] = (0, 0)) -> None:
        self.send(M.MOTORS, episode=1, step=step, phase="learn", heading_before=heading, delta_left=left,
                  delta_right=right, expected_left=exp[0], expected_right=exp[1], faults=list(faults))

    def power(self, event: str, reason: str = "scheduled", **extra) -> list[str] | None:
        return self.send(M.POWER, event=event, battery_cycle=0, reason=reason, **extra)

    def final_save(self, slot: int = 0, generation: int = 1, q: list[int] = Q, image: bytes | None = None) -> None:
        self.power("save", reason="end", slot=slot, generation=generation)
        self.send(M.Q_TABLE, episode=1, phase="learn", q=q)
        self.judge.attachment(M.EEPROM_END, slot_image(slot, generation, q) if image is None else image)

    def verdicts(self) -> dict[str, Verdict]:
        return {v.name: v for v in self.judge.verdicts()}


def state(s: Stream, name: str) -> State:
    return s.verdicts()[name].state


def clean(**kw) -> Stream:
    """A stream whose always-checked verdicts hold: a valid final SAVE of the last table."""
    s = Stream(**kw)
    s.final_save()
    return s


# ---- the verdict record --------------------------------------------------------------------------------

def test_a_verdict_that_cannot_be_observed_does_not_fail_the_run():
    assert Verdict("x", State.NOT_OBSERVABLE, "why").ok
    assert Verdict("x", State.HOLDS, "").record() == {"name": "x", "ok": True, "detail": ""}
    assert Verdict("x", State.FAILS, "d").record() == {"name": "x", "ok": False, "detail": "d"}
    assert Verdict.of("x", True, "").state is State.HOLDS and Verdict.of("x", False, "").state is State.FAILS


def test_the_verdicts_named_are_the_always_checked_ones_and_those_the_scenario_asks_for():
    assert list(clean(coils=False).verdicts()) == ["protocol", "rewards_match_energy", "final_policy_consistent"]
    assert list(clean(coils=True).verdicts()) == ["protocol", "rewards_match_energy", "final_policy_consistent",
                                                  "motion_matches_actions"]
    every = clean(converged_within=10, eval_path_shortest=True, eval_no_collisions=True, eeprom_stats_match=True,
                  policy_preserved=True, step_cycles_max=5000, power_cycles_min=1, no_motor_faults=True)
    assert list(every.verdicts()) == ["protocol", "rewards_match_energy", "final_policy_consistent",
                                      "motion_matches_actions", "converged_within", "eval_path",
                                      "eval_no_collisions", "eeprom_stats_match", "policy_preserved",
                                      "step_cycles_max", "power_cycles_min", "no_motor_faults"]


# ---- protocol ------------------------------------------------------------------------------------------

def test_protocol_holds_on_a_clean_stream():
    s = clean()
    s.sensor(0, EPISODE_START, 100)
    assert s.action(0, 2) == []
    v = s.verdicts()["protocol"]
    assert v.state is State.HOLDS and v.detail == "no violations, no unexpected reset"


@pytest.mark.parametrize("phase, mode", [("learn", BEHAVING), ("eval", LEARNING), ("learn", 0)])
def test_protocol_fails_when_the_robot_reports_the_wrong_mode(phase, mode):
    s = clean()
    found = s.action(0, 2, mode=mode, phase=phase)
    assert len(found) == 1 and f"mode {mode} during {phase}" in found[0]
    assert state(s, "protocol") is State.FAILS


@pytest.mark.parametrize("flags", [AT_GOAL, EPISODE_END, AT_GOAL | BUMP])
def test_protocol_fails_when_the_robot_moves_after_the_episode_ended(flags):
    s = clean()
    s.sensor(3, flags, 100)
    found = s.action(3, 1)
    assert len(found) == 1 and "moved (1)" in found[0]
    assert state(s, "protocol") is State.FAILS


@pytest.mark.parametrize("flags", [AT_GOAL, EPISODE_END])
def test_no_move_at_the_end_of_an_episode_is_right(flags):
    s = clean()
    s.sensor(3, flags, 100)
    assert s.action(3, NO_MOVE) == []
    assert state(s, "protocol") is State.HOLDS


@pytest.mark.parametrize("action", [8, NO_MOVE])
def test_protocol_fails_when_a_step_that_needs_a_move_gets_none(action):
    s = clean()
    s.sensor(0, EPISODE_START, 100)
    found = s.action(0, action)
    assert len(found) == 1 and f"action {action}" in found[0]
    assert state(s, "protocol") is State.FAILS


def test_an_action_for_another_step_is_not_judged_against_this_sensor_frame():
    s = clean()
    s.sensor(3, AT_GOAL, 100)
    assert s.action(4, 1) == []  # not the step of the AT_GOAL frame
    assert state(s, "protocol") is State.HOLDS


def test_an_unexpected_reset_fails_protocol_and_names_the_episode():
    s = clean()
    s.send(M.EPISODE_SUMMARY, episode=3)
    s.send(M.RIG_LOG, message="robot sent BOOT during SENSOR: resynchronising")
    s.send(M.RIG_LOG, message="power cycle 1 (scheduled): policy restored")  # not a reset
    v = s.verdicts()["protocol"]
    assert v.state is State.FAILS
    assert v.detail == "episode 4: robot sent BOOT during SENSOR"


@pytest.mark.parametrize("cause, holds", [(POWER_ON, True), (PIN, False), (0, False), (None, False)])
def test_the_boot_after_a_power_cycle_must_report_a_power_on_reset(cause, holds):
    s = clean()
    s.power("off")
    s.power("on")
    extra = {} if cause is None else {"reset_cause": cause}
    found = s.power("boot", **extra)
    v = s.verdicts()["protocol"]
    assert v.state is (State.HOLDS if holds else State.FAILS)
    if not holds:
        assert found == [f"BOOT after a power cycle reports reset cause {cause}, expected POWER_ON"]
        assert v.detail == found[0]


@pytest.mark.parametrize("reason", ["start", "resync"])
def test_the_first_boot_and_a_resync_may_report_any_reset_cause(reason):
    s = clean()
    assert not s.power("boot", reason=reason, reset_cause=PIN)
    assert state(s, "protocol") is State.HOLDS


def test_protocol_errors_are_listed_up_to_the_limit():
    s = clean()
    for step in range(MAX_LISTED_ERRORS + 5):
        assert len(s.action(step, 2, mode=BEHAVING)) == 1  # every violation is still returned to the runner
    assert len(s.judge.facts.protocol_errors) == MAX_LISTED_ERRORS


# ---- rewards_match_energy ------------------------------------------------------------------------------

@pytest.mark.parametrize("before, after, reward", [
    (100, 110, 1),   # charged at the goal
    (100, 101, 1),
    (100, 99, 0),    # a plain move
    (100, 98, 0),    # 2 < the collision threshold 3
    (100, 97, -1),   # drained by 3: a collision
    (100, 94, -1),
    (100, 100, 0),
])
def test_the_reward_must_follow_the_change_of_energy(before, after, reward):
    for told in (-1, 0, 1):
        s = clean()
        s.sensor(0, EPISODE_START, before)
        s.action(0, 2)
        s.sensor(1, 0, after)
        s.action(1, 2, reward=told)
        v = s.verdicts()["rewards_match_energy"]
        assert v.state is (State.HOLDS if told == reward else State.FAILS), (before, after, told)
        if told != reward:
            assert v.detail == (f"episode 1 learn step 1: robot reward {told}, energy {before}->{after} "
                                f"gives {reward}")
        else:
            assert v.detail == "every reward matched the change of energy"


def test_no_reward_is_judged_at_episode_start():
    s = clean()
    s.sensor(5, 0, 100, episode=1)
    s.action(5, 2)
    s.sensor(0, EPISODE_START, 50, episode=2)  # a new episode: no previous move
    s.action(0, 2, reward=1, episode=2)
    s.sensor(1, 0, 49, episode=2)  # its first move is judged against the EPISODE_START frame
    s.action(1, 2, reward=0, episode=2)
    assert state(s, "rewards_match_energy") is State.HOLDS


def test_the_first_move_of_an_episode_is_judged_against_its_start_frame():
    s = clean()
    s.sensor(9, 0, 10, episode=1)
    s.sensor(0, EPISODE_START, 100, episode=2)
    s.sensor(1, 0, 96, episode=2)  # 100 -> 96 is a collision; 10 -> 96 would be a charge
    s.action(1, 2, reward=-1, episode=2)
    assert state(s, "rewards_match_energy") is State.HOLDS


# ---- final_policy_consistent ---------------------------------------------------------------------------

def test_the_final_slot_holding_the_last_table_holds():
    for slot in (0, 1):
        s = Stream()
        s.final_save(slot=slot, generation=7)
        v = s.verdicts()["final_policy_consistent"]
        assert v.state is State.HOLDS and v.detail == "Q_READ, XRAM and the saved EEPROM slot agree"


def test_no_final_save_fails():
    s = Stream()
    s.power("save", reason="scheduled", slot=0, generation=1)  # a battery cycle's save is not the final one
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "no final SAVE in the log"


def test_a_final_save_to_no_slot_fails():
    s = Stream()
    s.power("save", reason="end", slot=255, generation=0)
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "SAVE reported slot 255"


def test_no_eeprom_image_at_the_end_fails():
    s = Stream()
    s.power("save", reason="end", slot=0, generation=1)
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == f"no {M.EEPROM_END} attachment"


def test_an_erased_or_corrupt_slot_fails():
    s = Stream()
    s.final_save(image=b"\xff" * CHIP)
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "EEPROM slot A just saved is not valid (empty)"
    img = bytearray(slot_image(1, 3, Q))
    img[SLOT_B + 16] ^= 0x01  # one data bit: the CRC no longer matches
    s = Stream()
    s.final_save(slot=1, generation=3, image=bytes(img))
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "EEPROM slot B just saved is not valid (CRC mismatch)"


def test_the_saved_slot_reported_is_the_one_read():
    s = Stream()
    s.power("save", reason="end", slot=1, generation=1)
    s.judge.attachment(M.EEPROM_END, slot_image(0, 1, Q))  # the table went to A, SAVE said B
    assert state(s, "final_policy_consistent") is State.FAILS


def test_a_slot_that_does_not_hold_the_last_table_fails():
    s = Stream()
    s.power("save", reason="end", slot=0, generation=1)
    s.send(M.Q_TABLE, episode=4, phase="learn", q=[v + 1 for v in Q])
    s.judge.attachment(M.EEPROM_END, slot_image(0, 1, Q))
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "EEPROM slot A differs from the last Q table logged (episode 4)"


def test_the_downloaded_table_is_compared_instead_of_the_last_logged_one():
    s = clean()
    other = [1, 2, 3, 4, 5, 6, 7, 8]
    s.judge.final_policy(struct.pack("<8h", *other), None)
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "EEPROM slot A differs from the downloaded Q table"
    s = clean()
    s.judge.final_policy(struct.pack("<8h", *Q), struct.pack("<8h", *Q))
    assert state(s, "final_policy_consistent") is State.HOLDS


def test_xram_that_differs_from_q_read_fails():
    s = clean()
    s.judge.final_policy(struct.pack("<8h", *Q), struct.pack("<8h", *Q[:-1], 0))
    v = s.verdicts()["final_policy_consistent"]
    assert v.state is State.FAILS and v.detail == "Q_READ differs from the Q table in XRAM"


# ---- motion_matches_actions ----------------------------------------------------------------------------

# docs/protocol.md, Motion: left +k*8 + fwd, right -k*8 + fwd; fwd 40 orthogonal, 57 diagonal; k the signed
# shortest turn from the heading (+4 for a half turn)
@pytest.mark.parametrize("heading, action, left, right", [
    (0, 0, 40, 40),      # N, straight on
    (0, 2, 56, 24),      # N -> E: k = +2
    (0, 4, 72, 8),       # N -> S: a half turn counts +4
    (0, 5, 33, 81),      # N -> SW: k = -3, diagonal
    (2, 1, 49, 65),      # E -> NE: k = -1, diagonal
    (7, 1, 73, 41),      # NW -> NE: k = +2 across north
    (6, 7, 65, 49),      # W -> NW: k = +1
])
def test_a_move_must_drive_the_half_steps_of_the_motion_table(heading, action, left, right):
    s = clean()
    s.action(0, action)
    s.motors(heading, left, right)
    v = s.verdicts()["motion_matches_actions"]
    assert v.state is State.HOLDS and v.detail == "every move drove the expected half-steps, no coil faults"
    s = clean()
    s.action(0, action)
    s.motors(heading, left + 1, right)
    v = s.verdicts()["motion_matches_actions"]
    assert v.state is State.FAILS
    assert f"drove ({left + 1}, {right}), expected ({left}, {right})" in v.detail


def test_without_a_move_the_motors_must_match_what_the_rig_expected():
    s = clean()
    s.action(0, NO_MOVE)
    s.motors(0, 0, 0, exp=(0, 0))
    assert state(s, "motion_matches_actions") is State.HOLDS
    s.motors(0, 3, 0, exp=(0, 0))
    assert state(s, "motion_matches_actions") is State.FAILS


def test_a_coil_fault_fails_motion_and_no_motor_faults():
    s = clean(no_motor_faults=True)
    s.action(0, 0)
    s.motors(0, 40, 40, faults=("left: coils 0b0101 after 0b0001",))
    v = s.verdicts()
    assert v["motion_matches_actions"].state is State.FAILS
    assert v["motion_matches_actions"].detail == "left: coils 0b0101 after 0b0001"
    assert v["no_motor_faults"].state is State.FAILS and v["no_motor_faults"].detail == "1 illegal coil sequence(s)"


def test_no_motor_faults_holds_on_clean_coils_and_is_not_observable_without_a_coil_probe():
    s = clean(no_motor_faults=True)
    s.action(0, 0)
    s.motors(0, 40, 40)
    assert s.verdicts()["no_motor_faults"] == Verdict("no_motor_faults", State.HOLDS, "0 illegal coil sequence(s)")
    real = clean(coils=False, no_motor_faults=True)
    v = real.verdicts()["no_motor_faults"]
    assert v.state is State.NOT_OBSERVABLE and v.ok and v.detail == "not observable on a real board (no coil probe)"
    assert "motion_matches_actions" not in real.verdicts()


# ---- converged_within, eval_path, eval_no_collisions ---------------------------------------------------

def evaluation(s: Stream, after: int, length: int, goal: bool = True, collisions: int = 0) -> None:
    s.send(M.EVALUATION, after_episode=after, path_length=length, reached_goal=goal, collisions=collisions)


def test_convergence_is_the_first_of_converged_after_passing_evaluations_in_a_row():
    s = clean(converged_within=10, converged_after=2)
    s.send(M.WORLD_MAP, shortest_path_length=6)
    evaluation(s, 5, 6)
    evaluation(s, 10, 7)   # too long: the streak breaks
    evaluation(s, 15, 6)
    evaluation(s, 20, 6)   # second in a row: converged after episode 15
    evaluation(s, 25, 9)   # a later failure does not undo it
    assert s.judge.facts.converged_episode == 15
    v = s.verdicts()["converged_within"]
    assert v.state is State.FAILS and v.detail == "converged after episode 15 (<= 10)"
    s.judge.expect = ExpectSpec(converged_within=15)
    v = s.verdicts()["converged_within"]
    assert v.state is State.HOLDS and v.detail == "converged after episode 15 (<= 15)"


def test_no_convergence_fails_and_counts_the_episodes():
    s = clean(converged_within=10, converged_after=2)
    s.send(M.WORLD_MAP, shortest_path_length=6)
    s.send(M.EPISODE_SUMMARY, episode=12)
    evaluation(s, 5, 6)
    evaluation(s, 10, 6, goal=False)  # missed the goal
    v = s.verdicts()["converged_within"]
    assert v.state is State.FAILS and v.detail == "no convergence in 12 episodes"


def test_converges_with_tells_the_runner_before_the_evaluation_is_logged():
    s = clean(converged_after=2)
    s.send(M.WORLD_MAP, shortest_path_length=4)
    assert not s.judge.converges_with(True, 4)  # one passing evaluation of the two needed
    evaluation(s, 5, 4)
    assert s.judge.streak_start == 5
    assert s.judge.converges_with(True, 4) and not s.judge.converges_with(True, 5)
    assert not s.judge.converges_with(False, 4)


@pytest.mark.parametrize("length, goal, within, holds", [
    (6, True, None, True), (5, True, None, True), (7, True, None, False), (6, False, None, False),
    (8, True, 2, True), (9, True, 2, False),
])
def test_eval_path_compares_the_last_evaluation_with_the_shortest_path(length, goal, within, holds):
    s = clean(eval_path_shortest=within is None, eval_path_within=within)
    s.send(M.WORLD_MAP, shortest_path_length=6)
    evaluation(s, 5, 100, goal=False)  # only the last evaluation counts
    evaluation(s, 10, length, goal=goal)
    v = s.verdicts()["eval_path"]
    assert v.state is (State.HOLDS if holds else State.FAILS)
    want = "the shortest" if within is None else f"at most shortest + {within}"
    assert v.detail == (f"last evaluation {length} moves ({'reached' if goal else 'missed'} the goal), "
                        f"shortest 6, wanted {want}")


def test_eval_path_without_a_map_cannot_pass():
    s = clean(eval_path_shortest=True)
    evaluation(s, 5, 1)
    assert state(s, "eval_path") is State.FAILS


def test_eval_verdicts_fail_when_no_evaluation_ran():
    v = clean(eval_path_shortest=True, eval_no_collisions=True).verdicts()
    assert v["eval_path"] == Verdict("eval_path", State.FAILS, "no evaluation ran")
    assert v["eval_no_collisions"] == Verdict("eval_no_collisions", State.FAILS, "no evaluation ran")


@pytest.mark.parametrize("collisions, holds", [(0, True), (1, False), (3, False)])
def test_eval_no_collisions_looks_at_the_last_evaluation(collisions, holds):
    s = clean(eval_no_collisions=True)
    evaluation(s, 5, 6, collisions=4)
    evaluation(s, 10, 6, collisions=collisions)
    v = s.verdicts()["eval_no_collisions"]
    assert v.state is (State.HOLDS if holds else State.FAILS)
    assert v.detail == f"{collisions} collision(s) in the last evaluation"


# ---- eeprom_stats_match --------------------------------------------------------------------------------

COUNTS = {"episodes": 4, "steps": 90, "collisions": 3, "goals": 2, "reward_sum": -1}


def stats(s: Stream, when: str, robot: dict, world: dict = COUNTS, crc_ok: bool = True) -> None:
    s.send(M.EEPROM_STATS, when=when, battery_cycle=1, robot={**robot, "crc_ok": crc_ok}, world=world)


def test_eeprom_stats_match_holds_when_every_read_back_equals_the_worlds_counts():
    s = clean(eeprom_stats_match=True)
    stats(s, "power_off", COUNTS)
    stats(s, "end", COUNTS)
    v = s.verdicts()["eeprom_stats_match"]
    assert v.state is State.HOLDS and v.detail == "2 read-back(s) equal to the world's counts"


def test_eeprom_stats_match_fails_on_a_count_or_a_bad_crc():
    s = clean(eeprom_stats_match=True)
    stats(s, "power_off", {**COUNTS, "goals": 1})
    stats(s, "end", COUNTS, crc_ok=False)
    v = s.verdicts()["eeprom_stats_match"]
    assert v.state is State.FAILS
    assert v.detail == ("power_off (battery cycle 1): goals: robot 1 != world 2; "
                        "end (battery cycle 1): statistics record CRC is bad")


def test_eeprom_stats_match_with_no_read_back_holds_vacuously():
    v = clean(eeprom_stats_match=True).verdicts()["eeprom_stats_match"]
    assert v.state is State.HOLDS and v.detail == "0 read-back(s) equal to the world's counts"


# ---- policy_preserved ----------------------------------------------------------------------------------

def power_cycle(s: Stream, save: tuple[int, int], load: tuple[int, int], identical: bool = True,
                detail: str = "") -> None:
    s.power("save", slot=save[0], generation=save[1])
    s.power("off")
    s.power("on")
    s.power("boot", reset_cause=POWER_ON)
    s.power("load", slot=load[0], generation=load[1])
    s.power("policy_check", slot=load[0], generation=load[1], policy_identical=identical, detail=detail)


def test_policy_preserved_holds_when_load_takes_what_save_wrote():
    s = clean(policy_preserved=True, power_cycles_min=2)
    power_cycle(s, (0, 1), (0, 1))
    power_cycle(s, (1, 2), (1, 2))
    v = s.verdicts()
    assert v["policy_preserved"] == Verdict("policy_preserved", State.HOLDS, "identical across 2 power cycle(s)")
    assert s.judge.facts.policy_checks == [(1, True, ""), (2, True, "")]
    assert v["power_cycles_min"] == Verdict("power_cycles_min", State.HOLDS, "2 power cycle(s) (>= 2)")
    assert v["protocol"].state is State.HOLDS


@pytest.mark.parametrize("load", [(1, 1), (0, 2), (0, 0), (255, 0)])
def test_policy_preserved_fails_when_load_takes_another_slot_or_generation(load):
    s = clean(policy_preserved=True)
    power_cycle(s, (0, 1), load)  # the rig read back an identical table, but from the wrong slot
    v = s.verdicts()["policy_preserved"]
    assert v.state is State.FAILS
    assert v.detail == (f"cycle 1: LOAD took slot {load[0]} generation {load[1]}, SAVE wrote slot 0 "
                        f"generation 1")


def test_policy_preserved_fails_when_the_table_read_back_differs():
    s = clean(policy_preserved=True)
    power_cycle(s, (0, 1), (0, 1), identical=False)
    v = s.verdicts()["policy_preserved"]
    assert v.state is State.FAILS and v.detail == "cycle 1: policy after LOAD differs from the one before SAVE"
    s = clean(policy_preserved=True)
    power_cycle(s, (0, 1), (0, 1), identical=False, detail="q differs in 3 byte(s); n differs")
    assert s.verdicts()["policy_preserved"].detail == "cycle 1: q differs in 3 byte(s); n differs"


def test_the_runners_slot_problem_is_not_listed_twice():
    s = clean(policy_preserved=True)
    problem = "LOAD took slot 1 generation 1, SAVE wrote slot 0 generation 1"
    power_cycle(s, (0, 1), (1, 1), identical=True, detail=problem)
    assert s.verdicts()["policy_preserved"].detail == f"cycle 1: {problem}"


def test_policy_preserved_fails_when_no_power_cycle_happened():
    v = clean(policy_preserved=True, power_cycles_min=1).verdicts()
    assert v["policy_preserved"] == Verdict("policy_preserved", State.FAILS, "no power cycle happened")
    assert v["power_cycles_min"] == Verdict("power_cycles_min", State.FAILS, "0 power cycle(s) (>= 1)")


def test_policy_cycle_problems_checks_the_slot_and_the_bytes():
    s = clean()
    s.power("save", slot=1, generation=4)
    table = bytes(range(16))
    assert s.judge.policy_cycle_problems(1, 4, table, table) == []
    assert s.judge.policy_cycle_problems(0, 4, table, table) == [
        "LOAD took slot 0 generation 4, SAVE wrote slot 1 generation 4"]
    assert s.judge.policy_cycle_problems(1, 3, table, table) == [
        "LOAD took slot 1 generation 3, SAVE wrote slot 1 generation 4"]
    changed = bytes([0, 9, 2, 9, *range(4, 16)])
    assert s.judge.policy_cycle_problems(1, 4, table, changed) == [
        "policy after LOAD differs from the one before SAVE in 2 byte(s)"]


def test_before_any_save_any_slot_may_be_loaded():
    s = Stream()
    assert s.judge.policy_cycle_problems(255, 0, b"ab", b"ab") == []


# ---- step_cycles_max, power_cycles_min -----------------------------------------------------------------

@pytest.mark.parametrize("worst, holds", [(4999, True), (5000, True), (5001, False)])
def test_step_cycles_max_is_the_worst_step(worst, holds):
    s = clean(step_cycles_max=5000)
    s.action(0, 0, cycles=1200)
    s.action(1, 0, cycles=worst)
    s.action(2, 0, cycles=800)
    v = s.verdicts()["step_cycles_max"]
    assert v.state is (State.HOLDS if holds else State.FAILS)
    assert v.detail == f"max step_cycles {worst} (<= 5000)"


def test_power_cycles_min_counts_the_power_ons():
    s = clean(power_cycles_min=3)
    for _ in range(2):
        s.power("off")
        s.power("on")
    assert s.verdicts()["power_cycles_min"] == Verdict("power_cycles_min", State.FAILS, "2 power cycle(s) (>= 3)")
    s.power("on")
    assert state(s, "power_cycles_min") is State.HOLDS


# ---- the details and the helpers (what the runner and `rig check` print) -------------------------------

@pytest.mark.parametrize("flags, names", [
    (0, []), (BUMP, ["BUMP"]), (AT_GOAL, ["AT_GOAL"]), (EPISODE_START, ["EPISODE_START"]),
    (EPISODE_END, ["EPISODE_END"]), (BUMP | EPISODE_END, ["BUMP", "EPISODE_END"]),
    (0x0F, ["BUMP", "AT_GOAL", "EPISODE_START", "EPISODE_END"]),
    (0x10, []), (0x13, ["BUMP", "AT_GOAL"]), (0xF8, ["EPISODE_END"]),  # undefined bits are not named
])
def test_flag_names_name_the_set_bits(flags, names):
    from rig.judge.judge import flag_names
    assert flag_names(flags) == names
    assert flag_names(flags) is not flag_names(flags)  # a fresh list each time: the caller may keep it


def test_handler_does_what_feed_does_and_unknown_topics_are_ignored():
    s = clean()
    found = s.judge.handler(M.ACTION.topic)({"episode": 1, "step": 0, "phase": "learn", "action": 2,
                                            "mode": BEHAVING, "reward": 0, "step_cycles": 10})
    assert found == ["robot reports mode 2 during learn (expected 1)"]
    assert s.judge.handler("/not/a/channel")({"x": 1}) is None
    assert s.judge.feed("/not/a/channel", 0, {"x": 1}) == []
    assert state(s, "protocol") is State.FAILS


def test_no_streak_before_any_evaluation():
    assert Stream().judge.streak_start is None


@pytest.mark.parametrize("action", range(8))
def test_every_direction_is_a_move(action):
    s = clean()
    s.sensor(0, EPISODE_START, 100)
    assert s.action(0, action) == []


def test_motors_before_any_action_or_after_an_invalid_one_are_judged_on_the_rigs_expectation():
    s = clean()
    s.motors(0, 0, 0, exp=(0, 0))  # no action yet
    s.action(0, 8)                 # not a move
    s.motors(2, 0, 0, exp=(0, 0))
    assert state(s, "motion_matches_actions") is State.HOLDS
    s.motors(2, 5, 0, exp=(0, 0))
    v = s.verdicts()["motion_matches_actions"]
    assert v.detail == "episode 1 learn step 1: action ? from heading E drove (5, 0), expected (0, 0)"


def test_a_motion_error_names_the_action_and_the_heading():
    s = clean()
    s.action(0, 2)
    s.motors(6, 0, 0)
    assert s.verdicts()["motion_matches_actions"].detail == (
        "episode 1 learn step 1: action E from heading W drove (0, 0), expected (72, 8)")


def test_coil_faults_are_counted_over_every_message():
    s = clean(no_motor_faults=True)
    for _ in range(3):
        s.action(0, 0)
        s.motors(0, 40, 40, faults=("left: coils 0b0101 after 0b0001",))
    assert s.verdicts()["no_motor_faults"].detail == "3 illegal coil sequence(s)"


def test_details_list_the_first_errors_separated_by_semicolons():
    s = clean()
    s.action(0, 2, mode=BEHAVING)
    s.action(1, 2, mode=BEHAVING)
    assert s.verdicts()["protocol"].detail == ("robot reports mode 2 during learn (expected 1); "
                                               "robot reports mode 2 during learn (expected 1)")
    s = clean()
    for step in range(1, 6):  # five wrong rewards: the detail shows the first three
        s.sensor(step - 1, 0, 100)
        s.sensor(step, 0, 100)
        s.action(step, 2, reward=1)
    assert s.verdicts()["rewards_match_energy"].detail == "; ".join(
        f"episode 1 learn step {k}: robot reward 1, energy 100->100 gives 0" for k in (1, 2, 3))
    s = clean()
    for step in range(5):
        s.action(step, 0)
        s.motors(0, 0, 0, step=step + 1)
    assert s.verdicts()["motion_matches_actions"].detail == "; ".join(
        f"episode 1 learn step {k}: action N from heading N drove (0, 0), expected (40, 40)" for k in (1, 2, 3))


def test_the_final_policy_detail_lists_every_problem():
    s = Stream()
    s.final_save(image=b"\xff" * CHIP)
    s.judge.final_policy(struct.pack("<8h", *Q), struct.pack("<8h", *Q[:-1], 1))
    assert s.verdicts()["final_policy_consistent"].detail == (
        "Q_READ differs from the Q table in XRAM; EEPROM slot A just saved is not valid (empty)")


def test_the_statistics_detail_lists_every_mismatch_of_every_read_back():
    s = clean(eeprom_stats_match=True)
    stats(s, "power_off", {**COUNTS, "goals": 1, "steps": 89})
    stats(s, "end", {**COUNTS, "episodes": 3})
    assert s.verdicts()["eeprom_stats_match"].detail == (
        "power_off (battery cycle 1): steps: robot 89 != world 90; goals: robot 1 != world 2; "
        "end (battery cycle 1): episodes: robot 3 != world 4")


def test_the_policy_detail_lists_every_failing_cycle_and_keeps_the_runners_problems():
    s = clean(policy_preserved=True)
    problem = "LOAD took slot 1 generation 1, SAVE wrote slot 0 generation 1"
    power_cycle(s, (0, 1), (1, 1), identical=False, detail=f"n differs; {problem}")
    power_cycle(s, (1, 2), (1, 2), identical=False)
    assert s.verdicts()["policy_preserved"].detail == (
        f"cycle 1: n differs; {problem}; cycle 2: policy after LOAD differs from the one before SAVE")
