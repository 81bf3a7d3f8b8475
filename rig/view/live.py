"""Watching a run as it goes: `rig run S --live rerun|rerun+http://HOST:PORT/proxy|foxglove[://HOST:PORT]`.

The run's log writer is wrapped by a ``LiveTap`` (rig/run/runner.py ``RunOptions.live``): every call the runner
makes on the log goes to the log first, unchanged (the log's bytes are those of a run without --live), then to
each live sink. Without --live there is no tap: the run pays nothing (bench/live_cost.py measures both).

- ``RerunLive``: the same entities, blueprint and timelines as `rig view` (rig/view/rerun_view.py), sent to a
  spawned viewer or a running one over gRPC. Rows are gathered per entity and sent as columns every
  ``SEND_INTERVAL_S`` of host time (the host clock says when to send, never what).
- ``FoxgloveLive``: the log's channels, the qrobot.* ones (JSON, their JSON schemas) and Foxglove's well-known
  ones (derived by rig/log/foxglove_mirror.py, as the writer derives them), served with foxglove-sdk's WebSocket
  server on 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import time
import uuid
from dataclasses import dataclass, field
from urllib.parse import urlparse

import numpy as np

from rig import log as L
from rig.board import protocol as P
from rig.errors import UsageError
from rig.log import channels as M
from rig.view import rerun_view as V

SEND_INTERVAL_S = 0.25  # rerun: the gathered rows are sent at most this often (and at the end of the run)
FOXGLOVE_DEFAULT_HOST = "127.0.0.1"
FOXGLOVE_DEFAULT_PORT = 8765
FOXGLOVE_SUBPROTOCOL = "foxglove.sdk.v1"  # what a client asks for (the SDK's WebSocket protocol)
# Messages queued per client before the oldest are dropped: a whole small run, so a client that keeps up loses nothing
FOXGLOVE_BACKLOG = 1 << 18
LIVE_KINDS = "rerun, rerun+http://HOST:PORT/proxy (a running viewer), foxglove or foxglove://HOST:PORT"


class LiveError(UsageError):
    """A --live target that cannot be used (one line, exit code 2)."""


# ---- the tap: the log's calls, to the log and then to the sinks -----------------------------------------

class LiveTap:
    """The LogWriter interface over a log writer: each call goes to the log as it is, then to every sink
    (``message(topic, t_ns, data)``, ``metadata(name, data)``, ``run_ended()``)."""

    def __init__(self, log, sinks):
        self._log = log
        self._sinks = tuple(sinks)

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        self._log.message(topic, t_ns, data)
        for s in self._sinks:
            s.message(topic, t_ns, data)

    def log(self, t_ns: int, level: int, message: str) -> None:  # LogWriter.log's message, through message()
        self.message(M.RIG_LOG.topic, t_ns, L.log_record(t_ns, level, message))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._log.metadata(name, data)
        for s in self._sinks:
            s.metadata(name, data)

    def attachment(self, *args, **kwargs) -> None:
        self._log.attachment(*args, **kwargs)

    def flush(self) -> None:
        self._log.flush()

    def flush_if_pending(self, *args) -> None:
        self._log.flush_if_pending(*args)

    def close(self) -> None:
        try:
            self._log.close()
        finally:
            for s in self._sinks:
                s.run_ended()

    def __getattr__(self, name):  # validate, message_count, write_error, closed: the log's
        return getattr(self._log, name)


# ---- rerun ----------------------------------------------------------------------------------------------

@dataclass
class _Rows:
    """One entity's rows not sent yet: their places on the timelines and what each row carries."""
    timelines: tuple[str, ...]
    build: object  # rows -> rerun component columns
    steps: list[int] = field(default_factory=list)
    episodes: list[int] = field(default_factory=list)
    times: list[int] = field(default_factory=list)
    rows: list = field(default_factory=list)


def _scalars(rows):
    import rerun as rr
    return rr.Scalars.columns(scalars=np.asarray(rows, dtype=np.float64))


