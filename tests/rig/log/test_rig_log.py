"""The run log (rig/log/writer.py, docs/log-format.md): round trip, schemas, determinism, killed writers."""

import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from rig import log as L
from rig.log import channels as M

ROOT = Path(__file__).resolve().parents[3]

SAMPLES = {
    M.WORLD_MAP.topic: {"width": 3, "height": 2, "start": [0, 0], "goal": [1, 2], "start_cell": 0, "goal_cell": 5,
                   "obstacles": [[0, 1]], "moving": [{"path": [[1, 1], [0, 2]], "period_steps": 2, "mode": "loop"}],
                   "shortest_path": [0, 4, 5], "shortest_path_length": 2},
    M.WORLD_STATE.topic: {"episode": 1, "step": 0, "phase": "learn", "cell": 0, "row": 0, "col": 0, "heading": 0,
                     "energy": 100, "bump": False, "at_goal": False, "moving_obstacles": [[1, 1]],
                     "episode_collisions": 0, "episode_reward": 0},
    M.SENSORS.topic: {"episode": 1, "step": 0, "phase": "learn", "cell": 0, "proximity": 3, "flags": 4,
                       "flag_names": ["EPISODE_START"], "energy": 100},
    M.ACTION.topic: {"episode": 1, "step": 0, "phase": "learn", "action": 2, "action_name": "E", "mode": 1,
                      "reward": 0, "step_cycles": 1200},
    M.MOTORS.topic: {"episode": 1, "step": 1, "phase": "learn", "left": 56, "right": 24, "delta_left": 56,
                      "delta_right": 24, "expected_left": 56, "expected_right": 24, "heading_before": 0,
                      "ok": True, "faults": []},
    M.Q_TABLE.topic: {"episode": 1, "phase": "learn", "source": "xram", "width": 1, "height": 1, "frac_bits": 12,
                    "q": [0, 1, -2, 3, 4, 5, 6, 7], "greedy": [7]},
    M.EPISODE_SUMMARY.topic: {"episode": 1, "steps": 12, "ended_by": "goal", "reward_sum": 1, "collisions": 0,
                         "reached_goal": True, "energy": 98, "t_start_s": 0.0, "duration_s": 1.5,
                         "battery_cycle": 0, "max_step_cycles": 1500},
    M.EVALUATION.topic: {"index": 1, "after_episode": 5, "path": [0, 4, 5], "path_length": 2,
                    "shortest_path_length": 2, "reached_goal": True, "collisions": 0, "optimal": True,
                    "converged": True, "t_s": 3.0, "duration_s": 0.2},
    M.EEPROM_STATS.topic: {"when": "end", "battery_cycle": 0,
                      "robot": {"episodes": 1, "steps": 2, "collisions": 0, "goals": 1, "reward_sum": 1,
                                "recent_episode_steps": [2], "ring_head": 1, "ring_count": 1, "crc_ok": True},
                      "world": {"episodes": 1, "steps": 2, "collisions": 0, "goals": 1, "reward_sum": 1,
                                "recent_episode_steps": [2]},
                      "match": True, "mismatches": []},
    M.POWER.topic: {"event": "load", "battery_cycle": 1, "reason": "battery", "slot": 0, "generation": 1},
    M.SERIAL_TX.topic: {"hex": "7e0001", "length": 3},
    M.SERIAL_RX.topic: {"hex": "", "length": 0},
    M.RIG_LOG.topic: L.log_record(1_500_000_000, L.LOG_INFO, "hello"),
    M.EXPECTATION.topic: {"name": "converged_within", "ok": True, "detail": "episode 5 <= 40"},
    M.RUN_SUMMARY.topic: {"scenario": "x", "method": "improved", "episodes": 1, "steps": 2, "robot_time_s": 1.0,
                     "converged_episode": None, "converged_steps": None, "converged_time_s": None,
                     "eval_path_length": None, "shortest_path_length": 2, "eval_collisions": None,
                     "learning_collisions": 0, "power_cycles": 0, "max_step_cycles": 1500, "motor_faults": 0,
                     "ok": True, "failed": [], "link": {"commands": 3, "resends": 1},
                     "line_faults": {"to_board": {"bytes": 30, "flipped": 1, "dropped": 0, "duplicated": 0}}},
    M.LINK_HEALTH.topic: {"event": "retry", "command": "SENSOR", "seq": 7, "attempts": 2,
                          "reasons": ["NAK BAD_CRC"], "counters": {"commands": 3, "resends": 1}, "line_faults": None},
}


