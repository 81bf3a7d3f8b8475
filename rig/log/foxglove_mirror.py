"""Foxglove's well-known channels of a run log, derived from the rig's own messages as they are written.

The qrobot.* channels (JSON, rig/log/schemas/) stay the one source of truth: ``FoxgloveMirror.derive`` turns each
of those messages into the Foxglove messages it implies, so Foxglove's 3D, plot and log panels have something
to draw. The channels, their schemas and the frames ``grid`` and ``robot``: docs/log-format.md.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import foxglove.messages as fm

from rig.board import protocol as P
from rig.log import channels as M

FRAME_GRID = "grid"
FRAME_ROBOT = "robot"
MESSAGE_ENCODING = "protobuf"

# topic -> foxglove-sdk message class. The order fixes their channel ids, after the qrobot.* channels.
WORLD = "/foxglove/world"
ROBOT_POSE = "/foxglove/robot/pose"
TF = "/foxglove/tf"
PATH_LEARN = "/foxglove/path/learn"
PATH_EVALUATION = "/foxglove/path/evaluation"
Q_GRID = "/foxglove/q"
EVENTS = "/foxglove/events"
CHANNELS: dict[str, type] = {
    WORLD: fm.SceneUpdate,
    ROBOT_POSE: fm.PoseInFrame,
    TF: fm.FrameTransform,
    PATH_LEARN: fm.PosesInFrame,
    PATH_EVALUATION: fm.PosesInFrame,
    Q_GRID: fm.Grid,
    EVENTS: fm.Log,
}

# The /foxglove/q grid: one 12-byte element per cell (little-endian), row 0 = the southern row.
Q_FIELDS = (("max_q", 0, fm.PackedElementFieldNumericType.Float32),
            ("visits", 4, fm.PackedElementFieldNumericType.Uint32),
            ("greedy", 8, fm.PackedElementFieldNumericType.Uint8))
Q_CELL = struct.Struct("<fIB3x")

OBSTACLE_HEIGHT = 0.6
GRID_LINE = fm.Color(r=0.55, g=0.55, b=0.55, a=1.0)
OBSTACLE = fm.Color(r=0.25, g=0.25, b=0.3, a=1.0)
MOVING_OBSTACLE = fm.Color(r=0.95, g=0.45, b=0.1, a=1.0)
START = fm.Color(r=0.2, g=0.4, b=0.95, a=0.8)
GOAL = fm.Color(r=0.95, g=0.8, b=0.1, a=0.9)
SHORTEST = fm.Color(r=0.1, g=0.75, b=0.3, a=1.0)


def schemas() -> dict[str, fm.Schema]:
    """topic -> the SDK's schema (name, encoding ``protobuf``, FileDescriptorSet bytes)."""
    return {topic: cls.get_schema() for topic, cls in CHANNELS.items()}


def timestamp(log_time_ns: int) -> fm.Timestamp:
    return fm.Timestamp(log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)


def yaw_quaternion(yaw: float) -> fm.Quaternion:
    return fm.Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def heading_yaw(heading: int) -> float:
    """Direction 0..7 (N NE E ...) as a yaw in the grid frame (0 = east, counter-clockwise)."""
    return math.pi / 2 - heading * math.pi / 4


XYZ = tuple[float, float, float]


def _vec(p: XYZ) -> fm.Vector3:
    return fm.Vector3(x=p[0], y=p[1], z=p[2])


def _pt(p: XYZ) -> fm.Point3:
    return fm.Point3(x=p[0], y=p[1], z=p[2])


@dataclass
class _World:
    width: int
    height: int
    obstacles: frozenset[int]
    moving: bool

    def center(self, row: int, col: int, z: float = 0.0) -> XYZ:
        return (col + 0.5, self.height - row - 0.5, z)

    def cell_center(self, cell: int, z: float = 0.0) -> XYZ:
        return self.center(*divmod(cell, self.width), z=z)


