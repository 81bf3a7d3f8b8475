"""Run logs in the rerun viewer: an MCAP run log (docs/log-format.md) converted into a rerun recording.

rerun does not decode the JSON channels of an MCAP file by itself, so the rig converts them into rerun
archetypes; docs/viewing-and-checks.md ("rerun") has the timelines, the entities and how they are sent.
"""

from __future__ import annotations

import bisect
import hashlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import uuid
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
    digest = hashlib.sha256(Path(mcap_path).read_bytes()).hexdigest()
    return str(uuid.uuid5(RECORDING_ID_NAMESPACE, digest))


class _Timelines:
    """Maps a log time to the step and episode timelines: a message belongs to the last SENSOR frame sent at
    or before it (step -1 = before the first frame) and to that frame's episode."""

    def __init__(self, sensors: list[L.LogMessage]):
        self.times = [m.log_time for m in sensors]
        self.episodes = [m.data["episode"] for m in sensors]

    def step_at(self, t_ns: int) -> int:
        return bisect.bisect_right(self.times, t_ns) - 1

    def episode_at(self, t_ns: int) -> int:
        i = self.step_at(t_ns)
        return self.episodes[i] if i >= 0 else 0

    def columns(self, times: list[int], steps: list[int] | None = None, episodes: list[int] | None = None,
                timelines: tuple[str, ...] = ALL_TIMELINES):
        """Time columns of these rows on the given timelines (a curve is on the one it is a function of)."""
        import rerun as rr
        out = []
        if TIMELINE_STEP in timelines:
            steps = [self.step_at(t) for t in times] if steps is None else steps
            out.append(rr.TimeColumn(TIMELINE_STEP, sequence=np.asarray(steps, dtype=np.int64)))
        if TIMELINE_EPISODE in timelines:
            episodes = [self.episode_at(t) for t in times] if episodes is None else episodes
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


def spatial_tooltips_supported() -> bool:
    """Whether this rerun-sdk's Spatial2DView takes ``tooltips`` (newer releases do; the floor release, 0.41,
    does not, and there the screenshot keeps rerun's hover tooltip)."""
    import inspect

    import rerun.blueprint as rrb
    return "tooltips" in inspect.signature(rrb.Spatial2DView.__init__).parameters


def _spatial_options(tooltips: bool) -> dict:
    return {"tooltips": tooltips} if spatial_tooltips_supported() else {}


def blueprint(tooltips: bool = True):
    """The default layout (docs/viewing-and-checks.md, "How it is sent"); the episode is the active timeline.
    ``tooltips=False``: no hover tooltips in the spatial views (the screenshot: the pointer of a headless
    display rests over the world view and its tooltip would cover the grid)."""
    import rerun.blueprint as rrb

    def plot(name: str, *entities: str):
        return rrb.TimeSeriesView(origin="/curves", contents=list(entities), name=name)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="/", contents=["/world/**"], name="World", **_spatial_options(tooltips)),
                rrb.Tabs(
                    rrb.Spatial2DView(origin="/", contents=["/q/final/**", "/world/grid/**"], **_spatial_options(tooltips),
                                      name="Q values and policy (final table)"),
                    rrb.Spatial2DView(origin="/", contents=["/q/heatmap", "/q/policy", "/world/grid/**"], **_spatial_options(tooltips),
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


def power_text(d: dict) -> str:
    """A /power message as one line of the /log/power text log."""
    return " ".join(f"{k}={v}" for k, v in sorted(d.items()) if v not in (None, ""))


def eeprom_stats_document(d: dict) -> str:
    """An /eeprom/stats message as markdown: the robot's counts against the world's."""
    table = _markdown_table([(k, d["robot"].get(k), d["world"][k]) for k in d["world"]], ("count", "robot", "world"))
    verdict = "match" if d["match"] else "MISMATCH: " + "; ".join(d["mismatches"])
    return (f"### {d['when']} (battery cycle {d['battery_cycle']}): {verdict}\n\n{table}\n\n"
            f"statistics record CRC {'ok' if d['robot'].get('crc_ok') else 'BAD'}")


def run_result_document(summary: dict | None, expectations: list[dict]) -> str:
    """The /run/result document: the run summary and the expectations as markdown tables."""
    parts = []
    if summary:
        parts.append("### Run summary\n\n" + _markdown_table([(k, summary[k]) for k in sorted(summary)],
                                                              ("field", "value")))
    if expectations:
        parts.append("### Expectations\n\n" + _markdown_table(
            [(e["name"], "ok" if e["ok"] else "FAILED", e["detail"]) for e in expectations],
            ("expectation", "result", "detail")))
    return "\n\n".join(parts)


class _Recording:
    """The recording being written: its stream, the timelines of the log's steps, and the rows per entity."""

    def __init__(self, rec, tl: _Timelines):
        self.rec, self.tl = rec, tl
        self.rows: dict[str, int] = {}

    def static(self, entity: str, *archetypes) -> None:
        self.rec.log(entity, *archetypes, static=True)
        self.rec.flush()  # one chunk per static log: the micro-batcher would group them by wall-clock timing
        self.rows[entity] = self.rows.get(entity, 0) + 1

    def columns(self, entity: str, index, cols, n: int) -> None:
        if n == 0:
            return
        self.rec.send_columns(entity, indexes=index, columns=cols)
        self.rows[entity] = self.rows.get(entity, 0) + n

    def curve(self, entity: str, index, values) -> None:
        import rerun as rr
        self.columns(entity, index, rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)), len(values))