def write_sample(path, validate=True):
    with L.LogWriter(path, validate=validate) as w:
        w.metadata(L.META_SCENARIO, {"name": "sample", "text": "world: {}\n"})
        for i, (topic, data) in enumerate(SAMPLES.items()):
            w.message(topic, 1000 * i, data)
        w.attachment("eeprom-end.bin", 5000, b"\xff" * 64)


@pytest.mark.parametrize("channel", M.CHANNELS, ids=[c.topic for c in M.CHANNELS])
def test_each_channel_definition_equals_its_schema(channel):
    s = L.schema(channel.schema)
    assert tuple(s["properties"]) == channel.fields
    assert set(s["required"]) == set(channel.fields) - set(channel.optional)
    assert set(channel.optional) <= set(channel.fields)


def test_no_topic_is_spelled_outside_the_channel_registry():
    """rig/log/channels.py is the one place a topic is written; everything else names its Channel."""
    topics = [f'"{c.topic}"' for c in M.CHANNELS]
    spelled = [f"{p.relative_to(ROOT)}: {t}" for d in ("rig", "tests", "bench") for p in sorted((ROOT / d).rglob("*.py"))
               if p.relative_to(ROOT).as_posix() != "rig/log/channels.py" for t in topics if t in p.read_text()]
    assert not spelled, spelled


def test_every_channel_has_a_sample_and_a_valid_schema():
    assert set(SAMPLES) == set(L.CHANNELS)
    for name in set(L.CHANNELS.values()):
        s = L.schema(name)
        jsonschema.validators.validator_for(s).check_schema(s)
        assert s["title"]


