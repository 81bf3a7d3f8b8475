"""Run logs in the rerun viewer: an MCAP run log (docs/log-format.md) converted into a rerun recording.

rerun does not decode the JSON channels of an MCAP file by itself, so the rig converts them into rerun
archetypes; docs/viewing-and-checks.md ("rerun") has the timelines, the entities and how they are sent.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import uuid
from array import array
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rig import log as L
from rig.board import protocol as P
from rig.errors import UsageError
from rig.log import channels as M

APPLICATION_ID = "qrobot-rig"
# uuid5 namespace of the recording ids: recording id = uuid5(namespace, sha256 of the MCAP file).
RECORDING_ID_NAMESPACE = uuid.UUID("5d1c0b8e-3f7a-4b8e-9c41-7a52f0e2b1d3")
TIMELINE_STEP = "step"
TIMELINE_EPISODE = "episode"
TIMELINE_TIME = "emulated_time"
ALL_TIMELINES = (TIMELINE_STEP, TIMELINE_EPISODE, TIMELINE_TIME)
EPISODE_ONLY = (TIMELINE_EPISODE,)  # per-episode and per-evaluation curves: x = the learning episode
STEP_AND_TIME = (TIMELINE_STEP, TIMELINE_TIME)  # per-step curves: x = the step (or the emulated time)
Q_ONE = 1 << 12  # Q3.12 raw -> value

# Colours (RGBA)
COLOR_OBSTACLE = (90, 90, 90, 255)
COLOR_MOVING = (200, 120, 40, 255)
COLOR_START = (60, 110, 220, 160)
COLOR_GOAL = (40, 170, 70, 200)
COLOR_WALL = (30, 30, 30, 255)
COLOR_GRID = (200, 200, 200, 255)
COLOR_SHORTEST = (40, 170, 70, 120)
COLOR_LEARN = (230, 80, 60, 255)
COLOR_EVAL = (60, 110, 220, 255)
COLOR_POLICY = (255, 255, 255, 255)
COLOR_FREE = (235, 235, 235)
# One colour per curve (entity -> RGBA), distinct within each view
CURVE_COLORS = {
    "/curves/episode/steps": (31, 119, 180, 255),
    "/curves/episode/reward": (44, 160, 44, 255),
    "/curves/episode/collisions": (214, 39, 40, 255),
    "/curves/episode/max_q": (148, 103, 189, 255),
    "/curves/episode/battery_cycle": (255, 127, 14, 255),
    "/curves/evaluation/path_length": (31, 119, 180, 255),
    "/curves/evaluation/shortest": (44, 160, 44, 255),
    "/curves/evaluation/collisions": (214, 39, 40, 255),
    "/curves/step/energy": (255, 127, 14, 255),
    "/curves/step/step_cycles": (140, 86, 75, 255),
}
ROBOT_RADIUS = 0.3
PATH_RADIUS = 0.06
ARROW_LENGTH = 0.4
DRAW_GRID, DRAW_OBSTACLE, DRAW_PATH, DRAW_ROBOT, DRAW_HEAT, DRAW_ARROWS = 1.0, 2.0, 3.0, 4.0, 0.5, 5.0
DRAW_CELLS = 0.1  # the filled cells, under the Q heat map
LEVEL_NAMES = {L.LOG_DEBUG: "DEBUG", L.LOG_INFO: "INFO", L.LOG_WARNING: "WARN", L.LOG_ERROR: "ERROR",
               L.LOG_FATAL: "CRITICAL"}


class ViewError(UsageError):
    """A log that cannot be converted, or a viewer that cannot be started (one line)."""


@dataclass
class ConversionStats:
    rrd_path: str
    entities: list[str]
    rows: dict[str, int]  # entity -> rows sent
    recording_id: str


def recording_id_for(mcap_path: str | os.PathLike) -> str:
    with open(mcap_path, "rb") as f:  # hashed a block at a time: a 377 MB log is not held in memory
        digest = hashlib.file_digest(f, "sha256").hexdigest()
    return str(uuid.uuid5(RECORDING_ID_NAMESPACE, digest))


class _Timelines:
    """Maps a log time to the step and episode timelines: a message belongs to the last SENSOR frame sent at
    or before it (step -1 = before the first frame) and to that frame's episode. Fed the SENSOR frames as
    the log is read (8 + 8 bytes each); a row's step is looked up once every frame up to its time is in."""

    def __init__(self) -> None:
        self._times = array("q")
        self._episodes = array("q")

    def sensor(self, t_ns: int, episode: int) -> None:
        self._times.append(t_ns)
        self._episodes.append(episode)

    def steps_at(self, times) -> np.ndarray:
        return np.searchsorted(np.frombuffer(self._times, np.int64), np.asarray(times, np.int64), side="right") - 1

    def episodes_at(self, times) -> np.ndarray:
        i = self.steps_at(times)
        eps = np.frombuffer(self._episodes, np.int64)
        return np.where(i >= 0, eps[np.maximum(i, 0)] if len(eps) else 0, 0)

    def columns(self, times, steps=None, episodes=None, timelines: tuple[str, ...] = ALL_TIMELINES):
        """Time columns of these rows on the given timelines (a curve is on the one it is a function of)."""
        import rerun as rr
        out = []
        if TIMELINE_STEP in timelines:
            steps = self.steps_at(times) if steps is None else steps
            out.append(rr.TimeColumn(TIMELINE_STEP, sequence=np.asarray(steps, dtype=np.int64)))
        if TIMELINE_EPISODE in timelines:
            episodes = self.episodes_at(times) if episodes is None else episodes
            out.append(rr.TimeColumn(TIMELINE_EPISODE, sequence=np.asarray(episodes, dtype=np.int64)))
        if TIMELINE_TIME in timelines:
            out.append(rr.TimeColumn(TIMELINE_TIME, duration=np.asarray(times, dtype="timedelta64[ns]")))
        return out