def _robot(rows):
    import rerun as rr
    n = len(rows)
    return rr.Points2D.columns(positions=np.array([p for p, _ in rows], np.float32),
                               colors=np.array([c for _, c in rows], np.uint8),
                               radii=np.full(n, V.ROBOT_RADIUS, np.float32),
                               draw_order=np.full(n, V.DRAW_ROBOT, np.float32))


def _heading(rows):
    import rerun as rr
    return rr.Arrows2D.columns(origins=np.array([p for p, _ in rows], np.float32),
                               vectors=np.array([v for _, v in rows], np.float32))


def _moving(rows):
    import rerun as rr
    centres = np.array([c for r in rows for c in r], dtype=np.float32).reshape(-1, 2)
    return rr.Boxes2D.columns(centers=centres, half_sizes=np.full((len(centres), 2), 0.45, np.float32),
                              colors=np.tile(np.array(V.COLOR_MOVING, np.uint8), (len(centres), 1))
                              ).partition([len(r) for r in rows])


def _strips(color, radius):
    def build(rows):
        import rerun as rr
        return rr.LineStrips2D.columns(strips=rows, colors=np.tile(np.array(color, np.uint8), (len(rows), 1)),
                                       radii=np.full(len(rows), radius, np.float32))
    return build


def _heat(rows):
    import rerun as rr
    return rr.Image.columns(buffer=np.stack(rows))


def _policy(origins):
    def build(rows):
        import rerun as rr
        n = len(origins)
        return rr.Arrows2D.columns(origins=np.tile(origins, (len(rows), 1)),
                                   vectors=np.concatenate(rows).reshape(-1, 2),
                                   colors=np.tile(np.array(V.COLOR_POLICY, np.uint8), (len(rows) * n, 1))
                                   ).partition([n] * len(rows))
    return build


def _text_log(rows):
    import rerun as rr
    return rr.TextLog.columns(text=[t for t, _ in rows], level=[lv for _, lv in rows])


def _documents(rows):
    import rerun as rr
    return rr.TextDocument.columns(text=rows, media_type=["text/markdown"] * len(rows))