def mcap_to_rrd(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, *, tooltips: bool = True) -> ConversionStats:
    """Convert one run log into a rerun recording (.rrd) with the default blueprint embedded.
    Raises ViewError (one line) for a file that is not a run log."""
    import rerun as rr
    mcap_path, rrd_path = os.fspath(mcap_path), os.fspath(rrd_path)
    log, wmap = _run_log(mcap_path)
    if not Path(rrd_path).parent.is_dir():
        raise ViewError(f"{rrd_path}: the directory {Path(rrd_path).parent} does not exist")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id_for(mcap_path), send_properties=False)
    tmp = f"{rrd_path}.partial"
    rec.save(tmp, default_blueprint=blueprint(tooltips))
    scenario = log.metadata.get(L.META_SCENARIO, {})
    rec.send_recording_name(f"{scenario.get('name', Path(mcap_path).stem)} ({scenario.get('method', '?')})")
    rec.flush()  # through the micro-batcher like a static log: its own chunk, before the bulk columns
    out = _Recording(rec, _Timelines(log.topic(M.SENSORS.topic)))
    _grid(out, wmap, scenario)
    states = log.topic(M.WORLD_STATE.topic)
    _steps(out, log, wmap, states)
    _episodes(out, log)
    _episode_paths(rec, out.tl, states, out.columns, wmap["width"])
    _q_tables(out, log, wmap)
    _evaluations(out, log, wmap["width"])
    _text_logs(out, log)
    _documents(out, log)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, rrd_path)
    return ConversionStats(rrd_path, sorted(out.rows), out.rows, rec.get_recording_id() or "")


def _run_log(mcap_path: str) -> tuple[L.LogData, dict]:
    """The log and its world map; ViewError for a file that is not a run log."""
    try:
        log = L.read_log(mcap_path)
    except L.LogError as e:
        raise ViewError(str(e)) from None
    maps = log.data(M.WORLD_MAP.topic)
    if not maps:
        raise ViewError(f"{mcap_path}: no /world/map message (not a run log, or cut before the run started)")
    return log, maps[0]


def _grid(out: _Recording, wmap: dict, scenario: dict) -> None:
    """The grid, its cells, the curves' styles and the scenario text: static."""
    import rerun as rr
    static = out.static
    log_static_world(static, wmap)
    if scenario.get("text"):
        static("/run/scenario", rr.TextDocument(f"```yaml\n{scenario['text']}\n```", media_type="text/markdown"))


def _steps(out: _Recording, log: L.LogData, wmap: dict, states: list[L.LogMessage]) -> None:
    """Per step: the robot, the moving obstacles, the energy and the step cycles."""
    import rerun as rr
    tl, columns = out.tl, out.columns
    if states:
        times = [m.log_time for m in states]
        steps = [tl.step_at(t) for t in times]
        eps = [m.data["episode"] for m in states]
        pos = np.array([_xy(m.data["row"], m.data["col"]) for m in states], dtype=np.float32)
        colors = np.array([COLOR_LEARN if m.data["phase"] == "learn" else COLOR_EVAL for m in states], dtype=np.uint8)
        columns("/world/robot", tl.columns(times, steps, eps),
                rr.Points2D.columns(positions=pos, colors=colors, radii=np.full(len(states), ROBOT_RADIUS, np.float32),
                                    draw_order=np.full(len(states), DRAW_ROBOT, np.float32)), len(states))
        heads = np.array([P.DIRECTIONS[m.data["heading"]][::-1] for m in states], dtype=np.float32) * ARROW_LENGTH
        columns("/world/robot/heading", tl.columns(times, steps, eps),
                rr.Arrows2D.columns(origins=pos, vectors=heads), len(states))
        out.curve("/curves/step/energy", tl.columns(times, steps, eps, STEP_AND_TIME),
                  [m.data["energy"] for m in states])
        if wmap["moving"]:
            lengths = [len(m.data["moving_obstacles"]) for m in states]
            centres = [_xy(r, c) for m in states for r, c in m.data["moving_obstacles"]]
            columns("/world/moving_obstacles", tl.columns(times, steps, eps),
                    rr.Boxes2D.columns(centers=np.array(centres, dtype=np.float32).reshape(-1, 2),
                                       half_sizes=np.full((len(centres), 2), 0.45, np.float32),
                                       colors=np.tile(np.array(COLOR_MOVING, np.uint8), (len(centres), 1)))
                    .partition(lengths), len(states))
    actions = log.topic(M.ACTION.topic)
    if actions:
        times = [m.log_time for m in actions]
        out.curve("/curves/step/step_cycles", tl.columns(times, None, None, STEP_AND_TIME),
                  [m.data["step_cycles"] for m in actions])


