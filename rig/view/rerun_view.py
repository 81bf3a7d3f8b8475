"""Run logs in the rerun viewer: an MCAP run log (docs/log-format.md) converted into a rerun recording.

rerun does not decode the JSON channels of an MCAP file by itself, so the rig converts them into rerun
archetypes; docs/viewing-and-checks.md ("rerun") has the timelines, the entities and how they are sent.
"""

from __future__ import annotations

import functools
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
from collections.abc import Iterator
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


# Rows of a per-step or text entity are sent in batches of this many (one send_columns each, then a flush to
# the file), so a long log's conversion holds one batch per entity, not the whole log: with rerun, numpy and
# matplotlib loaded (~110 MB), the 16x16 log of bench/log_read_speed.py peaked at 354 MB with 2^17 rows a
# batch, 206 MB with 2^14, 195 MB with 2^12 (and its Q tables spilled to a file). A log with fewer rows sends
# each entity once.
BATCH_ROWS = 1 << 12
Q_BATCH_TABLES = 1024  # Q tables coloured and sent at a time (a 16x16 table: 768 bytes of image, 256 arrows)
# the text logs: channel -> entity (in this order: the rig's messages, the power events, the serial traffic)
TEXT_LOGS = {M.RIG_LOG.topic: "/log/rig", M.POWER.topic: "/log/power", M.SERIAL_TX.topic: "/log/serial/tx",
             M.SERIAL_RX.topic: "/log/serial/rx"}
# heading -> the arrow's (x, y) per unit length (P.DIRECTIONS is (row, col))
_HEADINGS = np.array([d[::-1] for d in P.DIRECTIONS], dtype=np.float32)


class _Batch:
    """The rows of one group of entities not yet sent: columns of plain values, sent when BATCH_ROWS are
    in. The rows at the batch's last log time wait for the next batch: a SENSOR frame logged after them at
    the same time still counts for their step."""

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
        part = {f: c[:n] for f, c in self.cols.items()}
        for c in self.cols.values():
            del c[:n]
        self.send(part)
        if not final:
            self.flushed()


class _Recording:
    """The recording being written: its stream, the timelines of the log's steps (fed as the log is read),
    and the rows sent per entity."""

    def __init__(self, rec):
        self.rec, self.tl = rec, _Timelines()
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

    def batch(self, send, *fields: str) -> _Batch:
        return _Batch(send, self.rec.flush, *fields)


def mcap_to_rrd(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, *, tooltips: bool = True) -> ConversionStats:
    """Convert one run log into a rerun recording (.rrd) with the default blueprint embedded, reading the
    log once as a stream (memory: a batch of rows per entity, BATCH_ROWS, and a few bytes per step for the
    timelines and the learning paths). Raises ViewError (one line) for a file that is not a run log."""
    import rerun as rr
    mcap_path, rrd_path = os.fspath(mcap_path), os.fspath(rrd_path)
    log, messages, wmap = _run_log(mcap_path)
    if not Path(rrd_path).parent.is_dir():
        log.close()
        raise ViewError(f"{rrd_path}: the directory {Path(rrd_path).parent} does not exist")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id_for(mcap_path), send_properties=False)
    tmp = f"{rrd_path}.partial"
    rec.save(tmp, default_blueprint=blueprint(tooltips))
    scenario = log.metadata.get(L.META_SCENARIO, {})
    rec.send_recording_name(f"{scenario.get('name', Path(mcap_path).stem)} ({scenario.get('method', '?')})")
    rec.flush()  # through the micro-batcher like a static log: its own chunk, before the bulk columns
    out = _Recording(rec)
    _grid(out, wmap, scenario)
    collected = _Collected(out, wmap)
    try:
        for m in messages:
            collected.add(m)
    except L.LogError as e:
        collected.qs.close()
        rec.disconnect()
        Path(tmp).unlink(missing_ok=True)
        raise ViewError(str(e)) from None
    collected.finish()
    rec.flush()
    rec.disconnect()
    os.replace(tmp, rrd_path)
    return ConversionStats(rrd_path, sorted(out.rows), out.rows, rec.get_recording_id() or "")


def _run_log(mcap_path: str) -> tuple[L.LogStream, Iterator[L.LogMessage], dict]:
    """The log as a stream, its messages from the first (those up to the world map read already: a rig run
    log has none before it) and the world map; ViewError for a file that is not a run log."""
    try:
        log = L.LogStream(mcap_path).head()
        messages = iter(log)
        early: list[L.LogMessage] = []
        for m in messages:
            early.append(m)
            if m.topic == M.WORLD_MAP.topic:
                return log, itertools.chain(early, messages), m.data
    except L.LogError as e:
        raise ViewError(str(e)) from None
    raise ViewError(f"{mcap_path}: no /world/map message (not a run log, or cut before the run started)")


