"""The run log: one MCAP file per run, JSON messages, a JSON Schema per channel (docs/log-format.md).

The writer is deterministic: it stamps messages with the time the caller gives (emulated time on the
emulated board), serialises JSON with sorted keys, registers every channel up front in a fixed order and
writes fixed header strings, so two runs with the same messages give byte-identical files.

The reader reads a file record by record, so a log whose writer was killed still yields everything up to
the last complete chunk (``LogData.truncated`` says so).
"""

from __future__ import annotations

import io
import json
import os
import struct
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import jsonschema
from mcap._chunk_builder import ChunkBuilder
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Footer, Header, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from rig import messages as M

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

# topic -> schema file (rig/schemas/<name>.json), from rig/messages.py. The order fixes the channel ids.
CHANNELS: dict[str, str] = {c.topic: c.schema for c in M.CHANNELS}

# foxglove.LogLevel
LOG_DEBUG, LOG_INFO, LOG_WARNING, LOG_ERROR, LOG_FATAL = 1, 2, 3, 4, 5

# Metadata record names
META_SCENARIO = "scenario"
META_FIRMWARE = "firmware"
META_VERSIONS = "versions"
META_RUN = "run"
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
    s = schema(name)
    cls = jsonschema.validators.validator_for(s)
    cls.check_schema(s)
    return cls(s)


def validate_message(topic: str, data: Any) -> None:
    """Raise LogError naming the topic and the first schema violation."""
    if topic not in CHANNELS:
        raise LogError(f"unknown log channel {topic}")
    err = jsonschema.exceptions.best_match(_validator(CHANNELS[topic]).iter_errors(data))
    if err is not None:
        where = "/".join(str(p) for p in err.absolute_path) or "(message)"
        raise LogError(f"{topic}: {where}: {err.message}")


_ENCODE = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=False).encode  # built once


def encode_json(data: Any) -> bytes:
    return _ENCODE(data).encode()


def seconds_to_ns(t_s: float) -> int:
    return round(t_s * 1e9)


def log_record(t_ns: int, level: int, message: str, name: str = "rig", file: str = "", line: int = 0) -> dict:
    """A foxglove.Log message body."""
    return {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}, "level": level,
            "message": message, "name": name, "file": file, "line": line}


class _DirectFile:
    """An unbuffered file the mcap writer writes to as is (it would wrap a raw FileIO in a BufferedWriter,
    holding back finished chunks a killed run would then lose)."""

    def __init__(self, path: str):
        self._f = open(path, "wb", buffering=0)  # noqa: SIM115 - closed in close()

    def write(self, data) -> int:
        view = memoryview(data)
        while view:  # a raw write may be partial
            n = self._f.write(view)
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._f.close()


class _FastChunkBuilder(ChunkBuilder):
    """mcap's ChunkBuilder with a one-pack Message record: the same bytes as Message.write, about twice as
    fast (the per-step channels write several messages per step). tests/test_rig_log.py checks the bytes
    against the plain writer."""

    _HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log_time, publish_time
    _FIXED = 2 + 4 + 8 + 8

    def add_message(self, message: Message) -> None:
        self.add_raw(message.channel_id, message.sequence, message.log_time, message.publish_time, message.data)

    def add_raw(self, channel_id: int, sequence: int, t: int, publish_time: int, data: bytes) -> int:
        """Append one Message record; returns the chunk's size so far."""
        if self.num_messages == 0:
            self.message_start_time = t
        elif t < self.message_start_time:
            self.message_start_time = t
        if t > self.message_end_time:
            self.message_end_time = t
        index = self.message_indices.get(channel_id)
        if not index:
            index = self.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buf = self.record_writer._buffer
        index.records.append((t, buf.tell()))
        self.num_messages += 1
        buf.write(self._HEAD.pack(Opcode.MESSAGE, self._FIXED + len(data), channel_id, sequence, t, publish_time))
        buf.write(data)
        return buf.tell()


class _FastPath:
    """Writer.add_message without its per-call Message object: the same statistics, chunk and bytes."""

    def __init__(self, writer: Writer, builder: _FastChunkBuilder, chunk_size: int):
        self.stats = writer._Writer__statistics
        self.finalize = writer._Writer__finalize_chunk
        self.builder = builder
        self.chunk_size = chunk_size

    def add(self, channel_id: int, t: int, data: bytes, sequence: int) -> None:
        st = self.stats
        if st.message_count == 0:
            st.message_start_time = t
        elif t < st.message_start_time:
            st.message_start_time = t
        if t > st.message_end_time:
            st.message_end_time = t
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if self.builder.add_raw(channel_id, sequence, t, t, data) > self.chunk_size:
            self.finalize()