def _xy(row: int, col: int) -> tuple[float, float]:
    """A cell's centre in the 2D views. Cell (row, col) spans x in [col, col+1), y in [row, row+1) (row 0
    north, at the top): the same square as pixel (col, row) of the Q heat map image."""
    return col + 0.5, row + 0.5


def _centre(cell: int, width: int) -> tuple[float, float]:
    return _xy(cell // width, cell % width)


def _viridis(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    from matplotlib import colormaps
    span = hi - lo if hi > lo else 1.0
    rgba = colormaps["viridis"]((values - lo) / span)
    return (rgba[..., :3] * 255).round().astype(np.uint8)


def blueprint():
    """The default layout (docs/viewing-and-checks.md, "How it is sent"); the episode is the active timeline."""
    import rerun.blueprint as rrb

    def plot(name: str, *entities: str):
        return rrb.TimeSeriesView(origin="/curves", contents=list(entities), name=name)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="/", contents=["/world/**"], name="World"),
                rrb.Tabs(
                    rrb.Spatial2DView(origin="/", contents=["/q/final/**", "/world/grid/**"],
                                      name="Q values and policy (final table)"),
                    rrb.Spatial2DView(origin="/", contents=["/q/heatmap", "/q/policy", "/world/grid/**"],
                                      name="Q values and policy (at the time cursor)"),
                ),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                plot("Steps per episode", "/curves/episode/steps"),
                plot("Reward per episode", "/curves/episode/reward"),
                plot("Collisions and battery cycles per episode", "/curves/episode/collisions",
                     "/curves/episode/battery_cycle"),
                plot("Max Q after each episode", "/curves/episode/max_q"),
                plot("Evaluation path length against the shortest", "/curves/evaluation/**"),
                rrb.Tabs(
                    # on the step and emulated_time timelines only: pick one of those in the time panel
                    plot("Battery energy per step (timeline step)", "/curves/step/energy"),
                    plot("Step cycles per step (timeline step)", "/curves/step/step_cycles"),
                ),
                rrb.Tabs(
                    rrb.TextLogView(origin="/log", contents=["/log/rig", "/log/power"], name="Rig log and power"),
                    rrb.TextLogView(origin="/log/serial", name="Serial traffic"),
                    rrb.TextDocumentView(origin="/eeprom", name="EEPROM statistics"),
                    rrb.TextDocumentView(origin="/run", name="Run"),
                ),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline=TIMELINE_EPISODE),
        collapse_panels=True,
    )


