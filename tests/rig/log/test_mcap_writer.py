"""The rig's own MCAP writer (rig/log/mcap_writer.py) against independent readers: the mcap library's stream
reader (every record, CRCs) and indexed reader (summary, chunk and message indexes), and @mcap/core in
Node (tests/js/mcap_digest.mjs; skipped when node or its node_modules are missing: `npm ci --prefix
tests/js`, done by .ci/run)."""

from __future__ import annotations

import io
import json
import random
import shutil
import signal
import struct
import subprocess
import zlib
from pathlib import Path

import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Attachment, Chunk, DataEnd, Footer, Header, Message, MessageIndex, Metadata
from mcap.stream_reader import StreamReader

from rig import log as L
from rig.log import foxglove_mirror as FX
from rig.log.mcap_writer import MAGIC, McapWriter

JS = Path(__file__).resolve().parents[2] / "js"
GOLDEN = Path(__file__).resolve().parents[3] / "logs" / "golden" / "moving-obstacle.mcap"
needs_mcap_core = pytest.mark.skipif(shutil.which("node") is None or not (JS / "node_modules" / "@mcap" / "core").is_dir(),
                                     reason="node or @mcap/core missing (npm ci --prefix tests/js)")


def _content(seed: int = 3):
    """Messages (channel index, log_time, data) with channels interleaved and time going back now and
    then, metadata and attachments between them."""
    rng = random.Random(seed)
    t = 10
    items = []
    for i in range(600):
        t += rng.choice((0, 1, 7, 1000))
        if rng.random() < 0.05:
            t -= 3  # not monotonic: the chunk's start is its smallest time, not its first
        items.append(("msg", rng.randrange(3), t, bytes(rng.randrange(256) for _ in range(rng.randrange(0, 90)))))
        if i in (100, 450):
            items.append(("meta", f"meta-{i}", {"k": str(i), "ü": "value"}))
        if i == 300:
            items.append(("att", "blob.bin", bytes(range(256)) * 3, t))
    return items


def _write(stream, items, chunk_size=2048):
    w = McapWriter(stream, profile="test-profile", library="test-library", chunk_size=chunk_size)
    s1 = w.add_schema("a.Schema", "jsonschema", b'{"type": "object"}')
    s2 = w.add_schema("b.Schema", "jsonschema", b"{}")
    ids = [w.add_channel("/a", "json", s1), w.add_channel("/b", "json", s2), w.add_channel("/c", "json", s1)]
    seq = [0, 0, 0]
    for item in items:
        if item[0] == "msg":
            _, ch, t, data = item
            seq[ch] += 1
            w.add_message(ids[ch], t, data, t + 1, seq[ch])
        elif item[0] == "meta":
            w.add_metadata(item[1], item[2])
        else:
            w.add_attachment(item[1], "application/octet-stream", item[2], log_time=item[3], create_time=item[3] - 1)
    w.finish()
    return stream.getvalue() if isinstance(stream, io.BytesIO) else None


def test_stream_reader_sees_every_record_with_valid_crcs():
    items = _content()
    raw = _write(io.BytesIO(), items)
    assert raw.startswith(MAGIC) and raw.endswith(MAGIC)
    records = list(StreamReader(io.BytesIO(raw), validate_crcs=True).records)
    assert isinstance(records[0], Header) and records[0].profile == "test-profile"
    assert isinstance(records[-1], Footer)
    msgs = [(r.channel_id, r.log_time, r.publish_time, r.sequence, r.data) for r in records if isinstance(r, Message)]
    want, seq = [], [0, 0, 0]
    for it in items:
        if it[0] == "msg":
            seq[it[1]] += 1
            want.append((it[1] + 1, it[2], it[2] + 1, seq[it[1]], it[3]))
    assert msgs == want  # file order = the order written
    assert [r.name for r in records if isinstance(r, Metadata)] == ["meta-100", "meta-450"]
    (att,) = [r for r in records if isinstance(r, Attachment)]
    assert att.data == bytes(range(256)) * 3 and att.create_time == att.log_time - 1
    # the data section CRC covers every byte before the DataEnd record
    (data_end,) = [r for r in records if isinstance(r, DataEnd)]
    offset = raw.rindex(struct.pack("<BQ", 0x0F, 4) + struct.pack("<I", data_end.data_section_crc))
    assert data_end.data_section_crc == zlib.crc32(raw[:offset])
    assert any(isinstance(r, MessageIndex) for r in records)