def _episodes(out: _Recording, log: L.LogData) -> None:
    """Per episode: the curves of the episode summaries."""
    summaries = log.topic(M.EPISODE_SUMMARY.topic)
    if summaries:
        times = [m.log_time for m in summaries]
        eps = [m.data["episode"] for m in summaries]
        for field, entity in (("reward_sum", "reward"), ("steps", "steps"), ("collisions", "collisions"),
                              ("battery_cycle", "battery_cycle")):
            out.curve(f"/curves/episode/{entity}", out.tl.columns(times, None, eps, EPISODE_ONLY),
                      [m.data[field] for m in summaries])


def _q_tables(out: _Recording, log: L.LogData, wmap: dict) -> None:
    """Per episode: the Q heat map (max Q over actions) and the greedy policy; the last table static."""
    import rerun as rr
    qs = log.topic(M.Q_TABLE.topic)
    if not qs:
        return
    tl, columns, static = out.tl, out.columns, out.static
    width, height = wmap["width"], wmap["height"]
    times = [m.log_time for m in qs]
    eps = [m.data["episode"] for m in qs]
    q = np.array([m.data["q"] for m in qs], dtype=np.float64).reshape(len(qs), height, width, P.N_ACTIONS) / Q_ONE
    best = q.max(axis=3)
    obstacles = {r * width + c for r, c in wmap["obstacles"]}
    free = [c for c in range(width * height) if c not in obstacles]
    lo, hi = float(best.min()), float(best.max())
    heat = _viridis(best, lo, hi)
    for r, c in wmap["obstacles"]:
        heat[:, r, c] = COLOR_OBSTACLE[:3]
    fmt = rr.components.ImageFormat(width=width, height=height, color_model="RGB", channel_datatype="U8")
    static("/q/heatmap", rr.Image.from_fields(format=fmt, draw_order=DRAW_HEAT))
    columns("/q/heatmap", tl.columns(times, None, eps),
            rr.Image.columns(buffer=heat.reshape(len(qs), -1)), len(qs))
    origins = np.array([_centre(c, width) for c in free], dtype=np.float32)
    vec = np.array([[P.DIRECTIONS[m.data["greedy"][c]][::-1] for c in free] for m in qs],
                   dtype=np.float32).reshape(-1, 2) * ARROW_LENGTH
    columns("/q/policy", tl.columns(times, None, eps),
            rr.Arrows2D.columns(origins=np.tile(origins, (len(qs), 1)), vectors=vec,
                                colors=np.tile(np.array(COLOR_POLICY, np.uint8), (len(qs) * len(free), 1)))
            .partition([len(free)] * len(qs)), len(qs))
    out.curve("/curves/episode/max_q", tl.columns(times, None, eps, EPISODE_ONLY),
              best.reshape(len(qs), -1).max(axis=1))
    # the last table, static: the Q view shows it whatever the time cursor
    static("/q/final/heatmap", rr.Image(heat[-1], color_model="RGB", draw_order=DRAW_HEAT))
    static("/q/final/policy", rr.Arrows2D(origins=origins, vectors=vec[-len(free):] if free else np.zeros((0, 2)),
                                          colors=COLOR_POLICY, draw_order=DRAW_ARROWS))
    static("/q/range", rr.TextDocument(f"heat map: max Q over actions, {lo:.3f} (dark) .. {hi:.3f} (yellow)"))