def test_round_trip(tmp_path):
    p = tmp_path / "a.mcap"
    write_sample(p)
    d = L.read_log(p, validate=True)
    assert not d.truncated
    assert d.profile == L.PROFILE and d.library == L.LIBRARY
    assert [m.topic for m in d.messages] == list(SAMPLES)
    assert [m.data for m in d.messages] == list(SAMPLES.values())
    assert d.metadata[L.META_SCENARIO]["name"] == "sample"
    assert d.attachment("eeprom-end.bin").data == b"\xff" * 64
    assert d.schemas[M.RIG_LOG.topic]["title"] == "foxglove.Log"
    # The mcap library's own reader reads it too, with zstd chunks.
    with open(p, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        json_messages = [m for _, ch, m in reader.iter_messages() if ch.message_encoding == "json"]
        assert len(json_messages) == len(SAMPLES)
        assert json_messages[0].log_time == L.TIME_EPOCH_NS  # the file's times carry the fixed epoch
    assert d.messages[0].log_time == 0 and d.epoch_ns == L.TIME_EPOCH_NS  # read_log takes it off again


def test_writer_rejects_a_message_that_breaks_its_schema(tmp_path):
    with L.LogWriter(tmp_path / "b.mcap", validate=True) as w:
        bad = dict(SAMPLES[M.ACTION.topic], reward=5)
        with pytest.raises(L.LogError, match=r"/robot/action: reward"):
            w.message(M.ACTION.topic, 0, bad)
        with pytest.raises(L.LogError, match="unknown log channel"):
            w.message("/nope", 0, {})


def test_reader_validation_names_the_message(tmp_path):
    p = tmp_path / "c.mcap"
    with L.LogWriter(p, validate=False) as w:
        w.message(M.SENSORS.topic, 0, {"episode": 1})
    with pytest.raises(L.LogError, match=r"/robot/sensors message 1: .*required"):
        L.read_log(p, validate=True)


def test_two_identical_runs_give_identical_bytes(tmp_path):
    write_sample(tmp_path / "1.mcap")
    write_sample(tmp_path / "2.mcap")
    assert (tmp_path / "1.mcap").read_bytes() == (tmp_path / "2.mcap").read_bytes()


def test_batched_messages_give_the_bytes_of_messages_written_one_at_a_time(tmp_path, monkeypatch):
    """The writer's batches change when messages are encoded and written, not the file: flushes, metadata
    and attachments between them land where they were called, chunks close at the same message."""
    def write(path):
        with L.LogWriter(path, chunk_size=2048) as w:
            for i in range(700):
                topic, data = list(SAMPLES.items())[i % len(SAMPLES)]
                w.message(topic, 1000 * i, data)
                if i % 97 == 0:
                    w.flush_if_pending(threshold=1024)
                if i == 300:
                    w.metadata(L.META_RUN, {"at": "300"})
                if i == 450:
                    w.attachment("eeprom-power-off-1.bin", 1000 * i, bytes(range(256)))
                if i == 600:
                    w.flush()

    write(tmp_path / "batched.mcap")
    from rig.log import writer

    monkeypatch.setattr(writer, "BATCH_MESSAGES", 1)
    write(tmp_path / "single.mcap")
    assert (tmp_path / "batched.mcap").read_bytes() == (tmp_path / "single.mcap").read_bytes()
    assert len(L.read_log(tmp_path / "batched.mcap").messages) == 700


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "junk.mcap"
    p.write_bytes(b"this is not a log at all")
    with pytest.raises(L.LogError, match="not an MCAP log"):
        L.read_log(p)
    with pytest.raises(L.LogError, match="cannot read log"):
        L.read_log(tmp_path / "missing.mcap")


WRITER_SCRIPT = """
import sys, time
from rig import log as L
from rig.log import channels as M
w = L.LogWriter(sys.argv[1], chunk_size=4096)
i = 0
while True:
    w.message(M.SERIAL_TX.topic, i, {"hex": "%02x" % (i % 256) * 40, "length": 40})
    i += 1
    if i % 500 == 0:
        print(i, flush=True)
        time.sleep(0.01)
"""


def test_killed_writer_leaves_a_readable_log(tmp_path):
    p = tmp_path / "killed.mcap"
    proc = subprocess.Popen([sys.executable, "-c", WRITER_SCRIPT, str(p)], stdout=subprocess.PIPE, text=True,
                            cwd=ROOT)
    try:
        written = 0
        while written < 3000:
            written = int(proc.stdout.readline())
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    d = L.read_log(p, validate=True)
    assert d.truncated
    # Everything up to the last complete chunk: what is lost is at most the writer's batch (BATCH_MESSAGES,
    # not yet encoded) and the open chunk (4 KB: about a hundred of these messages).
    assert len(d.messages) >= written - L.BATCH_MESSAGES - 150
    assert [m.log_time for m in d.messages] == list(range(len(d.messages)))


def test_every_channel_is_documented():
    doc = (ROOT / "docs" / "log-format.md").read_text()
    for topic, name in L.CHANNELS.items():
        assert re.search(rf"`{re.escape(topic)}`", doc), topic
        assert f"{name}.json" in doc, name
    for name in set(L.CHANNELS.values()):
        assert json.loads((ROOT / "rig" / "log" / "schemas" / f"{name}.json").read_text()) == L.schema(name)


def test_timestamps_helpers():
    assert L.seconds_to_ns(1.5) == 1_500_000_000
    rec = L.log_record(2_000_000_001, L.LOG_WARNING, "x")
    assert rec["timestamp"] == {"sec": L.TIME_EPOCH_NS // 10**9 + 2, "nsec": 1}  # Foxglove's time: the log time
    L.validate_message(M.RIG_LOG.topic, rec)


# ---- the message encoding: orjson's bytes, or the json module's where they would differ ----------------

_REFERENCE = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=False).encode


def _reference(data):
    """The log's encoding as defined (docs/log-format.md): the json module's, or the error it raises."""
    try:
        return _REFERENCE(data).encode()
    except (TypeError, ValueError) as e:
        return type(e)


def _encoded(data):
    try:
        return L.encode_json(data)
    except (TypeError, ValueError) as e:
        return type(e)


_SCALARS = (st.none() | st.booleans() | st.integers(min_value=-(2**70), max_value=2**70)
            | st.floats(allow_nan=True, allow_infinity=True)
            | st.floats(min_value=-1e-3, max_value=1e-3) | st.floats(min_value=1e15, max_value=1e17)
            | st.text() | st.text(alphabet=st.characters(max_codepoint=0x7F)) | st.sampled_from(["e-", "null", "0.0000"]))
_JSON = st.recursive(_SCALARS, lambda inner: st.lists(inner, max_size=4)
                     | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=12)


@settings(max_examples=400, deadline=None)
@given(_JSON)
def test_encode_json_writes_the_json_modules_bytes_for_any_data(data):
    assert _encoded(data) == _reference(data)


@pytest.mark.parametrize("data", [
    {"t": 5e-05}, {"t": 1e-5}, {"t": 9e-08}, {"t": 5e-324}, [1e16, -1e22, 123456789012345678.0],
    {"é": 1}, {"a": "snow ☃"}, {"a": "\x7f\x00\x1f\n\"\\"}, {"a": float("nan")}, {"a": float("inf")},
    {"a": None, "b": [None]}, {"a": 2**64}, {"a": -(2**63) - 1}, {1: 2}, {"a": (1, 2)}, {"b": 1, "a": {"d": 1, "c": 2}},
    {"a": b"bytes"}, {"a": {1, 2}}])
def test_encode_json_writes_the_json_modules_bytes_where_orjson_differs(data):
    assert _encoded(data) == _reference(data)


@pytest.mark.parametrize("golden", ["battery-cycles.mcap", "moving-obstacle.mcap"])  # every channel between them
def test_encode_json_of_golden_messages_is_the_stored_bytes(golden):
    with open(ROOT / "logs" / "golden" / golden, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == L.MESSAGE_ENCODING:
                assert L.encode_json(json.loads(message.data)) == message.data, channel.topic


# ---- reading back: orjson's objects, or the json module's where orjson refuses the text -----------------

def _decoded(decode, raw):
    try:
        out = decode(raw)
    except ValueError as e:
        return type(e).__mro__[-3]  # json.JSONDecodeError's base, ValueError, for both (orjson's is a subclass)
    return out, _shape(out)


def _shape(data):
    """The value with its types and key order spelled out (1 == 1.0 == True in Python)."""
    if isinstance(data, dict):
        return ["dict", [(k, _shape(v)) for k, v in data.items()]]
    if isinstance(data, list):
        return ["list", [_shape(v) for v in data]]
    return [type(data).__name__, repr(data)]


@settings(max_examples=400, deadline=None)
@given(_JSON)
def test_decode_json_reads_what_json_loads_reads(data):
    try:
        raw = json.dumps(data).encode()  # NaN, infinities and big ints included: orjson refuses those
    except (TypeError, ValueError):
        return
    assert _decoded(L.decode_json, raw) == _decoded(json.loads, raw)


@pytest.mark.parametrize("raw", [b'{"a":NaN}', b'[Infinity,-Infinity]', b'{"a":123456789012345678901234567890}',
                                 '{"a":"\u00e9"}'.encode("utf-16"), b'{"a":1,"a":2}', b'[1.0,1,-0,-0.0,5e-324]',
                                 b'{"b":1,"a":{"d":1,"c":2}}', b'\xff', b'{"a":', b''])
def test_decode_json_reads_what_json_loads_reads_where_orjson_differs(raw):
    assert _decoded(L.decode_json, raw) == _decoded(json.loads, raw)


@pytest.mark.parametrize("golden", ["battery-cycles.mcap", "moving-obstacle.mcap"])  # every channel between them
def test_decode_json_of_golden_messages_is_what_json_loads_reads(golden):
    with open(ROOT / "logs" / "golden" / golden, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding == L.MESSAGE_ENCODING:
                assert _shape(L.decode_json(message.data)) == _shape(json.loads(message.data)), channel.topic