def _markdown_table(rows: list[tuple[str, ...]], head: tuple[str, ...]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


# Rows of a per-step or text entity are sent in batches of this many (one send_columns each, then a flush to
# the file), so a long log's conversion holds one batch per entity, not the whole log: with rerun, numpy and
# matplotlib loaded (~110 MB), the 16x16 log of bench/log_read_speed.py peaked at 354 MB with 2^17 rows a
# batch, 206 MB with 2^14, 195 MB with 2^12 (and its Q tables spilled to a file). A log with fewer rows sends
# each entity once.
BATCH_ROWS = 1 << 12


class _Batch:
    """The rows of one group of entities not yet sent: columns of plain values (array module or lists),
    sent when BATCH_ROWS are in. The rows at the batch's last log time wait for the next batch: a SENSOR
    frame logged after them at the same time still counts for their step."""

    def __init__(self, send, flushed, *fields: str):
        self.send = send  # send(columns: dict field -> list of values) for rows in log-time order
        self.flushed = flushed  # after a batch sent before the end: the recording's flush
        self.fields = fields
        self.cols: dict[str, list] = {f: [] for f in fields}
        self.times = self.cols["t"]

    def add(self, *values) -> None:
        for f, v in zip(self.fields, values, strict=True):
            self.cols[f].append(v)
        if len(self.times) >= BATCH_ROWS:
            self.flush(final=False)

    def flush(self, final: bool = True) -> None:
        n = len(self.times)
        if not final:
            last = self.times[-1]
            while n and self.times[n - 1] == last:
                n -= 1
            if n == 0:
                return
        if n == 0:
            return
        part = {f: c[:n] for f, c in self.cols.items()}
        for c in self.cols.values():
            del c[:n]
        self.send(part)
        if not final:
            self.flushed()


def mcap_to_rrd(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike) -> ConversionStats:
    """Convert one run log into a rerun recording (.rrd) with the default blueprint embedded, reading the
    log once as a stream (memory: a batch of rows per entity, BATCH_ROWS, and a few bytes per step for the
    timelines and the learning paths). Raises ViewError (one line) for a file that is not a run log."""
    import rerun as rr
    mcap_path, rrd_path = os.fspath(mcap_path), os.fspath(rrd_path)
    try:
        log = L.LogStream(mcap_path).head()
        messages = iter(log)
        wmap = None
        early: list[L.LogMessage] = []  # messages before the map (a rig run log has none)
        for m in messages:
            if m.topic == M.WORLD_MAP.topic:
                wmap = m.data
            early.append(m)
            if wmap is not None:
                break
    except L.LogError as e:
        raise ViewError(str(e)) from None
    if wmap is None:
        raise ViewError(f"{mcap_path}: no /world/map message (not a run log, or cut before the run started)")
    width, height = wmap["width"], wmap["height"]
    if not Path(rrd_path).parent.is_dir():
        raise ViewError(f"{rrd_path}: the directory {Path(rrd_path).parent} does not exist")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id_for(mcap_path), send_properties=False)
    tmp = f"{rrd_path}.partial"
    rec.save(tmp, default_blueprint=blueprint())
    rows: dict[str, int] = {}

    def static(entity: str, *archetypes) -> None:
        rec.log(entity, *archetypes, static=True)
        rec.flush()  # one chunk per static log: the micro-batcher would group them by wall-clock timing
        rows[entity] = rows.get(entity, 0) + 1

    def columns(entity: str, index, cols, n: int) -> None:
        if n == 0:
            return
        rec.send_columns(entity, indexes=index, columns=cols)
        rows[entity] = rows.get(entity, 0) + n

    def curve(entity: str, index, values) -> None:
        columns(entity, index, rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)), len(values))

    scenario = log.metadata.get(L.META_SCENARIO, {})
    rec.send_recording_name(f"{scenario.get('name', Path(mcap_path).stem)} ({scenario.get('method', '?')})")
    rec.flush()  # through the micro-batcher like a static log: its own chunk, before the bulk columns
    tl = _Timelines()

    # ---- the grid: static ----
    walls = [[(0, 0), (width, 0), (width, height), (0, height), (0, 0)]]
    grid = [[(c, 0), (c, height)] for c in range(1, width)] + [[(0, r), (width, r)] for r in range(1, height)]
    static("/world/grid/walls", rr.LineStrips2D(walls, colors=COLOR_WALL, radii=0.05, draw_order=DRAW_GRID))
    if grid:
        static("/world/grid/lines", rr.LineStrips2D(grid, colors=COLOR_GRID, radii=0.01, draw_order=DRAW_GRID))
    if wmap["obstacles"]:
        static("/world/grid/obstacles", rr.Boxes2D(centers=[_xy(r, c) for r, c in wmap["obstacles"]],
                                                   half_sizes=[(0.5, 0.5)] * len(wmap["obstacles"]),
                                                   colors=COLOR_OBSTACLE, draw_order=DRAW_OBSTACLE))
    for name, color, label in (("start", COLOR_START, "S"), ("goal", COLOR_GOAL, "G")):
        static(f"/world/grid/{name}", rr.Boxes2D(centers=[_xy(*wmap[name])], half_sizes=[(0.45, 0.45)],
                                                 colors=color, labels=[label], draw_order=DRAW_OBSTACLE))
    if wmap["shortest_path"]:
        static("/world/shortest_path", rr.LineStrips2D([[_centre(c, width) for c in wmap["shortest_path"]]],
                                                       colors=COLOR_SHORTEST, radii=0.15, draw_order=DRAW_PATH))
    # filled cells: one pixel per cell (pixel (col, row) = the cell's square), under everything else
    cells = np.tile(np.array(COLOR_FREE, np.uint8), (height, width, 1))
    for r, c in wmap["obstacles"]:
        cells[r, c] = COLOR_OBSTACLE[:3]
    cells[wmap["start"][0], wmap["start"][1]] = COLOR_START[:3]
    cells[wmap["goal"][0], wmap["goal"][1]] = COLOR_GOAL[:3]
    static("/world/grid/cells", rr.Image(cells, color_model="RGB", draw_order=DRAW_CELLS))
    for entity, color in CURVE_COLORS.items():
        static(entity, rr.SeriesLines(colors=[color], names=[entity.rsplit("/", 1)[1].replace("_", " ")]))
    if scenario.get("text"):
        static("/run/scenario", rr.TextDocument(f"```yaml\n{scenario['text']}\n```", media_type="text/markdown"))

    # ---- per step: the robot, moving obstacles, energy, step cycles (sent a batch at a time) ----
    def send_states(c: dict[str, list]) -> None:
        times, n = c["t"], len(c["t"])
        steps, eps = tl.steps_at(times), c["episode"]
        pos = np.column_stack([np.asarray(c["col"], np.float32) + 0.5, np.asarray(c["row"], np.float32) + 0.5])
        colors = np.where(np.asarray(c["learn"], bool)[:, None], np.array(COLOR_LEARN, np.uint8),
                          np.array(COLOR_EVAL, np.uint8)).astype(np.uint8)
        columns("/world/robot", tl.columns(times, steps, eps),
                rr.Points2D.columns(positions=pos, colors=colors, radii=np.full(n, ROBOT_RADIUS, np.float32),
                                    draw_order=np.full(n, DRAW_ROBOT, np.float32)), n)
        heads = _HEADINGS[np.asarray(c["heading"], np.intp)] * np.float32(ARROW_LENGTH)
        columns("/world/robot/heading", tl.columns(times, steps, eps),
                rr.Arrows2D.columns(origins=pos, vectors=heads), n)
        curve("/curves/step/energy", tl.columns(times, steps, eps, STEP_AND_TIME), c["energy"])
        if wmap["moving"]:
            lengths = [len(o) for o in c["moving"]]
            centres = [_xy(r, c_) for o in c["moving"] for r, c_ in o]
            columns("/world/moving_obstacles", tl.columns(times, steps, eps),
                    rr.Boxes2D.columns(centers=np.array(centres, dtype=np.float32).reshape(-1, 2),
                                       half_sizes=np.full((len(centres), 2), 0.45, np.float32),
                                       colors=np.tile(np.array(COLOR_MOVING, np.uint8), (len(centres), 1)))
                    .partition(lengths), n)

    def send_actions(c: dict[str, list]) -> None:
        curve("/curves/step/step_cycles", tl.columns(c["t"], None, None, STEP_AND_TIME), c["step_cycles"])

    def text_log(entity: str):
        def send(c: dict[str, list]) -> None:
            columns(entity, tl.columns(c["t"]), rr.TextLog.columns(text=c["text"], level=c["level"]), len(c["t"]))
        return _Batch(send, rec.flush, "t", "text", "level")

    moving = bool(wmap["moving"])
    states = _Batch(send_states, rec.flush, "t", "episode", "row", "col", "learn", "heading", "energy", "moving")
    actions = _Batch(send_actions, rec.flush, "t", "step_cycles")
    texts = {M.RIG_LOG.topic: text_log("/log/rig"), M.POWER.topic: text_log("/log/power"),
             M.SERIAL_TX.topic: text_log("/log/serial/tx"), M.SERIAL_RX.topic: text_log("/log/serial/rx")}
    # per episode: kept to the end (a few numbers an episode; the learning path a cell per step)
    summaries: dict[str, list] = {"t": [], "episode": [], "reward_sum": [], "steps": [], "collisions": [],
                                  "battery_cycle": []}
    paths: dict[int, array] = {}  # learning episode -> its cells
    path_times: dict[int, int] = {}  # learning episode -> the time of its last world state
    qs = _QTables(width * height)
    evals: list[L.LogMessage] = []
    stats: list[L.LogMessage] = []
    expectations: list[dict] = []
    summary: list[dict] = []
    t_end: int | None = None
    learn = M.LEARN

    try:
        for m in itertools.chain(early, messages):
            topic, t, d = m.topic, m.log_time, m.data
            if t_end is None or t > t_end:
                t_end = t
            if topic == M.SENSORS.topic:
                tl.sensor(t, d["episode"])
            elif topic == M.WORLD_STATE.topic:
                phase = d["phase"]
                states.add(t, d["episode"], d["row"], d["col"], phase == learn, d["heading"], d["energy"],
                           d["moving_obstacles"] if moving else None)
                if phase == learn:
                    ep = d["episode"]
                    cells_ = paths.get(ep)
                    if cells_ is None:
                        cells_ = paths[ep] = array("H")
                    cells_.append(d["cell"])
                    path_times[ep] = t
            elif topic == M.ACTION.topic:
                actions.add(t, d["step_cycles"])
            elif topic in texts:
                if topic == M.RIG_LOG.topic:
                    texts[topic].add(t, d["message"], LEVEL_NAMES.get(d["level"], "INFO"))
                elif topic == M.POWER.topic:
                    texts[topic].add(t, " ".join(f"{k}={v}" for k, v in sorted(d.items()) if v not in (None, "")),
                                     "INFO")
                else:
                    texts[topic].add(t, d["hex"], "TRACE")
            elif topic == M.EPISODE_SUMMARY.topic:
                for k, col in summaries.items():
                    col.append(t if k == "t" else d[k])
            elif topic == M.Q_TABLE.topic:
                qs.add(t, d["episode"], d["q"], d["greedy"])
            elif topic == M.EVALUATION.topic:
                evals.append(m)
            elif topic == M.EEPROM_STATS.topic:
                stats.append(m)
            elif topic == M.EXPECTATION.topic:
                expectations.append(d)
            elif topic == M.RUN_SUMMARY.topic:
                summary.append(d)
    except L.LogError as e:
        rec.disconnect()
        Path(tmp).unlink(missing_ok=True)
        raise ViewError(str(e)) from None
    states.flush()
    actions.flush()

    # ---- per episode: curves, the path, Q heat map and greedy policy ----
    if summaries["t"]:
        times, eps = summaries["t"], summaries["episode"]
        for field, entity in (("reward_sum", "reward"), ("steps", "steps"), ("collisions", "collisions"),
                              ("battery_cycle", "battery_cycle")):
            curve(f"/curves/episode/{entity}", tl.columns(times, None, eps, EPISODE_ONLY), summaries[field])
    _episode_paths(tl, paths, path_times, columns, width)
    if qs.count:
        obstacles = {r * width + c for r, c in wmap["obstacles"]}
        free = [c for c in range(width * height) if c not in obstacles]
        lo, hi = qs.lo / Q_ONE, qs.hi / Q_ONE
        fmt = rr.components.ImageFormat(width=width, height=height, color_model="RGB", channel_datatype="U8")
        static("/q/heatmap", rr.Image.from_fields(format=fmt, draw_order=DRAW_HEAT))
        origins = np.array([_centre(c, width) for c in free], dtype=np.float32)
        directions = np.array([d[::-1] for d in P.DIRECTIONS], dtype=np.float32)
        for times, eps, best_raw, greedy in qs.batches():
            n = len(times)
            best = (best_raw.astype(np.float64) / Q_ONE).reshape(n, height, width)
            heat = _viridis(best, lo, hi)
            for r, c in wmap["obstacles"]:
                heat[:, r, c] = COLOR_OBSTACLE[:3]
            columns("/q/heatmap", tl.columns(times, None, eps), rr.Image.columns(buffer=heat.reshape(n, -1)), n)
            vec = directions[greedy[:, free].astype(np.intp)].reshape(-1, 2) * ARROW_LENGTH
            columns("/q/policy", tl.columns(times, None, eps),
                    rr.Arrows2D.columns(origins=np.tile(origins, (n, 1)), vectors=vec,
                                        colors=np.tile(np.array(COLOR_POLICY, np.uint8), (n * len(free), 1)))
                    .partition([len(free)] * n), n)
            curve("/curves/episode/max_q", tl.columns(times, None, eps, EPISODE_ONLY), best.reshape(n, -1).max(axis=1))
            rec.flush()
        # the last table, static: the Q view shows it whatever the time cursor
        static("/q/final/heatmap", rr.Image(heat[-1], color_model="RGB", draw_order=DRAW_HEAT))
        static("/q/final/policy", rr.Arrows2D(origins=origins, vectors=vec[-len(free):] if free else np.zeros((0, 2)),
                                              colors=COLOR_POLICY, draw_order=DRAW_ARROWS))
        static("/q/range", rr.TextDocument(f"heat map: max Q over actions, {lo:.3f} (dark) .. {hi:.3f} (yellow)"))
    qs.close()

    if evals:
        times = [m.log_time for m in evals]
        eps = [m.data["after_episode"] for m in evals]
        for field, entity in (("path_length", "path_length"), ("shortest_path_length", "shortest"),
                              ("collisions", "collisions")):
            curve(f"/curves/evaluation/{entity}", tl.columns(times, None, eps, EPISODE_ONLY),
                  [m.data[field] if m.data[field] is not None else np.nan for m in evals])
        strips = [[_centre(c, width) for c in m.data["path"]] for m in evals]
        columns("/world/path/evaluation", tl.columns(times, None, eps),
                rr.LineStrips2D.columns(strips=strips, colors=np.tile(np.array(COLOR_EVAL, np.uint8), (len(evals), 1)),
                                        radii=np.full(len(evals), PATH_RADIUS * 1.5, np.float32)), len(evals))

    # ---- text logs: the rig's messages, power events, serial traffic ----
    for batch in texts.values():
        batch.flush()

    # ---- documents: EEPROM statistics, expectations, summary ----
    if stats:
        docs = []
        for m in stats:
            d = m.data
            keys = [k for k in d["world"]]
            table = _markdown_table([(k, d["robot"].get(k), d["world"][k]) for k in keys], ("count", "robot", "world"))
            verdict = "match" if d["match"] else "MISMATCH: " + "; ".join(d["mismatches"])
            docs.append(f"### {d['when']} (battery cycle {d['battery_cycle']}): {verdict}\n\n{table}\n\n"
                        f"statistics record CRC {'ok' if d['robot'].get('crc_ok') else 'BAD'}")
        times = [m.log_time for m in stats]
        columns(M.EEPROM_STATS.topic,  # the entity is named after its channel
                tl.columns(times), rr.TextDocument.columns(
            text=docs, media_type=["text/markdown"] * len(docs)), len(docs))
    if expectations or summary:
        parts = []
        if summary:
            s = summary[-1]
            parts.append("### Run summary\n\n" + _markdown_table([(k, s[k]) for k in sorted(s)], ("field", "value")))
        if expectations:
            parts.append("### Expectations\n\n" + _markdown_table(
                [(e["name"], "ok" if e["ok"] else "FAILED", e["detail"]) for e in expectations],
                ("expectation", "result", "detail")))
        columns("/run/result", tl.columns([t_end]), rr.TextDocument.columns(
            text=["\n\n".join(parts)], media_type=["text/markdown"]), 1)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, rrd_path)
    return ConversionStats(rrd_path, sorted(rows), rows, rec.get_recording_id() or "")