def _install_fast_chunks(writer: Writer, chunk_size: int) -> _FastPath | None:
    """Swap in _FastChunkBuilder when this mcap version has the internals it relies on (else keep mcap's)."""
    name = "_Writer__chunk_builder"
    builder = getattr(writer, name, None)
    if (type(builder) is not ChunkBuilder or not hasattr(builder.record_writer, "_buffer")
            or not hasattr(writer, "_Writer__statistics") or not hasattr(writer, "_Writer__finalize_chunk")):
        return None
    fast = _FastChunkBuilder()
    setattr(writer, name, fast)
    return _FastPath(writer, fast, chunk_size)


class LogWriter:
    """Writes one run log. Use as a context manager or call close()."""

    def __init__(self, path: str | os.PathLike, *, validate: bool = False, chunk_size: int = CHUNK_SIZE,
                 fast: bool = True):
        self.path = os.fspath(path)
        self.validate = validate
        self.fast = False
        try:
            # Unbuffered: every chunk the writer finishes is in the file at once (a killed run keeps it).
            self._file = _DirectFile(self.path)
        except OSError as e:
            raise LogError(f"{self.path}: cannot create log: {e.strerror}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._fast_path = _install_fast_chunks(self._writer, chunk_size) if fast else None
        self.fast = self._fast_path is not None
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._channel_ids: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, name in CHANNELS.items():
            if name not in schema_ids:
                title = schema(name)["title"]
                schema_ids[name] = self._writer.register_schema(title, SCHEMA_ENCODING, schema_text(name).encode())
            self._channel_ids[topic] = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_ids[name])
            self._sequence[topic] = 0
        self._pending = 0
        self.message_count = 0
        self.closed = False

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        if self.validate:
            validate_message(topic, data)
        try:
            cid = self._channel_ids[topic]
        except KeyError:
            raise LogError(f"unknown log channel {topic}") from None
        payload = encode_json(data)
        seq = self._sequence[topic] = self._sequence[topic] + 1
        if self._fast_path is not None:
            self._fast_path.add(cid, t_ns, payload, seq)
        else:
            self._writer.add_message(cid, log_time=t_ns, data=payload, publish_time=t_ns, sequence=seq)
        self._pending += len(payload)
        self.message_count += 1

    def log(self, t_ns: int, level: int, message: str) -> None:
        self.message(M.RIG_LOG.topic, t_ns, log_record(t_ns, level, message))

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def attachment(self, name: str, t_ns: int, data: bytes, media_type: str = ATTACHMENT_MEDIA_TYPE) -> None:
        self._writer.add_attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type,
                                    data=bytes(data))

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file."""
        self._writer.flush()
        self._pending = 0

    def flush_if_pending(self, threshold: int = EPISODE_FLUSH_BYTES) -> None:
        if self._pending >= threshold:
            self.flush()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._writer.finish()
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
        elif isinstance(record, Message):
            ch = channels.get(record.channel_id)
            if ch is None:
                raise LogError(f"{path}: message on unknown channel id {record.channel_id}")
            try:
                data = json.loads(record.data)
            except ValueError as e:
                raise LogError(f"{path}: {ch.topic} message {record.sequence}: not JSON: {e}") from None
            if validate and record.channel_id in validators:
                err = jsonschema.exceptions.best_match(validators[record.channel_id].iter_errors(data))
                if err is not None:
                    where = "/".join(str(p) for p in err.absolute_path) or "(message)"
                    raise LogError(f"{path}: {ch.topic} message {record.sequence}: {where}: {err.message}")
            out.messages.append(LogMessage(ch.topic, record.log_time, record.sequence, data))
        elif isinstance(record, Metadata):
            out.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Attachment):
            out.attachments.append(LogAttachment(record.name, record.log_time, record.media_type,
                                                 bytes(record.data)))
        elif isinstance(record, Footer):
            seen_footer = True
    if not seen_footer and not out.truncated:
        out.truncated = True
        out.truncation = "no footer"
    out.messages.sort(key=lambda m: m.log_time)  # stable: equal times keep file order
    return out
