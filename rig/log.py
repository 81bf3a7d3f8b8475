"""The run log: one MCAP file per run, JSON messages, a JSON Schema per channel (docs/log-format.md).

The writer is deterministic: it stamps messages with the time the caller gives (emulated time on the
emulated board), serialises JSON with sorted keys, registers every channel up front in a fixed order and
writes fixed header strings, so two runs with the same messages give byte-identical files. The MCAP records
are written by rig/mcap_writer.py (the file layout fixed there, not by an mcap release); the mcap library
reads them back.

The reader reads a file record by record, so a log whose writer was killed still yields everything up to
the last complete chunk (``LogData.truncated`` says so).
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import orjson

from rig import messages as M

if TYPE_CHECKING:
    import jsonschema
    from mcap.records import Schema

# jsonschema (validation), foxglove-sdk (the mirror, rig/foxglove.py), the MCAP writer (zstandard) and mcap's
# reader are imported where they are used: together they are a quarter of a second of every start-up, and
# `rig run` needs at most one.

LOG_FORMAT_VERSION = "1"
PROFILE = "qrobot-rig"
LIBRARY = f"qrobot-rig log format {LOG_FORMAT_VERSION}"
SCHEMA_DIR = Path(__file__).parent / "schemas"
MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
# Chunks are closed at this size by the mcap writer, and also at episode ends once this much is pending
# (flush_if_pending), so a killed run loses at most the episode in progress.
CHUNK_SIZE = 256 * 1024
EPISODE_FLUSH_BYTES = 64 * 1024
# LogWriter.message queues the message; the queue is encoded and written every this many messages and at
# every flush, flush_if_pending, metadata, attachment and close. Done in a row, between the emulator's runs,
# the JSON encoding, the Foxglove mirror and the MCAP records cost about a third less CPU than one message at
# a time (bench/rig_speed.py, "inside the log writer"); the bytes are the same.
BATCH_MESSAGES = 512

# topic -> schema file (rig/schemas/<name>.json), from rig/messages.py. The order fixes the channel ids.
CHANNELS: dict[str, str] = {c.topic: c.schema for c in M.CHANNELS}

# Log times are this fixed epoch plus the rig's clock (emulated time on the emulated board), so Foxglove shows
# a date that means nothing but is not 1970, and the log stays bit-reproducible. Written in the `time`
# metadata record; read_log subtracts it, so LogMessage.log_time is the rig's clock again.
TIME_EPOCH_NS = 1_767_225_600 * 1_000_000_000  # 2026-01-01T00:00:00Z
TIME_EPOCH_UTC = "2026-01-01T00:00:00Z"

# foxglove.LogLevel
LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 1, 2, 3, 4, 5

# Metadata record names
META_SCENARIO = "scenario"
META_FIRMWARE = "firmware"
META_VERSIONS = "versions"
META_RUN = "run"
META_TIME = "time"
ATTACHMENT_MEDIA_TYPE = "application/octet-stream"


class LogError(Exception):
    """A log that cannot be written or read (the message names the file and the problem)."""


@cache
def schema_text(name: str) -> str:
    return (SCHEMA_DIR / f"{name}.json").read_text()


@cache
def schema(name: str) -> dict:
    return json.loads(schema_text(name))


@cache
def _validator(name: str) -> jsonschema.protocols.Validator:
    import jsonschema

    s = schema(name)
    cls = jsonschema.validators.validator_for(s)
    cls.check_schema(s)
    return cls(s)


def validate_message(topic: str, data: Any) -> None:
    """Raise LogError naming the topic and the first schema violation."""
    if topic not in CHANNELS:
        raise LogError(f"unknown log channel {topic}")
    import jsonschema

    err = jsonschema.exceptions.best_match(_validator(CHANNELS[topic]).iter_errors(data))
    if err is not None:
        where = "/".join(str(p) for p in err.absolute_path) or "(message)"
        raise LogError(f"{topic}: {where}: {err.message}")


# The log's JSON is the json module's with these options: the bytes of every message are defined by it.
_ENCODE = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=False).encode  # built once
# orjson writes the same bytes about 5x faster (sorted keys, no spaces, shortest round-trip floats) except
# in five cases, each of which shows in its output, so encode_json falls back to the json module for them:
# a non-ASCII character (orjson writes UTF-8, json a \u escape), DEL (json escapes it), a float under 1e-4
# (json `1e-05`, orjson `0.00001` or `1e-5`: the output then holds `0.0000` or `e-`), NaN or infinity (json
# raises, orjson writes null) and what it cannot encode at all (TypeError: an int past 64 bits, a non-str
# key, ...). A string holding `e-`, `null` or `0.0000` only takes the slower path. tests/test_rig_log.py
# checks encode_json against _ENCODE on generated data of every JSON type.
_ORJSON_OPTIONS = orjson.OPT_SORT_KEYS | orjson.OPT_PASSTHROUGH_DATACLASS | orjson.OPT_PASSTHROUGH_DATETIME
_DUMPS = orjson.dumps
_DEL, _MINUS, _POINT = 0x7F, ord("-"), ord(".")


def encode_json(data: Any) -> bytes:
    """The message as the log stores it: ``json`` with sorted keys, no spaces, ASCII only, no NaN."""
    try:
        out = _DUMPS(data, option=_ORJSON_OPTIONS)
    except TypeError:
        return _ENCODE(data).encode()
    # (a one-byte `in` is a memchr: only an output holding the '-' or the '.' of a small float is searched
    # for `e-` or `0.0000`)
    if (not out.isascii() or _DEL in out or out.find(b"null") >= 0 or (_MINUS in out and out.find(b"e-") >= 0)
            or (_POINT in out and out.find(b"0.0000") >= 0)):
        return _ENCODE(data).encode()
    return out


_LOADS = orjson.loads
# 19 digits in a row: an integer orjson may read as a float (past 64 bits) is somewhere in the text (every
# digit made a 0, then one find: a tenth of a regular expression's time)
_DIGITS_AS_ZERO = bytes(0x30 if 0x30 <= b <= 0x39 else b for b in range(256))
_LONG_DIGITS = b"0" * 19


def decode_json(raw: bytes) -> Any:
    """A message as read back: what ``json.loads`` gives. orjson parses the log's JSON to the same objects
    about 4x faster (reading a run's 40,000 messages took 1.6 s of CPU, two thirds of it in json), except an
    integer past 64 bits (orjson: a float; such a text, or any with 19 digits in a row, is read by json) and
    what orjson refuses (NaN, infinities, a text not in UTF-8: json reads it, or raises its own error).
    tests/test_rig_log.py checks it against json.loads on generated data of every JSON type."""
    if raw.translate(_DIGITS_AS_ZERO).find(_LONG_DIGITS) < 0:
        try:
            return _LOADS(raw)
        except orjson.JSONDecodeError:
            pass
    return json.loads(raw)


def seconds_to_ns(t_s: float) -> int:
    return round(t_s * 1e9)


def log_record(t_ns: int, level: int, message: str, name: str = "rig", file: str = "", line: int = 0) -> dict:
    """A foxglove.Log message body; its timestamp is the log time (TIME_EPOCH_NS + t_ns), as Foxglove shows."""
    stamp = TIME_EPOCH_NS + t_ns
    return {"timestamp": {"sec": stamp // 1_000_000_000, "nsec": stamp % 1_000_000_000}, "level": level,
            "message": message, "name": name, "file": file, "line": line}


class _DirectFile:
    """An unbuffered file: every record the writer completes is in the file at once (a killed run keeps
    every finished chunk)."""

    def __init__(self, path: str):
        self.path = path
        self.failed: str | None = None  # the first write error: nothing more is written after it
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()

    def write(self, data) -> int:
        if self.failed:
            raise LogError(f"{self.path}: {self.failed}")
        view = memoryview(data)
        try:
            while view:  # a raw write may be partial
                n = self._f.write(view)
                view = view[n:]
        except OSError as e:
            self.failed = f"write failed: {e.strerror or e}"
            raise LogError(f"{self.path}: {self.failed}") from None
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._f.close()


class LogWriter:
    """Writes one run log. Use as a context manager or call close().

    ``message`` checks the topic (and the schema, with validate) at once but keeps the message to encode it
    with the next batch (BATCH_MESSAGES): the dict passed must not change afterwards. An error in encoding
    or writing it surfaces from a later call of the writer (a write error stops the log as before)."""

    def __init__(self, path: str | os.PathLike, *, validate: bool = False, chunk_size: int = CHUNK_SIZE):
        self.path = os.fspath(path)
        self.validate = validate
        try:
            self._file = _DirectFile(self.path)
        except OSError as e:
            raise LogError(f"{self.path}: cannot create log: {e.strerror}") from None
        from rig.mcap_writer import McapWriter

        self._writer = McapWriter(self._file, profile=PROFILE, library=LIBRARY, chunk_size=chunk_size)
        self._channel_ids: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, name in CHANNELS.items():
            if name not in schema_ids:
                title = schema(name)["title"]
                schema_ids[name] = self._writer.add_schema(title, SCHEMA_ENCODING, schema_text(name).encode())
            self._channel_ids[topic] = self._writer.add_channel(topic, MESSAGE_ENCODING, schema_ids[name])
        # Foxglove's well-known channels, derived from the messages above (rig/foxglove.py)
        from rig import foxglove as FX

        self._mirror = FX.FoxgloveMirror(TIME_EPOCH_NS)
        self._fx_ids: dict[str, int] = {}
        fx_schema_ids: dict[str, int] = {}
        for topic, fx in FX.schemas().items():
            if fx.name not in fx_schema_ids:
                fx_schema_ids[fx.name] = self._writer.add_schema(fx.name, fx.encoding, bytes(fx.data))
            self._fx_ids[topic] = self._writer.add_channel(topic, FX.MESSAGE_ENCODING, fx_schema_ids[fx.name])
        # channel id -> the sequence number of its last message (ids run 1..n: index 0 unused)
        self._sequence = [0] * (len(self._channel_ids) + len(self._fx_ids) + 1)
        self._writer.add_metadata(META_TIME, {"epoch_ns": str(TIME_EPOCH_NS), "epoch_utc": TIME_EPOCH_UTC,
                                              "clock": "log_time = epoch_ns + the rig's clock (emulated time on "
                                                       "the emulated board, host time since the link opened on a "
                                                       "real one)"})
        self._mirrored = self._mirror.topics  # the qrobot topics that have Foxglove messages
        self._add_messages = self._writer.add_messages
        self._pending = 0
        self._batch: list[tuple[str, int, dict]] = []
        self.message_count = 0
        self.closed = False

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        if self.validate:
            validate_message(topic, data)
        if topic not in self._channel_ids:
            raise LogError(f"unknown log channel {topic}")
        batch = self._batch
        batch.append((topic, t_ns, data))
        self.message_count += 1
        if len(batch) >= BATCH_MESSAGES:
            self._write_batch()

    def _write_batch(self) -> None:
        """Encode the queued messages, derive their Foxglove messages and add them all to the MCAP file."""
        batch, self._batch = self._batch, []
        channel_ids, sequence, mirrored, fx_ids = self._channel_ids, self._sequence, self._mirrored, self._fx_ids
        derive = self._mirror.derive
        records = []   # the MCAP Message records' fields (McapWriter.add_messages)
        add = records.append
        pending = 0
        try:
            for topic, t_ns, data in batch:
                cid = channel_ids[topic]
                payload = encode_json(data)
                sequence[cid] = seq = sequence[cid] + 1
                t = TIME_EPOCH_NS + t_ns
                add((cid, seq, t, t, payload))
                pending += len(payload)
                if topic in mirrored:
                    for fx_topic, fx_payload in derive(topic, t_ns, data):
                        fx_cid = fx_ids[fx_topic]
                        sequence[fx_cid] = seq = sequence[fx_cid] + 1
                        add((fx_cid, seq, t, t, fx_payload))
                        pending += len(fx_payload)
        finally:   # what was encoded before an error is written (as when each message was added at once)
            self._add_messages(records)
            self._pending += pending

    def log(self, t_ns: int, level: int, message: str) -> None:
        self.message(M.RIG_LOG.topic, t_ns, log_record(t_ns, level, message))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._write_batch()
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def attachment(self, name: str, t_ns: int, data: bytes, media_type: str = ATTACHMENT_MEDIA_TYPE) -> None:
        self._write_batch()
        t = TIME_EPOCH_NS + t_ns
        self._writer.add_attachment(name, media_type, bytes(data), log_time=t, create_time=t)

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file."""
        self._write_batch()
        self._writer.flush()
        self._pending = 0

    def flush_if_pending(self, threshold: int = EPISODE_FLUSH_BYTES) -> None:
        self._write_batch()
        if self._pending >= threshold:
            self.flush()

    @property
    def write_error(self) -> str | None:
        """The write error that stopped the log (the file then holds the chunks completed before it)."""
        return self._file.failed

    def close(self) -> None:
        """Finish the file (summary, indexes, footer). After a write error only the file is closed: what
        is in it stays as written (rig recover turns it into a complete log)."""
        if self.closed:
            return
        self.closed = True
        try:
            if not self._file.failed:
                self._write_batch()
                self._writer.finish()
        except LogError:
            pass  # recorded in write_error; the caller reports it
        finally:
            self._file.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class NullLog:
    """The LogWriter interface that writes nothing (to measure what logging costs)."""

    validate = False
    message_count = 0

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        pass

    def log(self, t_ns: int, level: int, message: str) -> None:
        pass

    def metadata(self, name: str, data: dict[str, str]) -> None:
        pass

    def attachment(self, name: str, t_ns: int, data: bytes, media_type: str = ATTACHMENT_MEDIA_TYPE) -> None:
        pass

    def flush(self) -> None:
        pass

    def flush_if_pending(self, threshold: int = EPISODE_FLUSH_BYTES) -> None:
        pass

    def close(self) -> None:
        pass


# ---- reading ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class LogMessage:
    topic: str
    log_time: int  # ns
    sequence: int
    data: Any

    @property
    def t_s(self) -> float:
        return self.log_time / 1e9


@dataclass(frozen=True)
class LogAttachment:
    name: str
    log_time: int
    media_type: str
    data: bytes


@dataclass
class LogData:
    path: str
    profile: str = ""
    library: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: list[LogAttachment] = field(default_factory=list)
    messages: list[LogMessage] = field(default_factory=list)
    schemas: dict[str, dict] = field(default_factory=dict)  # topic -> JSON schema as stored in the file
    truncated: bool = False  # the file ends before its footer (a killed writer)
    truncation: str = ""  # what the reader hit at the end of a truncated file
    epoch_ns: int = 0  # subtracted from every log time (the `time` metadata record; 0 in older logs)
    # the channels in another encoding than JSON (Foxglove's, rig/foxglove.py): topic -> [(log_time, bytes)]
    derived: dict[str, list[tuple[int, bytes]]] = field(default_factory=dict)
    derived_schemas: dict[str, Schema] = field(default_factory=dict)  # topic -> the schema record

    def topic(self, topic: str) -> list[LogMessage]:
        return [m for m in self.messages if m.topic == topic]

    def data(self, topic: str) -> list[Any]:
        return [m.data for m in self.messages if m.topic == topic]

    def attachment(self, name: str) -> LogAttachment | None:
        for a in self.attachments:
            if a.name == name:
                return a
        return None


def read_log(path: str | os.PathLike, *, validate: bool = False) -> LogData:
    """Read a whole log. With validate, every message is checked against its channel schema (stored in the
    file) and the first violation raises LogError. A truncated file is read up to its last complete
    record; a file that is not an MCAP log at all raises LogError."""
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise LogError(f"{path}: cannot read log: {e.strerror}") from None
    out = LogData(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    validators: dict[int, Any] = {}
    if validate:
        import jsonschema
    seen_footer = False
    reader = StreamReader(io.BytesIO(raw), validate_crcs=True)
    records = reader.records
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except Exception as e:  # noqa: BLE001 - EOF, a chunk cut in half (zstd, struct, CRC): end of data
            if not out.library and not out.profile and not schemas:
                raise LogError(f"{path}: not an MCAP log ({type(e).__name__}: {e})") from None
            out.truncated = True
            out.truncation = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            break
        if isinstance(record, Header):
            out.profile, out.library = record.profile, record.library
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
            sch = schemas.get(record.schema_id)
            if sch is not None and sch.encoding == SCHEMA_ENCODING:
                s = json.loads(sch.data)
                out.schemas[record.topic] = s
                if validate:
                    validators[record.id] = jsonschema.validators.validator_for(s)(s)
            elif record.message_encoding != MESSAGE_ENCODING:
                out.derived.setdefault(record.topic, [])  # the summary repeats the channel
                if sch is not None:
                    out.derived_schemas[record.topic] = sch
        elif isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is None:
                raise LogError(f"{path}: message on unknown channel id {record.channel_id}")
            if ch.message_encoding != MESSAGE_ENCODING:
                out.derived[ch.topic].append((record.log_time - out.epoch_ns, record.data))
                continue
            try:
                data = decode_json(record.data)
            except ValueError as e:
                raise LogError(f"{path}: {ch.topic} message {record.sequence}: not JSON: {e}") from None
            if validate and record.channel_id in validators:
                err = jsonschema.exceptions.best_match(validators[record.channel_id].iter_errors(data))
                if err is not None:
                    where = "/".join(str(p) for p in err.absolute_path) or "(message)"
                    raise LogError(f"{path}: {ch.topic} message {record.sequence}: {where}: {err.message}")
            out.messages.append(LogMessage(ch.topic, record.log_time - out.epoch_ns, record.sequence, data))
        elif isinstance(record, Metadata):
            out.metadata[record.name] = dict(record.metadata)
            if record.name == META_TIME:  # written before any message
                out.epoch_ns = int(record.metadata.get("epoch_ns", "0"))
        elif isinstance(record, Attachment):
            out.attachments.append(LogAttachment(record.name, record.log_time - out.epoch_ns, record.media_type,
                                                 bytes(record.data)))
        elif isinstance(record, Footer):
            seen_footer = True
    if not seen_footer and not out.truncated:
        out.truncated = True
        out.truncation = "no footer"
    out.messages.sort(key=lambda m: m.log_time)  # stable: equal times keep file order
    return out