Q_BATCH_TABLES = 1024  # Q tables colored and sent at a time (a 16x16 table: 768 bytes of image, 256 arrows)


class _QTables:
    """The Q tables of a log, a few bytes a cell each (the largest raw Q of the cell, int16, and its greedy
    action, int8) in a temporary file: their colour scale (the smallest and the largest Q of them all) is known
    only at the end, and a soak's 10^5 tables would not fit the conversion's memory."""

    def __init__(self, cells: int):
        self.cells = cells
        self.count = 0
        self.lo = self.hi = 0
        self.times, self.episodes = array("q"), array("q")
        self._file = tempfile.TemporaryFile(prefix="rig-view-q-")

    def add(self, t: int, episode: int, q: list[int], greedy: list[int]) -> None:
        best = np.asarray(q, dtype=np.int16).reshape(self.cells, P.N_ACTIONS).max(axis=1)
        lo, hi = int(best.min()), int(best.max())
        self.lo, self.hi = (lo, hi) if not self.count else (min(self.lo, lo), max(self.hi, hi))
        self._file.write(best.tobytes() + np.asarray(greedy, dtype=np.int8).tobytes())
        self.times.append(t)
        self.episodes.append(episode)
        self.count += 1

    def batches(self):
        """(times, episodes, best raw Q (n, cells), greedy (n, cells)) Q_BATCH_TABLES tables at a time."""
        self._file.seek(0)
        row = self.cells * 3
        for i in range(0, self.count, Q_BATCH_TABLES):
            n = min(Q_BATCH_TABLES, self.count - i)
            raw = np.frombuffer(self._file.read(n * row), dtype=np.uint8).reshape(n, row)
            best = raw[:, :self.cells * 2].copy().view(np.int16)
            greedy = raw[:, self.cells * 2:].copy().view(np.int8)
            yield list(self.times[i:i + n]), list(self.episodes[i:i + n]), best, greedy

    def close(self) -> None:
        self._file.close()