def _grid(out: _Recording, wmap: dict, scenario: dict) -> None:
    """The grid, its cells, the curves' styles and the scenario text: static."""
    import rerun as rr
    static = out.static
    log_static_world(static, wmap)
    if scenario.get("text"):
        static("/run/scenario", rr.TextDocument(f"```yaml\n{scenario['text']}\n```", media_type="text/markdown"))


class _Collected:
    """What the conversion gathers as it reads the log: the rows of every step in batches, sent as they fill
    (the robot, the moving obstacles, the energy, the step cycles, the text logs); to the end, what is a few
    numbers an episode (the summaries, the learning paths, the Q tables in a file) or rare (the evaluations,
    the EEPROM statistics, the expectations, the run summary)."""

    def __init__(self, out: _Recording, wmap: dict):
        self.out, self.wmap = out, wmap
        self.states = out.batch(self._send_states, "t", "episode", "row", "col", "learn", "heading", "energy",
                                "moving")
        self.actions = out.batch(self._send_actions, "t", "step_cycles")
        self.texts = {topic: out.batch(functools.partial(self._send_text, entity), "t", "text", "level")
                      for topic, entity in TEXT_LOGS.items()}
        self.summaries: dict[str, list] = {k: [] for k in ("t", "episode", "reward_sum", "steps", "collisions",
                                                           "battery_cycle")}
        self.paths: dict[int, array] = {}  # learning episode -> its cells
        self.path_times: dict[int, int] = {}  # learning episode -> the time of its last world state
        self.qs = _QTables(wmap["width"] * wmap["height"])
        self.evaluations: list[tuple[int, dict]] = []
        self.stats: list[tuple[int, dict]] = []
        self.expectations: list[dict] = []
        self.summary: list[dict] = []
        self.t_end = 0
        rig, power, tx, rx = (self.texts[t] for t in TEXT_LOGS)
        self._on = {M.SENSORS.topic: self._sensor, M.WORLD_STATE.topic: self._state, M.ACTION.topic: self._action,
                    M.RIG_LOG.topic: lambda t, d: rig.add(t, d["message"], LEVEL_NAMES.get(d["level"], "INFO")),
                    M.POWER.topic: lambda t, d: power.add(t, power_text(d), "INFO"),
                    M.SERIAL_TX.topic: lambda t, d: tx.add(t, d["hex"], "TRACE"),
                    M.SERIAL_RX.topic: lambda t, d: rx.add(t, d["hex"], "TRACE"),
                    M.EPISODE_SUMMARY.topic: self._summary, M.Q_TABLE.topic: self._q,
                    M.EVALUATION.topic: lambda t, d: self.evaluations.append((t, d)),
                    M.EEPROM_STATS.topic: lambda t, d: self.stats.append((t, d)),
                    M.EXPECTATION.topic: lambda t, d: self.expectations.append(d),
                    M.RUN_SUMMARY.topic: lambda t, d: self.summary.append(d)}

    def add(self, m: L.LogMessage) -> None:
        t = m.log_time
        if t > self.t_end:
            self.t_end = t
        handler = self._on.get(m.topic)
        if handler is not None:
            handler(t, m.data)

    # ---- the messages ----
    def _sensor(self, t: int, d: dict) -> None:
        self.out.tl.sensor(t, d["episode"])

    def _state(self, t: int, d: dict) -> None:
        learning = d["phase"] == M.LEARN
        self.states.add(t, d["episode"], d["row"], d["col"], learning, d["heading"], d["energy"],
                        d["moving_obstacles"] if self.wmap["moving"] else None)
        if learning:
            ep = d["episode"]
            cells = self.paths.get(ep)
            if cells is None:
                cells = self.paths[ep] = array("H")
            cells.append(d["cell"])
            self.path_times[ep] = t

    def _action(self, t: int, d: dict) -> None:
        self.actions.add(t, d["step_cycles"])

    def _summary(self, t: int, d: dict) -> None:
        for k, column in self.summaries.items():
            column.append(t if k == "t" else d[k])

    def _q(self, t: int, d: dict) -> None:
        self.qs.add(t, d["episode"], d["q"], d["greedy"])

    # ---- the batches' sends ----
    def _send_states(self, c: dict[str, list]) -> None:
        import rerun as rr
        out, tl = self.out, self.out.tl
        times, n = c["t"], len(c["t"])
        steps, eps = tl.steps_at(times), c["episode"]
        pos = np.column_stack([np.asarray(c["col"], np.float32) + 0.5, np.asarray(c["row"], np.float32) + 0.5])
        colors = np.where(np.asarray(c["learn"], bool)[:, None], np.array(COLOR_LEARN, np.uint8),
                          np.array(COLOR_EVAL, np.uint8)).astype(np.uint8)
        out.columns("/world/robot", tl.columns(times, steps, eps),
                    rr.Points2D.columns(positions=pos, colors=colors, radii=np.full(n, ROBOT_RADIUS, np.float32),
                                        draw_order=np.full(n, DRAW_ROBOT, np.float32)), n)
        heads = _HEADINGS[np.asarray(c["heading"], np.intp)] * np.float32(ARROW_LENGTH)
        out.columns("/world/robot/heading", tl.columns(times, steps, eps),
                    rr.Arrows2D.columns(origins=pos, vectors=heads), n)
        out.curve("/curves/step/energy", tl.columns(times, steps, eps, STEP_AND_TIME), c["energy"])
        if self.wmap["moving"]:
            lengths = [len(o) for o in c["moving"]]
            centres = [_xy(r, col) for o in c["moving"] for r, col in o]
            out.columns("/world/moving_obstacles", tl.columns(times, steps, eps),
                        rr.Boxes2D.columns(centers=np.array(centres, dtype=np.float32).reshape(-1, 2),
                                           half_sizes=np.full((len(centres), 2), 0.45, np.float32),
                                           colors=np.tile(np.array(COLOR_MOVING, np.uint8), (len(centres), 1)))
                        .partition(lengths), n)

    def _send_actions(self, c: dict[str, list]) -> None:
        self.out.curve("/curves/step/step_cycles", self.out.tl.columns(c["t"], None, None, STEP_AND_TIME),
                       c["step_cycles"])

    def _send_text(self, entity: str, c: dict[str, list]) -> None:
        import rerun as rr
        self.out.columns(entity, self.out.tl.columns(c["t"]), rr.TextLog.columns(text=c["text"], level=c["level"]),
                         len(c["t"]))

    # ---- the end ----
    def finish(self) -> None:
        """The rest of the rows, once the whole log is read (every step's timeline known)."""
        out, width = self.out, self.wmap["width"]
        self.states.flush()
        self.actions.flush()
        _episodes(out, self.summaries)
        _episode_paths(out, self.paths, self.path_times, width)
        _q_tables(out, self.qs, self.wmap)
        _evaluations(out, self.evaluations, width)
        for batch in self.texts.values():
            batch.flush()
        _documents(out, self.stats, self.expectations, self.summary, self.t_end)