class RerunConversion:
    """rig view's conversion, one message at a time, into a rerun recording stream.

    The step timeline needs the SENSOR frames: a message is on the step of the last SENSOR frame sent at or
    before its time, so the messages of one time stamp are held until a later time arrives and then placed,
    the SENSOR frames among them counted first. The Q heat map's colours span the tables seen so far (`rig
    view` spans the whole log's: the live colours of early tables can differ, the values are the same)."""

    def __init__(self, rec, send_interval_s: float = SEND_INTERVAL_S, clock=time.monotonic):
        self.rec = rec
        self._clock = clock
        self._interval = send_interval_s
        self._next_send = 0.0
        self._pending: list[tuple[str, int, dict]] = []
        self._pending_t: int | None = None
        self._rows: dict[str, _Rows] = {}
        self.rows_sent: dict[str, int] = {}
        self.step = -1          # the SENSOR frames so far, minus one
        self.episode = 0        # their last one's episode
        self.t_last = 0
        self.wmap: dict | None = None
        self._learn_path: tuple[int, list, int, int] | None = None  # episode, cells, its last state's time, step
        self._q_range: tuple[float, float] | None = None
        self._last_q: dict | None = None
        self._expectations: list[dict] = []
        self._summary: dict | None = None

    # ---- what goes in ----
    def metadata(self, name: str, data: dict[str, str]) -> None:
        import rerun as rr
        if name == L.META_SCENARIO:
            self.rec.send_recording_name(f"{data.get('name', '?')} ({data.get('method', '?')})")
            if data.get("text"):
                self._static("/run/scenario", rr.TextDocument(f"```yaml\n{data['text']}\n```",
                                                              media_type="text/markdown"))

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        t = t_ns   # the log's time (from its epoch), as rig view reads it
        if self._pending_t is not None and t != self._pending_t:
            self._place()
        self._pending_t = t
        self._pending.append((topic, t, data))

    def end(self) -> None:
        """The run is over: place what is held, the last learning path, the final Q table, the result."""
        import rerun as rr
        self._place()
        self._end_learn_path()
        if self._last_q is not None:
            heat, vec = self._q_images(self._last_q)
            self._static("/q/final/heatmap", rr.Image(heat, color_model="RGB", draw_order=V.DRAW_HEAT))
            self._static("/q/final/policy", rr.Arrows2D(origins=self._free_origins, vectors=vec,
                                                        colors=V.COLOR_POLICY, draw_order=V.DRAW_ARROWS))
        if self._summary is not None or self._expectations:
            self._row("/run/result", V.ALL_TIMELINES, _documents, self.t_last,
                      V.run_result_document(self._summary, self._expectations))
        self.send()

    # ---- placing the held messages ----
    def _place(self) -> None:
        pending, self._pending, self._pending_t = self._pending, [], None
        for topic, _, data in pending:
            if topic == M.SENSORS.topic:
                self.step += 1
                self.episode = data["episode"]
        for topic, t, data in pending:
            self.t_last = max(self.t_last, t)
            handler = self._HANDLERS.get(topic)
            if handler is not None:
                handler(self, t, data)
        if self._clock() >= self._next_send:
            self.send()

    def _rows_of(self, entity: str, timelines, build) -> _Rows:
        rows = self._rows.get(entity)
        if rows is None:
            rows = self._rows[entity] = _Rows(tuple(timelines), build)
        return rows

    def _row(self, entity: str, timelines, build, t: int, row, episode: int | None = None,
             step: int | None = None) -> None:
        r = self._rows_of(entity, timelines, build)
        r.times.append(t)
        r.steps.append(self.step if step is None else step)
        r.episodes.append(self.episode if episode is None else episode)
        r.rows.append(row)

    def _static(self, entity: str, *archetypes) -> None:
        self.rec.log(entity, *archetypes, static=True)
        self.rows_sent[entity] = self.rows_sent.get(entity, 0) + 1

    def send(self) -> None:
        """Send every entity's gathered rows as columns."""
        import rerun as rr
        self._next_send = self._clock() + self._interval
        for entity, r in self._rows.items():
            if not r.rows:
                continue
            index = []
            if V.TIMELINE_STEP in r.timelines:
                index.append(rr.TimeColumn(V.TIMELINE_STEP, sequence=np.asarray(r.steps, np.int64)))
            if V.TIMELINE_EPISODE in r.timelines:
                index.append(rr.TimeColumn(V.TIMELINE_EPISODE, sequence=np.asarray(r.episodes, np.int64)))
            if V.TIMELINE_TIME in r.timelines:
                index.append(rr.TimeColumn(V.TIMELINE_TIME, duration=np.asarray(r.times, "timedelta64[ns]")))
            self.rec.send_columns(entity, indexes=index, columns=r.build(r.rows))
            self.rows_sent[entity] = self.rows_sent.get(entity, 0) + len(r.rows)
            r.steps, r.episodes, r.times, r.rows = [], [], [], []

    # ---- one channel each ----
    def _map(self, t: int, d: dict) -> None:
        import rerun as rr
        self.wmap = d
        V.log_static_world(self._static, d)
        w, h = d["width"], d["height"]
        obstacles = {r * w + c for r, c in d["obstacles"]}
        self._free = [c for c in range(w * h) if c not in obstacles]
        self._free_origins = np.array([V._centre(c, w) for c in self._free], dtype=np.float32).reshape(-1, 2)
        fmt = rr.components.ImageFormat(width=w, height=h, color_model="RGB", channel_datatype="U8")
        self._static("/q/heatmap", rr.Image.from_fields(format=fmt, draw_order=V.DRAW_HEAT))

    def _state(self, t: int, d: dict) -> None:
        ep = d["episode"]
        pos = V._xy(d["row"], d["col"])
        self._row("/world/robot", V.ALL_TIMELINES, _robot, t,
                  (pos, V.COLOR_LEARN if d["phase"] == M.LEARN else V.COLOR_EVAL), ep)
        self._row("/world/robot/heading", V.ALL_TIMELINES, _heading, t,
                  (pos, np.asarray(P.DIRECTIONS[d["heading"]][::-1], np.float32) * V.ARROW_LENGTH), ep)
        self._row("/curves/step/energy", V.STEP_AND_TIME, _scalars, t, d["energy"], ep)
        if self.wmap is not None and self.wmap["moving"]:
            self._row("/world/moving_obstacles", V.ALL_TIMELINES, _moving, t,
                      [V._xy(r, c) for r, c in d["moving_obstacles"]], ep)
        if d["phase"] == M.LEARN and self.wmap is not None:
            if self._learn_path is not None and self._learn_path[0] != ep:
                self._end_learn_path()
            if self._learn_path is None:
                self._learn_path = (ep, [], t, self.step)
            cells = self._learn_path[1]
            cells.append(V._centre(d["cell"], self.wmap["width"]))
            self._learn_path = (ep, cells, t, self.step)

    def _end_learn_path(self) -> None:
        if self._learn_path is None:
            return
        ep, cells, t, step = self._learn_path
        self._learn_path = None
        self._row("/world/path/learn", V.ALL_TIMELINES, _strips(V.COLOR_LEARN, V.PATH_RADIUS), t, cells, ep, step)

    def _action(self, t: int, d: dict) -> None:
        self._row("/curves/step/step_cycles", V.STEP_AND_TIME, _scalars, t, d["step_cycles"])

    def _episode(self, t: int, d: dict) -> None:
        for f, entity in (("reward_sum", "reward"), ("steps", "steps"), ("collisions", "collisions"),
                          ("battery_cycle", "battery_cycle")):
            self._row(f"/curves/episode/{entity}", V.EPISODE_ONLY, _scalars, t, d[f], d["episode"])

    def _q_images(self, d: dict) -> tuple[np.ndarray, np.ndarray]:
        w, h = self.wmap["width"], self.wmap["height"]
        best = (np.asarray(d["q"], np.float64).reshape(h, w, P.N_ACTIONS) / V.Q_ONE).max(axis=2)
        lo, hi = self._q_range
        heat = V._viridis(best, lo, hi)
        for r, c in self.wmap["obstacles"]:
            heat[r, c] = V.COLOR_OBSTACLE[:3]
        vec = np.array([P.DIRECTIONS[d["greedy"][c]][::-1] for c in self._free], np.float32).reshape(-1, 2)
        return heat, vec * V.ARROW_LENGTH

    def _q(self, t: int, d: dict) -> None:
        import rerun as rr
        if self.wmap is None:
            return
        w, h = self.wmap["width"], self.wmap["height"]
        table_best = (np.asarray(d["q"], np.float64).reshape(h, w, P.N_ACTIONS) / V.Q_ONE).max(axis=2)
        lo, hi = float(table_best.min()), float(table_best.max())
        if self._q_range is not None:
            lo, hi = min(lo, self._q_range[0]), max(hi, self._q_range[1])
        if self._q_range != (lo, hi):
            self._q_range = (lo, hi)
            self._static("/q/range", rr.TextDocument(f"heat map: max Q over actions, {lo:.3f} (dark) .. "
                                                     f"{hi:.3f} (yellow)"))
        heat, vec = self._q_images(d)
        ep = d["episode"]
        self._row("/q/heatmap", V.ALL_TIMELINES, _heat, t, heat.reshape(-1), ep)
        self._row("/q/policy", V.ALL_TIMELINES, _policy(self._free_origins), t, vec, ep)
        self._row("/curves/episode/max_q", V.EPISODE_ONLY, _scalars, t, float(table_best.max()), ep)
        self._last_q = d

    def _evaluation(self, t: int, d: dict) -> None:
        ep = d["after_episode"]
        for f, entity in (("path_length", "path_length"), ("shortest_path_length", "shortest"),
                          ("collisions", "collisions")):
            self._row(f"/curves/evaluation/{entity}", V.EPISODE_ONLY, _scalars, t,
                      d[f] if d[f] is not None else np.nan, ep)
        if self.wmap is not None:
            self._row("/world/path/evaluation", V.ALL_TIMELINES, _strips(V.COLOR_EVAL, V.PATH_RADIUS * 1.5), t,
                      [V._centre(c, self.wmap["width"]) for c in d["path"]], ep)

    def _rig_log(self, t: int, d: dict) -> None:
        self._row("/log/rig", V.ALL_TIMELINES, _text_log, t, (d["message"], V.LEVEL_NAMES.get(d["level"], "INFO")))

    def _power(self, t: int, d: dict) -> None:
        self._row("/log/power", V.ALL_TIMELINES, _text_log, t, (V.power_text(d), "INFO"))

    def _serial(entity: str):  # noqa: N805 - a handler factory, used in the class body
        def handler(self, t: int, d: dict) -> None:
            self._row(entity, V.ALL_TIMELINES, _text_log, t, (d["hex"], "TRACE"))
        return handler

    def _stats(self, t: int, d: dict) -> None:
        self._row(M.EEPROM_STATS.topic, V.ALL_TIMELINES, _documents, t, V.eeprom_stats_document(d))

    def _expectation(self, t: int, d: dict) -> None:
        self._expectations.append(d)

    def _run_summary(self, t: int, d: dict) -> None:
        self._summary = d

    _HANDLERS = {
        M.WORLD_MAP.topic: _map, M.WORLD_STATE.topic: _state, M.ACTION.topic: _action,
        M.EPISODE_SUMMARY.topic: _episode, M.Q_TABLE.topic: _q, M.EVALUATION.topic: _evaluation,
        M.RIG_LOG.topic: _rig_log, M.POWER.topic: _power, M.SERIAL_TX.topic: _serial("/log/serial/tx"),
        M.SERIAL_RX.topic: _serial("/log/serial/rx"), M.EEPROM_STATS.topic: _stats,
        M.EXPECTATION.topic: _expectation, M.RUN_SUMMARY.topic: _run_summary,
    }