# heading -> the arrow's (x, y) per unit length (P.DIRECTIONS is (row, col))
_HEADINGS = np.array([d[::-1] for d in P.DIRECTIONS], dtype=np.float32)


def _episode_paths(tl: _Timelines, paths: dict[int, array], path_times: dict[int, int], columns,
                   width: int) -> None:
    """The robot's path per learning episode (its cells from the world states), stamped at the episode's
    last world state; sent BATCH_ROWS cells at a time."""
    import rerun as rr
    eps = sorted(paths)
    i = 0
    while i < len(eps):
        j, cells = i, 0
        while j < len(eps) and (j == i or cells + len(paths[eps[j]]) <= BATCH_ROWS):
            cells += len(paths[eps[j]])
            j += 1
        part = eps[i:j]
        strips = [[_centre(c, width) for c in paths[e]] for e in part]
        columns("/world/path/learn", tl.columns([path_times[e] for e in part], None, part),
                rr.LineStrips2D.columns(strips=strips, colors=np.tile(np.array(COLOR_LEARN, np.uint8), (len(part), 1)),
                                        radii=np.full(len(part), PATH_RADIUS, np.float32)), len(part))
        i = j


def rerun_executable() -> str:
    """The rerun viewer that comes with rerun-sdk (next to this Python), else the one on PATH."""
    local = Path(sys.executable).with_name("rerun")
    if local.exists():
        return str(local)
    found = shutil.which("rerun")
    if not found:
        raise ViewError("the rerun viewer is not installed (pip install rerun-sdk)")
    return found