class _QTables:
    """The Q tables of a log, a few bytes a cell each (the largest raw Q of the cell, int32, and its greedy
    action, int8) in a temporary file: their colour scale (the smallest and the largest Q of them all) is known
    only at the end, and a soak's 10^5 tables would not fit the conversion's memory."""

    def __init__(self, cells: int):
        self.cells = cells
        self.count = 0
        self.lo = self.hi = 0
        self.times, self.episodes = array("q"), array("q")
        self._file = tempfile.TemporaryFile(prefix="rig-view-q-")

    def add(self, t: int, episode: int, q: list[int], greedy: list[int]) -> None:
        best = np.asarray(q, dtype=np.int64).reshape(self.cells, P.N_ACTIONS).max(axis=1).astype(np.int32)
        lo, hi = int(best.min()), int(best.max())
        self.lo, self.hi = (lo, hi) if not self.count else (min(self.lo, lo), max(self.hi, hi))
        self._file.write(best.tobytes() + np.asarray(greedy, dtype=np.int8).reshape(self.cells).tobytes())
        self.times.append(t)
        self.episodes.append(episode)
        self.count += 1

    def batches(self):
        """(times, episodes, best raw Q (n, cells), greedy (n, cells)) Q_BATCH_TABLES tables at a time."""
        self._file.seek(0)
        row = self.cells * 5
        for i in range(0, self.count, Q_BATCH_TABLES):
            n = min(Q_BATCH_TABLES, self.count - i)
            raw = np.frombuffer(self._file.read(n * row), dtype=np.uint8).reshape(n, row)
            best = raw[:, :self.cells * 4].copy().view(np.int32)
            greedy = raw[:, self.cells * 4:].copy().view(np.int8)
            yield list(self.times[i:i + n]), list(self.episodes[i:i + n]), best, greedy

    def close(self) -> None:
        self._file.close()


def _episodes(out: _Recording, summaries: dict[str, list]) -> None:
    """Per episode: the curves of the episode summaries."""
    if summaries["t"]:
        times, eps = summaries["t"], summaries["episode"]
        for field, entity in (("reward_sum", "reward"), ("steps", "steps"), ("collisions", "collisions"),
                              ("battery_cycle", "battery_cycle")):
            out.curve(f"/curves/episode/{entity}", out.tl.columns(times, None, eps, EPISODE_ONLY), summaries[field])


