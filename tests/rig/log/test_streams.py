"""Logs read as streams (rig/log/reader.py LogStream) and validated by the compiled schema checks
(rig/log/schema_check.py): the same messages as mcap's own reader, the same verdicts as jsonschema, and a
memory that does not grow with the log."""

from __future__ import annotations

import copy
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest
from mcap.stream_reader import StreamReader

from rig import log as L
from rig.log import channels as M
from rig.log.format import SchemaChecker, schema
from rig.log.schema_check import LONG_LIST, compile_schema
from tests.rig.log.test_rig_log import SAMPLES

ROOT = Path(__file__).resolve().parents[3]
GOLDEN = ROOT / "logs" / "golden" / "battery-cycles.mcap"

# Values a field may be given wrongly (and some right ones): every JSON type, the integer/float/boolean
# edges of jsonschema's type rules, the bounds of the schemas
WRONG = [None, True, False, 0, 1, -1, 7, 8, 15, 16, 255, 256, 65535, 65536, -32769, 32767, 1.0, 1.5, -0.0, "",
         "x", "learn", "eval", "goal", "7e", [], [0], [0, 0], [1, 2, 3], ["BUMP"], [True], [1.0], {}, {"a": 1},
         2 ** 70, 12, 12.0, 5, 6]


def _variants(data):
    """The message with each field (and each item of a list field, and each key of an object field) given
    each value of WRONG, plus one field missing and one field added."""
    yield data
    if not isinstance(data, dict):
        return
    for k, v in data.items():
        for w in WRONG:
            yield {**data, k: w}
        if isinstance(v, list) and v:
            for w in WRONG:
                yield {**data, k: [w, *v[1:]]}
                yield {**data, k: [*v[:-1], w]}
        if isinstance(v, dict):
            for sub in _variants(v):
                yield {**data, k: sub}
        d = dict(data)
        del d[k]
        yield d
    yield {**data, "extra": 1}


@pytest.mark.parametrize("topic", list(SAMPLES))
def test_the_compiled_check_passes_only_what_jsonschema_passes(topic):
    s = schema(L.CHANNELS[topic])
    fast = compile_schema(s)
    assert fast is not None, f"{topic}: its schema is not compiled (jsonschema checks every message)"
    validator = jsonschema.validators.validator_for(s)(s)
    passed = refused = 0
    for data in _variants(copy.deepcopy(SAMPLES[topic])):
        valid = validator.is_valid(data)
        try:
            ok = fast(data)
        except Exception:  # noqa: BLE001 - the reader treats it as not known valid
            ok = False
        assert not (ok and not valid), f"{topic}: the compiled check passes an invalid message {data!r}"
        passed += ok
        refused += valid and not ok
    assert passed > 0
    # what the compiled check leaves to jsonschema among the valid ones: only the odd forms (1.0 for 1)
    assert refused <= passed


def test_the_log_level_oneof_is_exact():
    s = schema(L.CHANNELS[M.RIG_LOG.topic])
    fast, validator = compile_schema(s), jsonschema.validators.validator_for(s)(s)
    for level in [0, 1, 2, 3, 4, 5, 6, -1, True, False, 1.0, 2.5, "1", None]:
        data = dict(SAMPLES[M.RIG_LOG.topic], level=level)
        assert fast(data) == validator.is_valid(data), level


def test_a_schema_with_an_unknown_keyword_is_left_to_jsonschema():
    assert compile_schema({"type": "object", "patternProperties": {"^a": {"type": "integer"}}}) is None
    checker = SchemaChecker({"type": "object", "patternProperties": {"^a": {"type": "integer"}}})
    assert checker.error({"ab": 1}) is None and "is not of type 'integer'" in checker.error({"ab": "x"})


def test_validation_names_the_channel_message_and_field(tmp_path):
    p = tmp_path / "bad.mcap"
    with L.LogWriter(p) as w:
        for i in range(3):
            w.message(M.ACTION.topic, i, SAMPLES[M.ACTION.topic])
        w.message(M.ACTION.topic, 3, dict(SAMPLES[M.ACTION.topic], step_cycles=-4))
    with pytest.raises(L.LogError, match=r"bad.mcap: /robot/action message 4: step_cycles: -4 is less than"):
        list(L.LogStream(p, validate=True))
    assert len(list(L.LogStream(p))) == 4  # without validation it reads