def view(mcap_path: str | os.PathLike, save: str | os.PathLike | None = None) -> ConversionStats:
    """Convert a log; with save, only write the recording there; otherwise spawn the viewer on it."""
    if save is not None:
        return mcap_to_rrd(mcap_path, save)
    out = Path(tempfile.mkdtemp(prefix="rig-view-")) / (Path(mcap_path).stem + ".rrd")
    stats = mcap_to_rrd(mcap_path, out)
    try:
        subprocess.Popen([rerun_executable(), str(out)], start_new_session=True)
    except OSError as e:
        raise ViewError(f"cannot start the rerun viewer: {e.strerror}") from None
    return stats


SCREENSHOT_SIZE = (1600, 1000)
SCREENSHOT_TIMEOUT_S = 300  # a software renderer on a loaded machine is slow


def _run_group(cmd: list[str], env: dict[str, str], out: Path, timeout_s: float) -> tuple[int | None, str]:
    """Run cmd in a process group of its own, its output to a file; on timeout kill the whole group.
    Why not subprocess.run(timeout=...): it kills only xvfb-run, then waits for EOF on pipes that the
    viewer and Xvfb (grandchildren) still hold open, i.e. forever. Returns (exit code or None, output)."""
    with open(out, "w+b") as f:
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=f, stderr=subprocess.STDOUT, env=env,
                                start_new_session=True)
        try:
            returncode: int | None = proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            returncode = None
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # Xvfb or a viewer left behind by xvfb-run, too
            except ProcessLookupError:
                pass
            proc.wait()
        f.seek(0)
        return returncode, f.read().decode(errors="replace")


