"""`rig run S --live ...` (rig/view/live.py) with real clients: a WebSocket client speaking Foxglove's protocol
(subprotocol foxglove.sdk.v1) receives every channel's messages during a run; a rerun gRPC server (the `rerun`
binary of rerun-sdk, `--save`) receives the same entities, rows and timelines as `rig view` makes of the log;
the log is byte-identical to the one of a run without --live."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import struct
import subprocess
import threading
import time
from pathlib import Path

import pytest

from rig.log import channels as M
from rig.log import foxglove_mirror as FX
from rig.log import read_log
from rig.log.format import CHANNELS
from rig.run import RunOptions, run_scenario
from rig.view import live as LV
from rig.view import rerun_view as V
from rig.world.scenario import load_scenario
from tests.rig.view.test_view import ENV, RERUN, chunks

websockets = pytest.importorskip("websockets")

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = ROOT / "scenarios" / "moving-obstacle.yaml"   # the quickest shipped scenario
pytestmark = pytest.mark.skipif(not (ROOT / "firmware" / "robot.ihx").exists(), reason="firmware/robot.ihx missing")
OP_MESSAGE_DATA = 0x01  # Foxglove WebSocket protocol: server binary opcode of a message


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FoxgloveClient(threading.Thread):
    """Connects with the SDK's subprotocol, subscribes to every advertised channel, counts what arrives."""

    def __init__(self, url: str, expected_channels: int):
        super().__init__(daemon=True)
        self.url, self.expected = url, expected_channels
        self.topics: dict[int, str] = {}        # channel id -> topic
        self.received: dict[str, list[tuple[int, bytes]]] = {}
        self.subscribed = threading.Event()
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.subprotocol = None

    def run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as e:  # reported by the test
            self.error = e
            self.subscribed.set()

    async def _main(self) -> None:
        async with websockets.connect(self.url, subprotocols=[LV.FOXGLOVE_SUBPROTOCOL], max_size=None) as ws:
            self.subprotocol = ws.subprotocol
            subs: dict[int, str] = {}
            while len(self.topics) < self.expected:
                msg = json.loads(await asyncio.wait_for(ws.recv(), 10))
                if msg.get("op") == "advertise":
                    self.topics.update({c["id"]: c["topic"] for c in msg["channels"]})
            for i, (_, topic) in enumerate(sorted(self.topics.items()), start=1):
                subs[i] = topic
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": cid} for i, (cid, _) in enumerate(sorted(self.topics.items()), start=1)]}))
            self.subscribed.set()
            while not self.stop.is_set():
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                if isinstance(frame, bytes) and frame[0] == OP_MESSAGE_DATA:
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    self.received.setdefault(subs[sub], []).append((log_time, frame[13:]))

    def count(self) -> int:
        return sum(len(v) for v in self.received.values())


@pytest.fixture(scope="module")
def plain_log(tmp_path_factory) -> Path:
    """The run without --live: the bytes a live run's log must have."""
    out = tmp_path_factory.mktemp("plain") / "run.mcap"
    sc = load_scenario(SCENARIO)
    res = run_scenario(sc, sc.learning.methods[0], RunOptions(out=out))
    return res.log_path


def test_foxglove_client_receives_every_channel_during_the_run_and_the_log_is_unchanged(tmp_path, plain_log):
    sink = LV.FoxgloveLive(port=0)
    assert sink.host == "127.0.0.1"
    client = FoxgloveClient(sink.url, len(CHANNELS) + len(FX.CHANNELS))
    try:
        client.start()
        assert client.subscribed.wait(20) and client.error is None, client.error
        time.sleep(0.5)   # the server takes the subscriptions in
        sc = load_scenario(SCENARIO)
        res = run_scenario(sc, sc.learning.methods[0], RunOptions(out=tmp_path / "run.mcap", live=(sink,)))
        during = client.count()
        deadline = time.monotonic() + 30
        while client.count() < sink.sent and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        client.stop.set()
        client.join(5)
        sink.close()
    assert client.error is None, client.error
    assert client.subprotocol == LV.FOXGLOVE_SUBPROTOCOL
    assert during > 0   # messages arrived while the run went, not only after it
    assert res.log_path.read_bytes() == plain_log.read_bytes()
    log = read_log(res.log_path)
    for topic in CHANNELS:
        in_log = log.topic(topic)
        got = client.received.get(topic, [])
        assert len(got) == len(in_log), topic
        for (t, payload), m in zip(got, in_log, strict=True):
            assert json.loads(payload) == m.data
            assert t == log.epoch_ns + m.log_time
    for topic in FX.CHANNELS:
        in_log = log.derived.get(topic, [])
        assert in_log, f"{topic}: no message in the log"
        assert [p for _, p in client.received.get(topic, [])] == [bytes(p) for _, p in in_log], topic


def test_rerun_server_receives_what_rig_view_makes_of_the_log(tmp_path, plain_log):
    port = free_port()
    saved = tmp_path / "live.rrd"
    server = subprocess.Popen([RERUN, "--save", str(saved), "--port", str(port)], env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            assert server.poll() is None and time.monotonic() < deadline, "the rerun server did not start"
            time.sleep(0.2)
        sink = LV.open_live(f"rerun+grpc://127.0.0.1:{port}/proxy")   # the spelling
        sc = load_scenario(SCENARIO)
        res = run_scenario(sc, sc.learning.methods[0], RunOptions(out=tmp_path / "run.mcap", live=(sink,)))
        sink.close()
        assert res.log_path.read_bytes() == plain_log.read_bytes()
        conv = sink.conversions[0]
        assert conv.rows_sent["/world/robot"] == len(read_log(res.log_path).topic(M.WORLD_STATE.topic))
        time.sleep(1.0)
    finally:
        os.killpg(server.pid, signal.SIGTERM)   # the wrapper and the server (it writes as it receives)
        try:
            server.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(server.pid, signal.SIGKILL)
            server.wait()
    assert saved.exists()
    expected = chunks(V.mcap_to_rrd(res.log_path, tmp_path / "view.rrd").rrd_path)
    found = chunks(saved)
    data = {e: c for e, c in found.items() if c["store"] == "recording"}
    want = {e: c for e, c in expected.items() if c["store"] == "recording"}
    assert len(want) > 20 and set(data) == set(want)
    for entity, c in want.items():
        assert data[entity]["timelines"] == c["timelines"], entity
        assert data[entity]["rows"] >= c["rows"] if entity.startswith("/q/range") else data[entity]["rows"] == c["rows"], entity


def test_bad_live_targets_are_one_line_errors():
    for bad in ("rerunn", "foxglove://127.0.0.1:notaport", "http://x", f"rerun+http://127.0.0.1:{free_port()}/proxy"):
        with pytest.raises(LV.LiveError, match=r"--live"):
            LV.open_live(bad)


@pytest.mark.parametrize("argv, problem", [
    (["--live", "rerunn"], "--live rerunn: not one of"),
    (["--live", "foxglove", "--no-log"], "cannot be used with --no-log"),
])
def test_cli_bad_live_target_is_one_line_exit_2(tmp_path, capsys, argv, problem):
    from rig.cli import main as rig_main
    assert rig_main(["run", str(SCENARIO), "--out", str(tmp_path / "x.mcap"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert problem in err and len(err.splitlines()) == 1
    assert not list(tmp_path.iterdir())   # nothing ran