def _evaluations(out: _Recording, log: L.LogData, width: int) -> None:
    """The greedy evaluations: their curves and paths."""
    import rerun as rr
    evals = log.topic(M.EVALUATION.topic)
    if not evals:
        return
    times = [m.log_time for m in evals]
    eps = [m.data["after_episode"] for m in evals]
    for field, entity in (("path_length", "path_length"), ("shortest_path_length", "shortest"),
                          ("collisions", "collisions")):
        out.curve(f"/curves/evaluation/{entity}", out.tl.columns(times, None, eps, EPISODE_ONLY),
                  [m.data[field] if m.data[field] is not None else np.nan for m in evals])
    strips = [[_centre(c, width) for c in m.data["path"]] for m in evals]
    out.columns("/world/path/evaluation", out.tl.columns(times, None, eps),
                rr.LineStrips2D.columns(strips=strips, colors=np.tile(np.array(COLOR_EVAL, np.uint8), (len(evals), 1)),
                                        radii=np.full(len(evals), PATH_RADIUS * 1.5, np.float32)), len(evals))


def _text_logs(out: _Recording, log: L.LogData) -> None:
    """Text logs: the rig's messages, the power events, the serial traffic."""
    import rerun as rr
    columns, tl = out.columns, out.tl
    _text_log(rr, columns, tl, "/log/rig", [
        (m.log_time, LEVEL_NAMES.get(m.data["level"], "INFO"), m.data["message"]) for m in log.topic(M.RIG_LOG.topic)])
    _text_log(rr, columns, tl, "/log/power", [
        (m.log_time, "INFO", power_text(m.data))
        for m in log.topic(M.POWER.topic)])
    for topic, entity in ((M.SERIAL_TX.topic, "/log/serial/tx"), (M.SERIAL_RX.topic, "/log/serial/rx")):
        _text_log(rr, columns, tl, entity, [(m.log_time, "TRACE", m.data["hex"]) for m in log.topic(topic)])


def _documents(out: _Recording, log: L.LogData) -> None:
    """Documents: the EEPROM statistics at each check, the expectations and the run summary."""
    import rerun as rr
    stats = log.topic(M.EEPROM_STATS.topic)
    if stats:
        docs = [eeprom_stats_document(m.data) for m in stats]
        times = [m.log_time for m in stats]
        out.columns(M.EEPROM_STATS.topic,  # the entity is named after its channel
                    out.tl.columns(times), rr.TextDocument.columns(
                        text=docs, media_type=["text/markdown"] * len(docs)), len(docs))
    expectations = log.data(M.EXPECTATION.topic)
    summary = log.data(M.RUN_SUMMARY.topic)
    if expectations or summary:
        t_end = max(m.log_time for m in log.messages)
        out.columns("/run/result", out.tl.columns([t_end]), rr.TextDocument.columns(
            text=[run_result_document(summary[-1] if summary else None, expectations)],
            media_type=["text/markdown"]), 1)


def _episode_paths(rec, tl: _Timelines, states: list[L.LogMessage], columns, width: int) -> None:
    """The robot's path per learning episode (its cells from the world states), stamped at the episode's
    last world state."""
    import rerun as rr
    groups: dict[int, list[L.LogMessage]] = {}
    for m in states:
        if m.data["phase"] == "learn":
            groups.setdefault(m.data["episode"], []).append(m)
    eps = sorted(groups)
    paths = [[_centre(m.data["cell"], width) for m in groups[e]] for e in eps]
    times = [groups[e][-1].log_time for e in eps]
    columns("/world/path/learn", tl.columns(times, None, eps),
            rr.LineStrips2D.columns(strips=paths, colors=np.tile(np.array(COLOR_LEARN, np.uint8), (len(paths), 1)),
                                    radii=np.full(len(paths), PATH_RADIUS, np.float32)), len(paths))


def _text_log(rr, columns, tl: _Timelines, entity: str, rows: list[tuple[int, str, str]]) -> None:
    if not rows:
        return
    columns(entity, tl.columns([t for t, _, _ in rows]),
            rr.TextLog.columns(text=[m for _, _, m in rows], level=[lv for _, lv, _ in rows]), len(rows))


def log_static_world(static, wmap: dict) -> None:
    """The static entities of a world map (walls, grid lines, obstacles, start, goal, shortest path, filled
    cells) and the curves' series styles, through ``static(entity, *archetypes)``: `rig view`'s conversion
    and the live view (rig/view/live.py) draw the same."""
    import rerun as rr
    width, height = wmap["width"], wmap["height"]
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
        mcap_to_rrd(mcap_path, rrd, tooltips=False)   # no hover tooltip over the world in the picture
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