def screenshot(mcap_path: str | os.PathLike, png_path: str | os.PathLike,
               size: tuple[int, int] = SCREENSHOT_SIZE) -> Path:
    """A PNG of the viewer on a log, with the default layout (rerun's --screenshot-to); without a display it
    runs under Xvfb, without a GPU on Mesa's lavapipe (docs/viewing-and-checks.md, "Screenshots", says why)."""
    png = Path(png_path)
    if not png.parent.is_dir():
        raise ViewError(f"{png}: the directory {png.parent} does not exist")
    with tempfile.TemporaryDirectory(prefix="rig-shot-") as d:
        rrd = Path(d) / (Path(mcap_path).stem + ".rrd")
        mcap_to_rrd(mcap_path, rrd)
        tmp = Path(d) / "shot.png"
        w, h = size
        cmd = [rerun_executable(), "--screenshot-to", str(tmp), "--window-size", f"{w}x{h}", str(rrd)]
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            xvfb = shutil.which("xvfb-run")
            if xvfb is None:
                raise ViewError("no display to run the viewer on, and no xvfb-run (Debian package xvfb)")
            cmd = [xvfb, "-a", "-s", f"-screen 0 {w}x{h}x24", *cmd]
        env = dict(os.environ, RERUN_ANALYTICS="0", RUST_LOG=os.environ.get("RUST_LOG", "error"))
        returncode, output = _run_group(cmd, env, Path(d) / "viewer.out", SCREENSHOT_TIMEOUT_S)
        if returncode is None:
            raise ViewError(f"the rerun viewer took more than {SCREENSHOT_TIMEOUT_S} s for the screenshot")
        if returncode != 0 or not tmp.exists():
            why = [ln for ln in output.splitlines() if "rror" in ln or "panicked" in ln]
            raise ViewError("the rerun viewer made no screenshot: "
                            + (why[-1].strip() if why else f"exit {returncode}")[:300])
        shutil.move(tmp, png)
    return png


# ---- CLI -------------------------------------------------------------------------------------------------