class RerunLive:
    """A live sink: each run of `rig run` (each method) is a recording sent to the viewer as it goes.
    ``url`` None: spawn a viewer (or use the one already listening on rerun's default port)."""

    def __init__(self, url: str | None = None, send_interval_s: float = SEND_INTERVAL_S):
        import rerun  # noqa: F401 - a missing rerun-sdk fails here, before the run
        self.url = url
        self.send_interval_s = send_interval_s
        self.where = f"rerun viewer at {url}" if url else "rerun viewer (spawned)"
        self._conv: RerunConversion | None = None
        self.conversions: list[RerunConversion] = []

    def _open(self) -> RerunConversion:
        import rerun as rr
        rec = rr.RecordingStream(V.APPLICATION_ID, recording_id=str(uuid.uuid4()), send_properties=False)
        try:
            if self.url is None:
                rec.spawn(default_blueprint=V.blueprint())
            else:
                rec.connect_grpc(self.url, default_blueprint=V.blueprint())
        except Exception as e:   # rerun raises its own errors for a viewer that cannot start or a bad URL
            raise LiveError(f"--live: cannot reach the rerun viewer: {e}") from None
        conv = RerunConversion(rec, self.send_interval_s)
        self.conversions.append(conv)
        return conv

    def metadata(self, name: str, data: dict[str, str]) -> None:
        if name == L.META_SCENARIO:   # the first thing a run writes: its recording starts
            self._conv = self._open()
        if self._conv is not None:
            self._conv.metadata(name, data)

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        if self._conv is None:
            self._conv = self._open()
        self._conv.message(topic, t_ns, data)

    def run_ended(self) -> None:
        conv, self._conv = self._conv, None
        if conv is not None:
            conv.end()
            conv.rec.flush()
            conv.rec.disconnect()

    def close(self) -> None:
        self.run_ended()


