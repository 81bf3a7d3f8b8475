"""The log's channels: one definition per channel (topic, JSON schema, fields), docs/log-format.md.

Every module that writes or reads a channel names it through this registry (the runner, the judge, the
viewer, the plots, the tests' synthetic logs); no other module spells a topic. The order of ``CHANNELS``
fixes the MCAP channel ids, so a new channel goes at the end (the ids of the old ones, and the bytes of
old logs replayed anew, stay the same). tests/rig/log/test_rig_log.py keeps each definition equal to its schema
in rig/log/schemas/.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Channel:
    topic: str
    schema: str  # rig/log/schemas/<schema>.json
    fields: tuple[str, ...]  # every property of the schema, in the schema's order
    optional: tuple[str, ...] = ()  # the properties a message may leave out

    def __str__(self) -> str:
        return self.topic


_STEP = ("episode", "step", "phase")

WORLD_MAP = Channel("/world/map", "world_map", (
    "width", "height", "start", "goal", "start_cell", "goal_cell", "obstacles", "moving", "shortest_path",
    "shortest_path_length"))
WORLD_STATE = Channel("/world/state", "world_state", (
    *_STEP, "cell", "row", "col", "heading", "energy", "bump", "at_goal", "moving_obstacles",
    "episode_collisions", "episode_reward"))
SENSORS = Channel("/robot/sensors", "sensors", (*_STEP, "cell", "proximity", "flags", "flag_names", "energy"))
ACTION = Channel("/robot/action", "action", (*_STEP, "action", "action_name", "mode", "reward", "step_cycles"))
MOTORS = Channel("/robot/motors", "motors", (
    *_STEP, "left", "right", "delta_left", "delta_right", "expected_left", "expected_right", "heading_before",
    "ok", "faults"))
Q_TABLE = Channel("/learning/q", "q_table", ("episode", "phase", "source", "width", "height", "frac_bits", "q",
                                             "greedy"))
EPISODE_SUMMARY = Channel("/episode/summary", "episode_summary", (
    "episode", "steps", "ended_by", "reward_sum", "collisions", "reached_goal", "energy", "t_start_s",
    "duration_s", "battery_cycle", "max_step_cycles"))
EVALUATION = Channel("/evaluation", "evaluation", (
    "index", "after_episode", "path", "path_length", "shortest_path_length", "reached_goal", "collisions",
    "optimal", "converged", "t_s", "duration_s"))
EEPROM_STATS = Channel("/eeprom/stats", "eeprom_stats", ("when", "battery_cycle", "robot", "world", "match",
                                                         "mismatches"))
POWER = Channel("/power", "power", ("event", "battery_cycle", "reason", "slot", "generation", "reset_cause",
                                    "policy_identical", "detail"),
                optional=("slot", "generation", "reset_cause", "policy_identical", "detail"))
SERIAL_TX = Channel("/serial/tx", "serial", ("hex", "length"))
SERIAL_RX = Channel("/serial/rx", "serial", ("hex", "length"))
RIG_LOG = Channel("/rig/log", "foxglove_log", ("timestamp", "level", "message", "name", "file", "line"))
EXPECTATION = Channel("/run/expectation", "expectation", ("name", "ok", "detail"))
RUN_SUMMARY = Channel("/run/summary", "run_summary", (
    "scenario", "method", "episodes", "steps", "robot_time_s", "converged_episode", "converged_steps",
    "converged_time_s", "eval_path_length", "shortest_path_length", "eval_collisions", "learning_collisions",
    "power_cycles", "max_step_cycles", "motor_faults", "ok", "failed", "link", "line_faults"))
LINK_HEALTH = Channel("/link/health", "link_health", ("event", "command", "seq", "attempts", "reasons",
                                                      "counters", "line_faults"))

# The order fixes the channel ids of a log (append new channels at the end).
CHANNELS: tuple[Channel, ...] = (WORLD_MAP, WORLD_STATE, SENSORS, ACTION, MOTORS, Q_TABLE, EPISODE_SUMMARY,
                                 EVALUATION, EEPROM_STATS, POWER, SERIAL_TX, SERIAL_RX, RIG_LOG, EXPECTATION,
                                 RUN_SUMMARY, LINK_HEALTH)
BY_TOPIC: dict[str, Channel] = {c.topic: c for c in CHANNELS}
SERIAL = (SERIAL_TX, SERIAL_RX)

# Attachments (whole EEPROM images)
EEPROM_END = "eeprom-end.bin"


def eeprom_power_off(n: int) -> str:
    """The EEPROM image read before the n-th power cut."""
    return f"eeprom-power-off-{n}.bin"

# The ``phase`` of the step channels
LEARN, EVAL = "learn", "eval"