class FoxgloveMirror:
    """Keeps what the derivation needs (the world, the learning episode's path, the visits per cell) and
    answers each written message with its Foxglove messages: [(topic, encoded bytes)]."""

    def __init__(self, epoch_ns: int):
        self.epoch_ns = epoch_ns
        self.world: _World | None = None
        self._learn_path: list[int] = []
        self._learn_episode = 0
        self._visits: list[int] = []
        # (row, col, heading) -> the encoded fields after the timestamp of its PoseInFrame and FrameTransform:
        # built once per place and heading, not for each of the thousands of world states that repeat it
        self._robot_poses: dict[tuple[int, int, int], tuple[bytes, bytes]] = {}
        # (cell, next cell or None) -> the Pose of a path point: the learning paths repeat them thousands of times
        self._path_poses: dict[tuple[int, int | None], fm.Pose] = {}
        # the moving obstacles' places -> their cubes (the obstacles' paths repeat)
        self._moving_cubes: dict[tuple[tuple[int, int], ...], list[fm.CubePrimitive]] = {}
        self._handlers: dict[str, Callable[[int, dict], list[tuple[str, bytes]]]] = {
            M.WORLD_MAP.topic: self._map, M.WORLD_STATE.topic: self._state, M.EPISODE_SUMMARY.topic: self._episode,
            M.EVALUATION.topic: self._evaluation, M.Q_TABLE.topic: self._q, M.POWER.topic: self._power,
            M.EXPECTATION.topic: self._expectation,
        }
        self.topics: frozenset[str] = frozenset(self._handlers)  # derive gives nothing for any other topic

    def derive(self, topic: str, t_ns: int, data: dict) -> list[tuple[str, bytes]]:
        handler = self._handlers.get(topic)
        if handler is None or (self.world is None and topic != M.WORLD_MAP.topic):
            return []
        return handler(self.epoch_ns + t_ns, data)

    # ---- world ----
    def _map(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        w, h = d["width"], d["height"]
        obstacles = frozenset(r * w + c for r, c in d["obstacles"])
        self.world = world = _World(w, h, obstacles, bool(d["moving"]))
        self._visits = [0] * (w * h)
        self._robot_poses = {}
        self._path_poses = {}
        self._moving_cubes = {}
        entity = partial(fm.SceneEntity, timestamp=timestamp(t), frame_id=FRAME_GRID)
        points: list[fm.Point3] = []
        for x in range(w + 1):
            points += [fm.Point3(x=float(x), y=0.0, z=0.0), fm.Point3(x=float(x), y=float(h), z=0.0)]
        for y in range(h + 1):
            points += [fm.Point3(x=0.0, y=float(y), z=0.0), fm.Point3(x=float(w), y=float(y), z=0.0)]
        entities = [
            entity(id="cells", lines=[fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, thickness=0.03,
                                                       points=points, color=GRID_LINE)]),
            entity(id="obstacles", cubes=[self._cube(world.cell_center(c, OBSTACLE_HEIGHT / 2), OBSTACLE_HEIGHT,
                                                     OBSTACLE) for c in sorted(obstacles)]),
            entity(id="start", cubes=[self._cube(world.center(*d["start"], 0.01), 0.02, START)]),
            entity(id="goal", cubes=[self._cube(world.center(*d["goal"], 0.01), 0.02, GOAL)])]
        if d["shortest_path"]:
            entities.append(entity(id="shortest_path", lines=[
                fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.08, color=SHORTEST,
                                 points=[_pt(world.cell_center(c, 0.05)) for c in d["shortest_path"]])]))
        for i, mob in enumerate(d["moving"]):
            entities.append(entity(id=f"moving_path/{i}", lines=[
                fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, thickness=0.04, color=MOVING_OBSTACLE,
                                 points=[_pt(world.center(r, c, 0.02)) for r, c in mob["path"]])]))
        return [(WORLD, fm.SceneUpdate(entities=entities).encode())]

    @staticmethod
    def _cube(center: XYZ, height: float, color: fm.Color) -> fm.CubePrimitive:
        return fm.CubePrimitive(pose=fm.Pose(position=_vec(center), orientation=yaw_quaternion(0.0)),
                                size=fm.Vector3(x=0.96, y=0.96, z=height), color=color)

    def _state(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        world = self.world
        ts = timestamp(t)
        key = (d["row"], d["col"], d["heading"])
        robot = self._robot_poses.get(key)
        if robot is None:
            robot = self._robot_poses[key] = self._robot_fields(*key)
        # A protobuf message's encoding is its fields' encodings end to end, here in field-number order (the
        # SDK's encoder; tests/rig/log/test_foxglove.py checks it), and both messages have the timestamp as
        # field 1: the timestamp's encoding (a PoseInFrame of it alone) then the place's fields.
        stamp = fm.PoseInFrame(timestamp=ts).encode()
        out = [(ROBOT_POSE, stamp + robot[0]), (TF, stamp + robot[1])]
        if d["phase"] == M.LEARN:
            if d["episode"] != self._learn_episode:
                self._learn_episode, self._learn_path = d["episode"], []
            if not self._learn_path or self._learn_path[-1] != d["cell"]:
                self._learn_path.append(d["cell"])
                self._visits[d["cell"]] += 1
        if world.moving:
            places = tuple(map(tuple, d["moving_obstacles"]))
            cubes = self._moving_cubes.get(places)
            if cubes is None:
                cubes = self._moving_cubes[places] = [
                    self._cube(world.center(r, c, OBSTACLE_HEIGHT / 2), OBSTACLE_HEIGHT, MOVING_OBSTACLE)
                    for r, c in places]
            out.append((WORLD, fm.SceneUpdate(entities=[fm.SceneEntity(
                timestamp=ts, frame_id=FRAME_GRID, id="moving_obstacles", cubes=cubes)]).encode()))
        return out

    def _robot_fields(self, row: int, col: int, heading: int) -> tuple[bytes, bytes]:
        """The robot's PoseInFrame and FrameTransform at a place and heading, encoded without a timestamp."""
        position = _vec(self.world.center(row, col, 0.1))
        rotation = yaw_quaternion(heading_yaw(heading))
        return (fm.PoseInFrame(frame_id=FRAME_GRID, pose=fm.Pose(position=position, orientation=rotation)).encode(),
                fm.FrameTransform(parent_frame_id=FRAME_GRID, child_frame_id=FRAME_ROBOT, translation=position,
                                  rotation=rotation).encode())

    # ---- paths ----
    def _poses(self, t: int, cells: list[int]) -> bytes:
        cache = self._path_poses
        poses = []
        for i, c in enumerate(cells):
            key = (c, cells[i + 1] if i + 1 < len(cells) else None)
            pose = cache.get(key)
            if pose is None:
                pose = cache[key] = self._path_pose(*key)
            poses.append(pose)
        return fm.PosesInFrame(timestamp=timestamp(t), frame_id=FRAME_GRID, poses=poses).encode()

    def _path_pose(self, cell: int, nxt: int | None) -> fm.Pose:
        """A path point: the cell's centre, facing the next cell (east at the last)."""
        world = self.world
        yaw = 0.0
        if nxt is not None:
            (r0, c0), (r1, c1) = divmod(cell, world.width), divmod(nxt, world.width)
            yaw = math.atan2(r0 - r1, c1 - c0)
        return fm.Pose(position=_vec(world.cell_center(cell, 0.05)), orientation=yaw_quaternion(yaw))

    def _episode(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        if d["episode"] != self._learn_episode or not self._learn_path:
            return []
        return [(PATH_LEARN, self._poses(t, self._learn_path))]

    def _evaluation(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        return [(PATH_EVALUATION, self._poses(t, d["path"]))]

    # ---- the Q table ----
    def _q(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        world = self.world
        w, h = d["width"], d["height"]
        if (w, h) != (world.width, world.height):
            return []
        scale = 1 << d["frac_bits"]
        q, greedy = d["q"], d["greedy"]
        data = bytearray()
        for grid_row in range(h):  # row 0 of the grid is the southern row of the world
            row = h - 1 - grid_row
            for col in range(w):
                cell = row * w + col
                max_q = math.nan if cell in world.obstacles else max(q[cell * P.N_ACTIONS:(cell + 1) * P.N_ACTIONS]) / scale
                data += Q_CELL.pack(max_q, self._visits[cell], greedy[cell])
        grid = fm.Grid(timestamp=timestamp(t), frame_id=FRAME_GRID,
                       pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=-0.01), orientation=yaw_quaternion(0.0)),
                       column_count=w, cell_size=fm.Vector2(x=1.0, y=1.0), row_stride=w * Q_CELL.size,
                       cell_stride=Q_CELL.size,
                       fields=[fm.PackedElementField(name=n, offset=o, type=ty) for n, o, ty in Q_FIELDS],
                       data=bytes(data))
        return [(Q_GRID, grid.encode())]

    # ---- events ----
    def _event(self, t: int, level, text: str) -> list[tuple[str, bytes]]:
        return [(EVENTS, fm.Log(timestamp=timestamp(t), level=level, message=text, name="rig").encode())]

    def _power(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        extra = ", ".join(f"{k} {d[k]}" for k in ("reason", "slot", "generation", "reset_cause", "policy_identical")
                          if d.get(k) is not None)
        return self._event(t, fm.LogLevel.Info, f"power {d['event']} (battery cycle {d['battery_cycle']})"
                           + (f": {extra}" if extra else ""))

    def _expectation(self, t: int, d: dict) -> list[tuple[str, bytes]]:
        return self._event(t, fm.LogLevel.Info if d["ok"] else fm.LogLevel.Error,
                           f"expectation {d['name']}: {'ok' if d['ok'] else 'FAILED'}: {d['detail']}")