# ---- Foxglove -------------------------------------------------------------------------------------------

class FoxgloveLive:
    """A live sink: the log's channels served over Foxglove's WebSocket protocol (foxglove-sdk's server)."""

    def __init__(self, host: str = FOXGLOVE_DEFAULT_HOST, port: int = FOXGLOVE_DEFAULT_PORT,
                 backlog: int = FOXGLOVE_BACKLOG):
        import foxglove

        from rig.log import foxglove_mirror as FX
        from rig.log.format import CHANNELS, MESSAGE_ENCODING, SCHEMA_ENCODING, schema, schema_text
        self._FX = FX
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name="qrobot-rig", host=host, port=port, context=self.context,
                                                message_backlog_size=backlog)
        except Exception as e:   # the SDK's own error for a port in use or a host it cannot bind
            raise LiveError(f"--live foxglove://{host}:{port}: cannot serve: {e}") from None
        self.host, self.port = host, self.server.port
        self.channels: dict[str, foxglove.Channel] = {}
        for topic, name in CHANNELS.items():
            self.channels[topic] = foxglove.Channel(
                topic, message_encoding=MESSAGE_ENCODING,
                schema=foxglove.Schema(name=schema(name)["title"], encoding=SCHEMA_ENCODING,
                                       data=schema_text(name).encode()), context=self.context)
        for topic, fx in FX.schemas().items():
            self.channels[topic] = foxglove.Channel(
                topic, message_encoding=FX.MESSAGE_ENCODING,
                schema=foxglove.Schema(name=fx.name, encoding=fx.encoding, data=bytes(fx.data)), context=self.context)
        self._mirror = FX.FoxgloveMirror(L.TIME_EPOCH_NS)
        self.sent = 0

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    @property
    def where(self) -> str:
        return f"Foxglove WebSocket server on {self.url} (in Foxglove: Open connection, Foxglove WebSocket)"

    def metadata(self, name: str, data: dict[str, str]) -> None:
        if name == L.META_SCENARIO:   # a new run: its own derivation state (paths, the world)
            self._mirror = self._FX.FoxgloveMirror(L.TIME_EPOCH_NS)

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        t = L.TIME_EPOCH_NS + t_ns
        self.channels[topic].log(L.encode_json(data), log_time=t)
        self.sent += 1
        if topic in self._mirror.topics:
            for fx_topic, payload in self._mirror.derive(topic, t_ns, data):
                self.channels[fx_topic].log(payload, log_time=t)
                self.sent += 1

    def run_ended(self) -> None:
        pass

    def close(self) -> None:
        self.server.stop()