def test_stream_reader_without_chunk_expansion_sees_chunks_of_bounded_size():
    raw = _write(io.BytesIO(), _content(), chunk_size=2048)
    chunks = [r for r in StreamReader(io.BytesIO(raw), skip_magic=False, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) > 5
    for c in chunks:
        assert c.compression == "zstd"
        assert c.uncompressed_size <= 2048 + 9 + 22 + 90  # closed after the record that passed the size
        assert c.message_start_time <= c.message_end_time


@pytest.mark.filterwarnings("ignore:start_time is deprecated", "ignore:end_time is deprecated")  # newer mcap
def test_indexed_reader_uses_summary_and_indexes():
    items = _content()
    raw = _write(io.BytesIO(), items)
    reader = make_reader(io.BytesIO(raw))
    summary = reader.get_summary()
    st = summary.statistics
    msgs = [it for it in items if it[0] == "msg"]
    assert st.message_count == len(msgs)
    assert st.channel_message_counts == {ch + 1: sum(1 for m in msgs if m[1] == ch) for ch in range(3)}
    assert (st.message_start_time, st.message_end_time) == (min(m[2] for m in msgs), max(m[2] for m in msgs))
    assert (st.schema_count, st.channel_count, st.attachment_count, st.metadata_count) == (2, 3, 1, 2)
    assert st.chunk_count == len(summary.chunk_indexes) > 5
    assert [c.topic for c in summary.channels.values()] == ["/a", "/b", "/c"]
    # messages through the chunk and message indexes, in log-time order, and a time window
    got = [(ch.topic, m.log_time, m.data) for _, ch, m in reader.iter_messages(log_time_order=True)]
    assert sorted(got, key=lambda x: x[1]) == got and len(got) == len(msgs)
    assert sorted(got) == sorted((f"/{'abc'[m[1]]}", m[2], m[3]) for m in msgs)
    lo, hi = msgs[200][2], msgs[400][2]
    window = [m.log_time for _, _, m in reader.iter_messages(start_time=lo, end_time=hi)]
    assert window and all(lo <= t < hi for t in window)
    assert len(window) == sum(1 for m in msgs if lo <= m[2] < hi)
    assert [a.name for a in reader.iter_attachments()] == ["blob.bin"]
    assert {m.name: m.metadata for m in reader.iter_metadata()}["meta-450"] == {"k": "450", "ü": "value"}


def _write_batches(stream, items, chunk_size=2048, seed=0):
    """_write's records, the messages added as columns in batches of random sizes (McapWriter.add_messages)."""
    rng = random.Random(seed)
    w = McapWriter(stream, profile="test-profile", library="test-library", chunk_size=chunk_size)
    s1 = w.add_schema("a.Schema", "jsonschema", b'{"type": "object"}')
    s2 = w.add_schema("b.Schema", "jsonschema", b"{}")
    ids = [w.add_channel("/a", "json", s1), w.add_channel("/b", "json", s2), w.add_channel("/c", "json", s1)]
    seq = [0, 0, 0]
    batch: list[tuple] = []

    def add() -> None:
        if batch:
            w.add_messages(*(list(column) for column in zip(*batch, strict=True)))
            batch.clear()

    for item in items:
        if item[0] == "msg":
            _, ch, t, data = item
            seq[ch] += 1
            batch.append((ids[ch], seq[ch], t, t + 1, data))
            if rng.random() < 0.05:
                add()
            continue
        add()
        if item[0] == "meta":
            w.add_metadata(item[1], item[2])
        else:
            w.add_attachment(item[1], "application/octet-stream", item[2], log_time=item[3], create_time=item[3] - 1)
    add()
    w.finish()
    return stream.getvalue()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_batches_make_the_file_of_one_message_at_a_time(seed):
    """A chunk closes right after the record that takes it past chunk_size, wherever batches begin and end:
    adding messages in batches gives the bytes of adding them one by one."""
    items = _content(seed + 10)
    raw = _write_batches(io.BytesIO(), items, seed=seed)
    assert raw == _write(io.BytesIO(), items)
    chunks = [r for r in StreamReader(io.BytesIO(raw), emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(chunks) > 5
    for c in chunks:
        records = zstandard.ZstdDecompressor().decompress(c.data, max_output_size=c.uncompressed_size)
        at, last = 0, 0
        while at < len(records):  # records: opcode u8, length u64, body (mcap spec); all Message records
            opcode, length = struct.unpack_from("<BQ", records, at)
            assert opcode == 0x05
            last, at = 9 + length, at + 9 + length
        # closed by the record that took it past chunk_size (or by a metadata, an attachment, the end)
        assert len(records) - last <= 2048


def test_channels_are_fixed_before_the_first_message():
    w = McapWriter(io.BytesIO(), profile="p", library="l")
    cid = w.add_channel("/a", "json", 0)
    w.add_message(cid, 1, b"{}", 1, 1)
    with pytest.raises(ValueError):
        w.add_channel("/late", "json", 0)


def test_the_same_messages_give_the_same_bytes():
    assert _write(io.BytesIO(), _content(5)) == _write(io.BytesIO(), _content(5))
    assert _write(io.BytesIO(), _content(5)) != _write(io.BytesIO(), _content(6))


def _digest(path: Path) -> dict:
    p = subprocess.run(["node", str(JS / "mcap_digest.mjs"), str(path)], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout)


@needs_mcap_core
def test_mcap_core_reads_a_run_log(tmp_path, synthetic_log):
    """A run log as the rig writes it (synthetic run, every channel, metadata, EEPROM attachments):
    @mcap/core's indexed and stream readers read it with CRCs and see what rig.log.read_log sees."""
    path = synthetic_log("run.mcap")
    d = _digest(path)
    ours = L.read_log(path)
    assert d["header"] == {"profile": L.PROFILE, "library": L.LIBRARY}
    assert [c[1] for c in d["channels"]] == list(L.CHANNELS) + list(FX.CHANNELS)
    assert {s[1] for s in d["schemas"]} == {L.schema(n)["title"] for n in L.CHANNELS.values()} | \
        {c.get_schema().name for c in FX.CHANNELS.values()}
    derived = sum(len(v) for v in ours.derived.values())
    assert derived > 0 and d["statistics"]["messageCount"] == len(ours.messages) + derived == len(d["messages"])
    assert d["statistics"]["chunkCount"] >= 1 and d["dataSectionCrc"] not in (None, 0)
    theirs = sorted((topic, int(t) - L.TIME_EPOCH_NS, seq, json.loads(data)) for topic, t, seq, data in d["messages"]
                    if topic in L.CHANNELS)
    mine = sorted((m.topic, m.log_time, m.sequence, m.data) for m in ours.messages)
    assert theirs == mine
    assert d["metadata"] == ours.metadata
    assert [(a[0], a[1], int(a[2]) - L.TIME_EPOCH_NS, a[3]) for a in d["attachments"]] == \
        [(a.name, a.media_type, a.log_time, len(a.data)) for a in ours.attachments]
    assert d["streamed"]["Footer"] == 1 and d["streamed"]["Message"] == len(d["messages"])


@needs_mcap_core
def test_mcap_core_reads_a_file_with_many_chunks(tmp_path):
    path = tmp_path / "many.mcap"
    with open(path, "wb") as f:
        _write(f, _content(), chunk_size=1024)
    d = _digest(path)
    assert d["statistics"]["chunkCount"] > 10
    assert d["streamed"]["Message"] == len(d["messages"])  # the stream reader expands every chunk
    assert len(d["messages"]) == sum(1 for it in _content() if it[0] == "msg")


def test_a_signal_while_the_mirror_derives_keeps_every_message_given_before_it(tmp_path):
    """A Ctrl-C or SIGTERM (rig/cli/signals.py's Interrupted, a KeyboardInterrupt) raised while a batch's
    Foxglove messages are derived: it reaches the caller unchanged, and the log holds every qrobot message up
    to the one being mirrored, as when each message was written at once (before, the batch's clean-up
    itself failed with an UnboundLocalError and the run exited 1 instead of 129/143)."""
    from rig.cli.signals import Interrupted

    given = L.read_log(GOLDEN).messages[:300]
    whole = tmp_path / "whole.mcap"
    with L.LogWriter(whole) as w:
        for m in given:
            w.message(m.topic, m.log_time, m.data)
    cut = tmp_path / "cut.mcap"
    w = L.LogWriter(cut)
    derive, calls = w._mirror.derive, []

    def interrupted_on_the_40th(topic, t_ns, data):
        calls.append(topic)
        if len(calls) == 40:
            raise Interrupted(signal.SIGTERM)
        return derive(topic, t_ns, data)

    w._mirror.derive = interrupted_on_the_40th
    with pytest.raises(Interrupted):
        for m in given:
            w.message(m.topic, m.log_time, m.data)
        w.flush()
    w.close()
    kept = [(m.topic, m.log_time, m.data) for m in L.read_log(cut).messages]
    mirrored = [i for i, m in enumerate(given) if m.topic in FX.FoxgloveMirror(0).topics]
    assert kept == [(m.topic, m.log_time, m.data) for m in given[:mirrored[39] + 1]]
    assert len(L.read_log(whole).messages) == len(given)