def test_the_stream_yields_what_mcaps_stream_reader_reads():
    """Every JSON message of a golden log, in file order, with its time, sequence and bytes, and the same
    metadata and attachments as mcap's own StreamReader (with its CRC checks) finds."""
    from mcap.records import Attachment, Channel, Message, Metadata
    channels, expected, metadata, attachments = {}, [], {}, []
    with open(GOLDEN, "rb") as f:
        for r in StreamReader(f, validate_crcs=True).records:
            if isinstance(r, Channel):
                channels[r.id] = r
            elif isinstance(r, Message) and channels[r.channel_id].message_encoding == L.MESSAGE_ENCODING:
                expected.append((channels[r.channel_id].topic, r.log_time, r.sequence, bytes(r.data)))
            elif isinstance(r, Metadata):
                metadata[r.name] = dict(r.metadata)
            elif isinstance(r, Attachment):
                attachments.append((r.name, bytes(r.data)))
    stream = L.LogStream(GOLDEN, keep_raw=True, validate=True)
    got = [(m.topic, m.log_time + stream.epoch_ns, m.sequence, m.raw) for m in stream]
    assert got == expected
    assert stream.metadata == metadata and [(a.name, a.data) for a in stream.attachments] == attachments
    assert not stream.truncated
    # and read_log (the same loop, kept whole) gives the decoded messages in time order
    log = L.read_log(GOLDEN)
    assert [(m.topic, m.sequence) for m in log.messages] == [(t, s) for t, _, s, _ in expected]
    assert [m.data for m in log.messages] == [json.loads(raw) for *_, raw in expected]


def test_a_log_is_written_in_time_order():
    """The streaming readers take file order for time order (read_log sorts): true of every golden."""
    for p in sorted((ROOT / "logs" / "golden").glob("*.mcap")):
        times = [m.log_time for m in L.LogStream(p, decode=False)]
        assert times == sorted(times), p.name


def test_a_damaged_chunk_ends_the_data(tmp_path):
    raw = bytearray(GOLDEN.read_bytes())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(raw[:len(raw) // 2])
    s = L.LogStream(cut)
    n = sum(1 for _ in s)
    assert s.truncated and 0 < n < len(L.read_log(GOLDEN).messages)
    raw[len(raw) // 3] ^= 0xFF  # inside a chunk: its CRC (or zstd) refuses it
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(raw)
    s = L.LogStream(bad)
    m = sum(1 for _ in s)
    assert s.truncated and m < len(L.read_log(GOLDEN).messages)


READ_CODE = """
import resource, sys
from rig import log as L
n = sum(1 for _ in L.LogStream(sys.argv[1], validate=True))
print(n, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
"""


def test_reading_memory_does_not_grow_with_the_log(tmp_path):
    """A log of ~60,000 messages and one of ~6,000 are read (and validated) in about the same memory."""
    def make(path, n):
        with L.LogWriter(path) as w:
            for i in range(n):
                w.message(M.SENSORS.topic, i, dict(SAMPLES[M.SENSORS.topic], step=i))
                w.message(M.SERIAL_TX.topic, i, {"hex": "7e" * 40, "length": 40})
        return path

    def peak(path):
        out = subprocess.run([sys.executable, "-c", READ_CODE, str(path)], capture_output=True, text=True,
                             check=True, cwd=ROOT).stdout.split()
        return int(out[0]), int(out[1]) * 1024

    small, big = make(tmp_path / "small.mcap", 3_000), make(tmp_path / "big.mcap", 30_000)
    (n_small, rss_small), (n_big, rss_big) = peak(small), peak(big)
    assert (n_small, n_big) == (6_000, 60_000)
    assert big.stat().st_size > 6 * small.stat().st_size
    assert rss_big - rss_small < 4 * 2**20, (rss_small, rss_big)


def test_every_message_of_a_run_passes_the_compiled_check():
    """Validation stays fast only if real messages do not fall through to jsonschema."""
    stream = L.LogStream(GOLDEN).head()
    fast = {t: compile_schema(s) for t, s in stream.schemas.items()}
    refused = [(m.topic, m.sequence) for m in stream if not fast[m.topic](m.data)]
    assert refused == []


def test_long_integer_lists_pass_only_what_jsonschema_passes():
    """A Q table of a 16x16 grid (2048 values, 256 greedy actions) takes the long-list check
    (schema_check._integers): each wrong value at its start, middle or end is refused as jsonschema refuses it."""
    s = schema(L.CHANNELS[M.Q_TABLE.topic])
    fast = compile_schema(s)
    validator = jsonschema.validators.validator_for(s)(s)
    q = [(i * 37) % 65536 - 32768 for i in range(2048)]
    data = {"episode": 3, "phase": "learn", "source": "xram", "width": 16, "height": 16, "frac_bits": 12,
            "q": q, "greedy": [i % 8 for i in range(256)]}
    assert len(q) > LONG_LIST and validator.is_valid(data) and fast(data)
    checked = 0
    for field in ("q", "greedy"):
        for at in (0, len(data[field]) // 2, len(data[field]) - 1):
            for w in [*WRONG, 2 ** 63, -2 ** 63 - 1, 32768, -32768, 8]:
                items = list(data[field])
                items[at] = w
                bad = {**data, field: items}
                try:
                    ok = fast(bad)
                except Exception:  # noqa: BLE001 - the reader treats it as not known valid
                    ok = False
                assert not (ok and not validator.is_valid(bad)), f"{field}[{at}] = {w!r} passed"
                checked += 1
    assert checked > 200