# ---- --live TARGET ---------------------------------------------------------------------------------------

RERUN_SCHEMES = ("rerun+grpc://", "rerun+http://", "rerun+https://", "rerun://")
REACH_TIMEOUT_S = 3.0


def _reachable_rerun(target: str) -> str:
    """A rerun URL the installed rerun-sdk takes (its gRPC runs over HTTP/2: it names the scheme rerun+http, and
    refuses rerun+grpc), once a TCP connection to it opens: rerun's own client would only log its failures."""
    import socket
    url = "rerun+http://" + target[len("rerun+grpc://"):] if target.startswith("rerun+grpc://") else target
    u = urlparse(url)
    try:
        port = u.port or (443 if u.scheme == "rerun+https" else 9876)
    except ValueError:
        raise LiveError(f"--live {target}: the port is not a number 0..65535") from None
    if not u.hostname:
        raise LiveError(f"--live {target}: expected rerun+http://HOST:PORT/proxy")
    try:
        with socket.create_connection((u.hostname, port), timeout=REACH_TIMEOUT_S):
            pass
    except OSError as e:
        raise LiveError(f"--live {target}: no rerun viewer or server there ({e.strerror or e})") from None
    return url


def open_live(target: str):
    """The sink a --live value names (LiveError, one line, for one that cannot be used)."""
    if target == "rerun":
        return RerunLive()
    if target.startswith(RERUN_SCHEMES):
        return RerunLive(_reachable_rerun(target))
    if target == "foxglove":
        return FoxgloveLive()
    if target.startswith("foxglove://"):
        u = urlparse(target)
        try:
            port = u.port
        except ValueError:
            raise LiveError(f"--live {target}: the port is not a number 0..65535") from None
        if u.path not in ("", "/"):
            raise LiveError(f"--live {target}: expected foxglove://HOST:PORT")
        return FoxgloveLive(u.hostname or FOXGLOVE_DEFAULT_HOST, FOXGLOVE_DEFAULT_PORT if port is None else port)
    raise LiveError(f"--live {target}: not one of {LIVE_KINDS}")
