"""Foxglove's well-known channels of a run log (rig/log/foxglove_mirror.py): every message decodes against the schema
stored in the log (the foxglove-sdk's FileDescriptorSet, decoded with google.protobuf, an independent
protobuf implementation), and says what the qrobot.* message it came from says. The layout file opens them."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import foxglove.messages as fm
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from rig import log as L
from rig.log import channels as M
from rig.log import foxglove_mirror as FX
from tests.support.synthlog import write_synthetic_log

ROOT = Path(__file__).resolve().parents[3]
LAYOUT = ROOT / "docs" / "foxglove-layout.json"


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return L.read_log(write_synthetic_log(tmp_path_factory.mktemp("fx") / "run.mcap"))


def decoded(log: L.LogData, topic: str) -> list[tuple[int, object]]:
    sch = log.derived_schemas[topic]
    assert sch.encoding == "protobuf" and sch.name == FX.CHANNELS[topic].get_schema().name
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(sch.data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(sch.name))
    out = []
    for t, data in log.derived[topic]:
        msg = cls.FromString(data)
        assert msg.SerializeToString() == data  # nothing unknown to the schema, nothing lost
        out.append((t, msg))
    return out


def stamp_ns(ts) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos  # google.protobuf.Timestamp


def test_every_channel_is_written_with_the_sdk_schema(log):
    assert set(log.derived) == set(FX.CHANNELS)
    for topic in FX.CHANNELS:
        assert log.derived_schemas[topic].data == bytes(FX.CHANNELS[topic].get_schema().data)
    # the synthetic run has no moving obstacles: the evaluation and event channels still get messages
    assert all(log.derived[t] for t in FX.CHANNELS), {t: len(v) for t, v in log.derived.items()}


def test_world_scene(log):
    (wm,) = log.data(M.WORLD_MAP.topic)
    ((t, scene),) = decoded(log, FX.WORLD)
    ents = {e.id: e for e in scene.entities}
    assert {"cells", "obstacles", "start", "goal", "shortest_path"} <= set(ents)
    assert all(e.frame_id == FX.FRAME_GRID for e in ents.values())
    assert stamp_ns(ents["cells"].timestamp) == t + L.TIME_EPOCH_NS
    h = wm["height"]
    cubes = sorted((c.pose.position.x, c.pose.position.y) for c in ents["obstacles"].cubes)
    assert cubes == sorted((c + 0.5, h - r - 0.5) for r, c in wm["obstacles"])
    assert all(c.color.a == 1.0 for c in ents["obstacles"].cubes)  # filled, opaque
    line = ents["shortest_path"].lines[0]
    assert len(line.points) == len(wm["shortest_path"])
    r, c = wm["goal"]
    assert (line.points[-1].x, line.points[-1].y) == (c + 0.5, h - r - 0.5)
    grid = ents["cells"].lines[0]
    assert len(grid.points) == 2 * (wm["width"] + 1 + h + 1)


def test_robot_pose_and_transform_follow_the_world_state(log):
    states = log.topic(M.WORLD_STATE.topic)
    poses = decoded(log, FX.ROBOT_POSE)
    tfs = decoded(log, FX.TF)
    assert len(poses) == len(tfs) == len(states)
    h = log.data(M.WORLD_MAP.topic)[0]["height"]
    for m, (t, pose), (_, tf) in zip(states, poses, tfs, strict=True):
        assert t == m.log_time and stamp_ns(pose.timestamp) == m.log_time + L.TIME_EPOCH_NS
        d = m.data
        assert (pose.pose.position.x, pose.pose.position.y) == (d["col"] + 0.5, h - d["row"] - 0.5)
        yaw = 2 * math.atan2(pose.pose.orientation.z, pose.pose.orientation.w)
        assert math.isclose(math.cos(yaw), math.cos(FX.heading_yaw(d["heading"])), abs_tol=1e-9)
        assert math.isclose(math.sin(yaw), math.sin(FX.heading_yaw(d["heading"])), abs_tol=1e-9)
        assert (tf.parent_frame_id, tf.child_frame_id) == (FX.FRAME_GRID, FX.FRAME_ROBOT)
        assert (tf.translation.x, tf.translation.y) == (pose.pose.position.x, pose.pose.position.y)


def test_robot_pose_bytes_are_the_sdks_encoding_of_the_whole_message(log):
    """The mirror joins a cached encoding of the place to the timestamp's: the bytes must be those of the
    SDK encoding each message whole (as the logs were written before; a difference would change them)."""
    states = log.topic(M.WORLD_STATE.topic)
    h = log.data(M.WORLD_MAP.topic)[0]["height"]
    for m, (_, pose), (_, tf) in zip(states, log.derived[FX.ROBOT_POSE], log.derived[FX.TF], strict=True):
        d = m.data
        ts = FX.timestamp(m.log_time + L.TIME_EPOCH_NS)
        position = fm.Vector3(x=d["col"] + 0.5, y=h - d["row"] - 0.5, z=0.1)
        rotation = FX.yaw_quaternion(FX.heading_yaw(d["heading"]))
        assert pose == fm.PoseInFrame(timestamp=ts, frame_id=FX.FRAME_GRID,
                                      pose=fm.Pose(position=position, orientation=rotation)).encode()
        assert tf == fm.FrameTransform(timestamp=ts, parent_frame_id=FX.FRAME_GRID, child_frame_id=FX.FRAME_ROBOT,
                                       translation=position, rotation=rotation).encode()


def test_paths(log):
    wm = log.data(M.WORLD_MAP.topic)[0]
    evals = log.data(M.EVALUATION.topic)
    paths = decoded(log, FX.PATH_EVALUATION)
    assert len(paths) == len(evals)
    for e, (_, p) in zip(evals, paths, strict=True):
        assert [(q.position.x, q.position.y) for q in p.poses] == \
            [(c % wm["width"] + 0.5, wm["height"] - c // wm["width"] - 0.5) for c in e["path"]]
    learn = decoded(log, FX.PATH_LEARN)
    summaries = log.data(M.EPISODE_SUMMARY.topic)
    assert len(learn) == len(summaries)
    # the learning path of an episode starts at the start cell and has one pose per cell entered
    r, c = wm["start"]
    for s, (_, p) in zip(summaries, learn, strict=True):
        assert (p.poses[0].position.x, p.poses[0].position.y) == (c + 0.5, wm["height"] - r - 0.5)
        assert 1 <= len(p.poses) <= s["steps"] + 1


def test_q_grid_holds_max_q_visits_and_greedy_action(log):
    qs = log.topic(M.Q_TABLE.topic)
    grids = decoded(log, FX.Q_GRID)
    assert len(grids) == len(qs)
    wm = log.data(M.WORLD_MAP.topic)[0]
    obstacles = {r * wm["width"] + c for r, c in wm["obstacles"]}
    m, (_, g) = qs[-1], grids[-1]
    q = m.data
    w, h = q["width"], q["height"]
    assert g.column_count == w and g.cell_stride == FX.Q_CELL.size and g.row_stride == w * g.cell_stride
    assert [(f.name, f.offset) for f in g.fields] == [(n, o) for n, o, _ in FX.Q_FIELDS]
    assert len(g.data) == w * h * g.cell_stride
    visits_total = 0
    for grid_row in range(h):
        for col in range(w):
            cell = (h - 1 - grid_row) * w + col
            max_q, visits, greedy = FX.Q_CELL.unpack_from(g.data, (grid_row * w + col) * g.cell_stride)
            visits_total += visits
            if cell in obstacles:
                assert math.isnan(max_q) and visits == 0
            else:
                want = max(q["q"][cell * 8:cell * 8 + 8]) / (1 << q["frac_bits"])
                assert max_q == struct.unpack("<f", struct.pack("<f", want))[0]
                assert greedy == q["greedy"][cell]
    assert visits_total > 0


def test_events_carry_power_and_verdicts(log):
    events = [e for _, e in decoded(log, FX.EVENTS)]
    texts = [e.message for e in events]
    assert sum(t.startswith("power ") for t in texts) == len(log.data(M.POWER.topic))
    verdicts = log.data(M.EXPECTATION.topic)
    for v in verdicts:
        (e,) = [e for e in events if e.message.startswith(f"expectation {v['name']}:")]
        assert e.level == (fm.LogLevel.Info.value if v["ok"] else fm.LogLevel.Error.value)


def test_a_failed_verdict_is_an_error_event(tmp_path, synthetic_log):
    log = L.read_log(synthetic_log("bad.mcap", stats_fault_at_episode=5))
    failed = [v["name"] for v in log.data(M.EXPECTATION.topic) if not v["ok"]]
    assert failed
    errors = [e.message for _, e in decoded(log, FX.EVENTS) if e.level == fm.LogLevel.Error.value]
    assert [m.split(":")[0] for m in errors] == [f"expectation {n}" for n in failed]


def test_layout_opens_the_world_the_curves_and_the_log():
    """docs/foxglove-layout.json is what tools/foxglove_layout.py builds with the SDK's layout classes now,
    and its panels name channels the log has."""
    import importlib.util
    spec = importlib.util.spec_from_file_location("foxglove_layout", ROOT / "tools" / "foxglove_layout.py")
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    assert json.loads(LAYOUT.read_text()) == json.loads(tool.layout().to_json()), \
        "docs/foxglove-layout.json is stale: run tools/foxglove_layout.py"
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)
    walk(json.loads(LAYOUT.read_text()))
    kinds = {p["panelType"] for p in panels}
    assert {"ThreeDee", "Plot", "Log"} <= kinds
    three_d = next(p for p in panels if p["panelType"] == "ThreeDee")
    assert set(three_d["config"]["topics"]) <= set(FX.CHANNELS)
    series = [s["value"] for p in panels if p["panelType"] == "Plot" for s in p["config"]["paths"]]
    for s in series:
        topic, field = s.rsplit(".", 1)
        assert field in L.schema(L.CHANNELS[topic])["properties"], s
    logs = {p["config"].get("topicToRender") for p in panels if p["panelType"] == "Log"}
    assert logs == {M.RIG_LOG.topic, FX.EVENTS}
    # every plot against the learning episode (the topic's own episode field), axes named
    for p in (p for p in panels if p["panelType"] == "Plot"):
        c = p["config"]
        assert c["xAxisVal"] == "custom" and c["xAxisPath"]["enabled"] and c["xAxisLabel"] == "learning episode"
        topic, field = c["xAxisPath"]["value"].rsplit(".", 1)
        assert field in ("episode", "after_episode") and field in L.schema(L.CHANNELS[topic])["properties"]
        assert {s["value"].rsplit(".", 1)[0] for s in c["paths"]} == {topic}   # a series on the x axis's topic
        assert c["yAxisLabel"]