def _q_tables(out: _Recording, qs: _QTables, wmap: dict) -> None:
    """Per episode: the Q heat map (max Q over actions) and the greedy policy, Q_BATCH_TABLES tables at a
    time; the last table static. Closes qs."""
    import rerun as rr
    try:
        if not qs.count:
            return
        width, height = wmap["width"], wmap["height"]
        obstacles = {r * width + c for r, c in wmap["obstacles"]}
        free = [c for c in range(width * height) if c not in obstacles]
        lo, hi = qs.lo / Q_ONE, qs.hi / Q_ONE
        fmt = rr.components.ImageFormat(width=width, height=height, color_model="RGB", channel_datatype="U8")
        out.static("/q/heatmap", rr.Image.from_fields(format=fmt, draw_order=DRAW_HEAT))
        origins = np.array([_centre(c, width) for c in free], dtype=np.float32).reshape(-1, 2)
        for times, eps, best_raw, greedy in qs.batches():
            n = len(times)
            best = (best_raw.astype(np.float64) / Q_ONE).reshape(n, height, width)
            heat = _viridis(best, lo, hi)
            for r, c in wmap["obstacles"]:
                heat[:, r, c] = COLOR_OBSTACLE[:3]
            out.columns("/q/heatmap", out.tl.columns(times, None, eps), rr.Image.columns(buffer=heat.reshape(n, -1)), n)
            vec = _HEADINGS[greedy[:, free].astype(np.intp)].reshape(-1, 2) * ARROW_LENGTH
            out.columns("/q/policy", out.tl.columns(times, None, eps),
                        rr.Arrows2D.columns(origins=np.tile(origins, (n, 1)), vectors=vec,
                                            colors=np.tile(np.array(COLOR_POLICY, np.uint8), (n * len(free), 1)))
                        .partition([len(free)] * n), n)
            out.curve("/curves/episode/max_q", out.tl.columns(times, None, eps, EPISODE_ONLY),
                      best.reshape(n, -1).max(axis=1))
            out.rec.flush()
        # the last table, static: the Q view shows it whatever the time cursor
        out.static("/q/final/heatmap", rr.Image(heat[-1], color_model="RGB", draw_order=DRAW_HEAT))
        out.static("/q/final/policy", rr.Arrows2D(origins=origins, vectors=vec[-len(free):] if free else np.zeros((0, 2)),
                                                  colors=COLOR_POLICY, draw_order=DRAW_ARROWS))
        out.static("/q/range", rr.TextDocument(f"heat map: max Q over actions, {lo:.3f} (dark) .. {hi:.3f} (yellow)"))
    finally:
        qs.close()


def _evaluations(out: _Recording, evals: list[tuple[int, dict]], width: int) -> None:
    """The greedy evaluations: their curves and paths."""
    import rerun as rr
    if not evals:
        return
    times = [t for t, _ in evals]
    eps = [d["after_episode"] for _, d in evals]
    for field, entity in (("path_length", "path_length"), ("shortest_path_length", "shortest"),
                          ("collisions", "collisions")):
        out.curve(f"/curves/evaluation/{entity}", out.tl.columns(times, None, eps, EPISODE_ONLY),
                  [d[field] if d[field] is not None else np.nan for _, d in evals])
    strips = [[_centre(c, width) for c in d["path"]] for _, d in evals]
    out.columns("/world/path/evaluation", out.tl.columns(times, None, eps),
                rr.LineStrips2D.columns(strips=strips, colors=np.tile(np.array(COLOR_EVAL, np.uint8), (len(evals), 1)),
                                        radii=np.full(len(evals), PATH_RADIUS * 1.5, np.float32)), len(evals))


def _documents(out: _Recording, stats: list[tuple[int, dict]], expectations: list[dict], summary: list[dict],
               t_end: int) -> None:
    """Documents: the EEPROM statistics at each check, the expectations and the run summary (at the log's
    last time)."""
    import rerun as rr
    if stats:
        docs = [eeprom_stats_document(d) for _, d in stats]
        out.columns(M.EEPROM_STATS.topic,  # the entity is named after its channel
                    out.tl.columns([t for t, _ in stats]), rr.TextDocument.columns(
                        text=docs, media_type=["text/markdown"] * len(docs)), len(docs))
    if expectations or summary:
        out.columns("/run/result", out.tl.columns([t_end]), rr.TextDocument.columns(
            text=[run_result_document(summary[-1] if summary else None, expectations)],
            media_type=["text/markdown"]), 1)


def _episode_paths(out: _Recording, paths: dict[int, array], path_times: dict[int, int], width: int) -> None:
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
        out.columns("/world/path/learn", out.tl.columns([path_times[e] for e in part], None, part),
                    rr.LineStrips2D.columns(strips=strips,
                                            colors=np.tile(np.array(COLOR_LEARN, np.uint8), (len(part), 1)),
                                            radii=np.full(len(part), PATH_RADIUS, np.float32)), len(part))
        i = j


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
