"""Reading a run log back (docs/log-format.md), as a stream: ``LogStream`` goes through the file once,
record by record, and yields its messages one at a time, so what a reader holds does not grow with the log
(one chunk, 256 KB decompressed, at a time). A log whose writer was killed still yields everything up to the
last complete chunk (``truncated`` says so). ``read_log`` is the same loop keeping everything, for the
callers that want a whole (small) log in memory.

Why not mcap's own StreamReader: it makes a record object per message and reads the file whole or through a
Python buffer, about 10 us a message, twice what everything else of ``rig check`` costs; this loop parses
only the records the rig's logs hold (the MCAP specification's layout, rig/log/mcap_writer.py), with the same
checks (magic, record lengths, chunk and attachment CRCs). tests/rig/log/test_rig_log.py reads the same files
with both and compares.
"""

from __future__ import annotations

import io
import itertools
import json
import os
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

from rig.errors import LogError
from rig.log.format import (
    MESSAGE_ENCODING,
    META_TIME,
    SCHEMA_ENCODING,
    SchemaChecker,
    decode_json,
)

if TYPE_CHECKING:
    from mcap.records import Schema


class LogMessage(NamedTuple):
    topic: str
    log_time: int  # ns
    sequence: int
    data: Any  # None when the stream was told not to decode (decode=False): then raw holds the JSON
    raw: bytes = b""  # the message's JSON as stored (with keep_raw or decode=False)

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
    # the channels in another encoding than JSON (Foxglove's, rig/log/foxglove_mirror.py): topic -> [(log_time, bytes)]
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


# ---- the MCAP records (https://mcap.dev/spec) -------------------------------------------------------------
MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_OP_ATTACHMENT, _OP_METADATA = 0x09, 0x0C
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_FIXED = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_FIXED = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_unpack_head = _RECORD_HEAD.unpack_from
_unpack_message = _MESSAGE_FIXED.unpack_from
# (a chunk's records are walked with these two: opcode + length, then the Message's fixed fields)
_MESSAGE_RECORD = struct.Struct("<BQHIQQ").unpack_from
_HEAD_SIZE, _MESSAGE_HEAD_SIZE = _RECORD_HEAD.size, _RECORD_HEAD.size + _MESSAGE_FIXED.size
# 19 digits in a row: an integer orjson may read as a float (rig/log/format.py decode_json); searched once
# per chunk (every digit made a 0, every other byte 0x01: the run's end is the next 0x01), so a chunk
# without one decodes each message with orjson directly
_DIGIT_OR_OTHER = bytes(0x30 if 0x30 <= b <= 0x39 else 0x01 for b in range(256))  # digit -> '0', else 0x01
_LONG_DIGITS = b"0" * 19
_OTHER = b"\x01"


def _never(data: Any) -> bool:
    """The compiled check of a schema the compiler does not know: every message goes to jsonschema."""
    return False


class _Cut(Exception):
    """The file ends (or is damaged) inside a record: the end of the data of a truncated log."""


def _string(buf, at: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, at)
    end = at + 4 + n
    if end > len(buf):
        raise _Cut("string past the end of its record")
    return bytes(buf[at + 4:end]).decode(), end


def _string_map(buf, at: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, at)
    end, at, out = at + 4 + n, at + 4, {}
    while at < end:
        k, at = _string(buf, at)
        v, at = _string(buf, at)
        out[k] = v
    return out, end


def _decompressor(compression: str) -> Callable[[bytes, int], bytes]:
    if compression == "":
        return lambda data, size: data
    if compression == "zstd":
        import zstandard
        d = zstandard.ZstdDecompressor()
        return lambda data, size: d.decompress(data, max_output_size=size)
    if compression == "lz4":
        try:
            import lz4.frame
        except ImportError:
            raise LogError("a chunk is lz4-compressed and the lz4 package is not installed") from None
        return lambda data, size: lz4.frame.decompress(data)
    raise LogError(f"unknown chunk compression {compression!r}")


class LogStream:
    """One pass over a log: iterate it for its JSON messages (LogMessage, in file order, which the writer
    makes the order of the rig's clock); the header, metadata, schemas and attachments are filled in as
    they are read (a rig run log writes its metadata before any message: ``head()`` reads up to the first
    message). With validate every message is checked against its channel's schema (stored in the file) by a
    checker compiled once per channel, and the first violation raises LogError naming the channel, the
    message and the field. ``topics``: decode only these (the others are skipped unread, unless validated).
    ``on_derived(topic, log_time, data)`` receives the messages of the other encodings (Foxglove's).
    ``keep_raw``: each message carries its stored JSON too (``raw``); ``decode=False``: only that.
    ``skip_chunks``: pass over the first chunks unread (identical_chunks says which a comparison needs not
    read)."""

    def __init__(self, path: str | os.PathLike, *, validate: bool = False, topics: frozenset[str] | None = None,
                 on_derived: Callable[[str, int, bytes], None] | None = None, keep_raw: bool = False,
                 decode: bool = True, skip_chunks: int = 0):
        self.path = os.fspath(path)
        self.validate = validate
        self.keep_raw = keep_raw or not decode
        self.decode = decode or validate
        self.topics = topics
        self.on_derived = on_derived
        self.profile = self.library = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[LogAttachment] = []
        self.schemas: dict[str, dict] = {}
        self.derived_schemas: dict[str, Schema] = {}
        self.derived_topics: list[str] = []
        self.truncated = False
        self.truncation = ""
        self.epoch_ns = 0
        self.finished = False  # the whole file has been read
        self.skip_chunks = skip_chunks  # the first chunks are passed over unread (their messages not yielded)
        self.chunks = 0  # Chunk records met so far: a message yielded comes from chunk number `chunks`
        self._schema_records: dict[int, tuple[str, str, bytes]] = {}  # id -> (name, encoding, data)
        # channel id -> (topic, checker or None, decode?) for JSON channels; (topic, None, None) for the others
        self._channels: dict[int, tuple[str, Any, bool | None]] = {}
        self._seen_footer = False
        self._pending: list[LogMessage] = []  # messages read by head() and not yet yielded
        try:
            self._file = open(self.path, "rb")  # noqa: SIM115 - closed when the stream ends (or by close())
        except OSError as e:
            raise LogError(f"{self.path}: cannot read log: {e.strerror}") from None
        self._records = self._read()

    # ---- the public side ----
    def head(self) -> LogStream:
        """Read the records before the first message (header, schemas, channels, metadata)."""
        if not self._pending and not self.finished:
            for m in self._records:
                self._pending.append(m)
                break
        return self

    @property
    def done(self) -> bool:
        """No message is left to yield (the whole file is read: e.g. head() passed over every chunk)."""
        return self.finished and not self._pending

    def __iter__(self) -> Iterator[LogMessage]:
        # (a chain, not a generator: no Python frame between the records' loop and the caller per message)
        pending, self._pending = self._pending, []
        return itertools.chain(pending, self._records)

    def close(self) -> None:
        self._records.close()
        self._file.close()

    def __enter__(self) -> LogStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def skip_rest(self) -> None:
        """Read the rest of the file without decoding its messages (its metadata and attachments still
        land), e.g. once a comparison has its answer."""
        self.topics, self.validate, self.on_derived = frozenset(), False, None
        self._skip_messages = True
        for _ in self:
            pass

    # ---- the loop ----
    _skip_messages = False

    def _read(self) -> Iterator[LogMessage]:
        f = self._file
        try:
            if f.read(len(MAGIC)) != MAGIC:
                raise LogError(f"{self.path}: not an MCAP log (no MCAP magic at its start)")
            while True:
                head = f.read(_HEAD_SIZE)
                if len(head) < _HEAD_SIZE:
                    raise _Cut("end of file" if not head else "a record cut in its header")
                op, length = _unpack_head(head)
                if op == _OP_CHUNK:
                    self.chunks += 1
                if op == _OP_CHUNK and (self._skip_messages or self.chunks <= self.skip_chunks):
                    f.seek(length, io.SEEK_CUR)
                    if f.tell() > os.fstat(f.fileno()).st_size:
                        raise _Cut("a chunk cut short")
                    continue
                body = f.read(length)
                if len(body) < length:
                    raise _Cut(f"a record (opcode 0x{op:02x}) cut short: {len(body)} of {length} bytes")
                if op == _OP_CHUNK:
                    yield from self._chunk(body)
                elif op == _OP_MESSAGE:
                    m = self._message(body, 0, length)
                    if m is not None:
                        yield m
                elif op == _OP_FOOTER:
                    self._seen_footer = True
                    break
                else:
                    self._record(op, body)
        except _Cut as e:
            self._cut(str(e))
        except (struct.error, UnicodeDecodeError, ValueError) as e:
            self._cut(f"{type(e).__name__}: {e}")
        finally:
            self._file.close()
        if not self._seen_footer and not self.truncated:
            self.truncated, self.truncation = True, "no footer"
        self.finished = True

    def _cut(self, why: str) -> None:
        if not self.library and not self.profile and not self._schema_records:
            raise LogError(f"{self.path}: not an MCAP log ({why})")
        self.truncated, self.truncation = True, why

    def _record(self, op: int, body: bytes) -> None:
        if op == _OP_HEADER:
            self.profile, at = _string(body, 0)
            self.library, _ = _string(body, at)
        elif op == _OP_SCHEMA:
            (sid,) = _U16.unpack_from(body, 0)
            name, at = _string(body, 2)
            encoding, at = _string(body, at)
            (n,) = _U32.unpack_from(body, at)
            self._schema_records[sid] = (name, encoding, bytes(body[at + 4:at + 4 + n]))
        elif op == _OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", body, 0)
            topic, at = _string(body, 4)
            encoding, at = _string(body, at)
            sch = self._schema_records.get(sid)
            if sch is not None and sch[1] == SCHEMA_ENCODING:
                s = json.loads(sch[2])
                self.schemas[topic] = s
                checker = SchemaChecker(s) if self.validate else None
                self._channels[cid] = (topic, checker and (checker.fast or _never), checker, True)
            elif encoding != MESSAGE_ENCODING:
                if topic not in self.derived_topics:  # the summary repeats the channel
                    self.derived_topics.append(topic)
                if sch is not None and topic not in self.derived_schemas:
                    from mcap.records import Schema
                    self.derived_schemas[topic] = Schema(id=sid, name=sch[0], encoding=sch[1], data=sch[2])
                self._channels[cid] = (topic, None, None, None)
            else:
                self._channels[cid] = (topic, None, None, True)
        elif op == _OP_METADATA:
            name, at = _string(body, 0)
            self.metadata[name], _ = _string_map(body, at)
            if name == META_TIME:  # written before any message
                self.epoch_ns = int(self.metadata[name].get("epoch_ns", "0"))
        elif op == _OP_ATTACHMENT:
            log_time, _create = struct.unpack_from("<QQ", body, 0)
            name, at = _string(body, 16)
            media_type, at = _string(body, at)
            (n,) = _U64.unpack_from(body, at)
            end = at + 8 + n
            (crc,) = _U32.unpack_from(body, end)
            if crc and zlib.crc32(memoryview(body)[:end]) != crc:
                raise _Cut(f"attachment {name}: CRC mismatch")
            self.attachments.append(LogAttachment(name, log_time - self.epoch_ns, media_type, bytes(body[at + 8:end])))
        # the rest (MessageIndex, DataEnd, the summary's indexes and statistics) says nothing new

    def _chunk(self, body: bytes) -> Iterator[LogMessage]:
        _start, _end, size, crc = _CHUNK_FIXED.unpack_from(body, 0)
        compression, at = _string(body, _CHUNK_FIXED.size)
        (n,) = _U64.unpack_from(body, at)
        try:
            records = _decompressor(compression)(body[at + 8:at + 8 + n], size)
        except LogError:
            raise
        except Exception as e:  # noqa: BLE001 - zstd's own errors: a damaged chunk ends the data
            raise _Cut(f"a chunk does not decompress ({type(e).__name__}: {e})") from None
        if len(records) != size or (crc and zlib.crc32(records) != crc):
            raise _Cut("a chunk's CRC or size does not match its records")
        # the stretches of 19 or more digits in a row (a serial frame's hex often has some): a message that
        # touches one is decoded by decode_json, the others by orjson directly
        digits = records.translate(_DIGIT_OR_OTHER)
        runs = []
        run = digits.find(_LONG_DIGITS)
        while run >= 0:  # (two fast substring searches: the run's start, then its end, the next non-digit)
            run_end = digits.find(_OTHER, run + len(_LONG_DIGITS))
            if run_end < 0:
                run_end = len(digits)
            runs.append((run, run_end))
            run = digits.find(_LONG_DIGITS, run_end)
        runs.append((1 << 62, 1 << 62))
        run_start, run_end = runs[0]
        next_run = 1
        # the Message records inline (the common case), the others through _record
        end, at = len(records), 0
        channels, epoch, wanted, skip = self._channels, self.epoch_ns, self.topics, self._skip_messages
        on_derived, keep_raw, decode_all = self.on_derived, self.keep_raw, self.decode
        new_message = tuple.__new__  # LogMessage's fields as a tuple, without NamedTuple's Python __new__
        from orjson import JSONDecodeError
        from orjson import loads as fast_loads
        while at < end:
            if end - at < _HEAD_SIZE:
                raise _Cut("a chunk's last record is cut")
            op = records[at]
            if op == _OP_MESSAGE:
                _op, length, cid, seq, log_time, _pub = _MESSAGE_RECORD(records, at)
                start, at = at + _MESSAGE_HEAD_SIZE, at + _HEAD_SIZE + length
                if skip:
                    continue
                ch = channels.get(cid)
                if ch is None:
                    raise LogError(f"{self.path}: message on unknown channel id {cid}")
                topic, valid, checker, decode = ch
                if decode is None:
                    if on_derived is not None:
                        on_derived(topic, log_time - epoch, records[start:at])
                    continue
                if valid is None and wanted is not None and topic not in wanted:
                    continue
                raw = records[start:at]
                if decode_all:
                    while run_end <= start:
                        run_start, run_end = runs[next_run]
                        next_run += 1
                    try:
                        data = fast_loads(raw) if run_start >= at else decode_json(raw)
                    except JSONDecodeError:
                        data = self._decode(topic, seq, raw)
                    if valid is not None:
                        try:
                            ok = valid(data)
                        except Exception:  # noqa: BLE001 - a shape the compiled check did not expect
                            ok = False
                        if not ok:
                            self._invalid(checker, topic, seq, data)
                else:
                    data = None
                yield new_message(LogMessage, (topic, log_time - epoch, seq, data, raw if keep_raw else b""))
            else:
                _op, length = _unpack_head(records, at)
                body_start, at = at + _HEAD_SIZE, at + _HEAD_SIZE + length
                if at > end:
                    raise _Cut("a chunk's last record is cut")
                self._record(op, records[body_start:at])

    def _invalid(self, checker: SchemaChecker, topic: str, seq: int, data: Any) -> None:
        """A message the compiled check did not pass: jsonschema's first error, if any, raises LogError."""
        err = checker.error(data)
        if err is not None:
            raise LogError(f"{self.path}: {topic} message {seq}: {err}")

    def _decode(self, topic: str, seq: int, raw: bytes) -> Any:
        try:
            return decode_json(raw)
        except ValueError as e:
            raise LogError(f"{self.path}: {topic} message {seq}: not JSON: {e}") from None

    def _message(self, body: bytes, at: int, length: int) -> LogMessage | None:
        """A Message record outside any chunk (the rig's writer always chunks; others may not)."""
        cid, seq, log_time, _pub = _unpack_message(body, at)
        ch = self._channels.get(cid)
        if ch is None:
            raise LogError(f"{self.path}: message on unknown channel id {cid}")
        topic, valid, checker, decode = ch
        raw = body[at + _MESSAGE_FIXED.size:at + length]
        if decode is None:
            if self.on_derived is not None:
                self.on_derived(topic, log_time - self.epoch_ns, raw)
            return None
        if self._skip_messages or (checker is None and self.topics is not None and topic not in self.topics):
            return None
        data = self._decode(topic, seq, raw) if self.decode else None
        if checker is not None:
            self._invalid(checker, topic, seq, data)
        return LogMessage(topic, log_time - self.epoch_ns, seq, data, raw if self.keep_raw else b"")


def _chunk_bodies(f) -> Iterator[bytes]:
    """The bodies of a file's Chunk records in order (the other records passed over), to its footer or to
    the first record cut short."""
    if f.read(len(MAGIC)) != MAGIC:
        return
    while True:
        head = f.read(_HEAD_SIZE)
        if len(head) < _HEAD_SIZE:
            return
        op, length = _unpack_head(head)
        if op == _OP_FOOTER:
            return
        if op != _OP_CHUNK:
            f.seek(length, io.SEEK_CUR)
            continue
        body = f.read(length)
        if len(body) < length:
            return
        yield body


def identical_chunks(path: str | os.PathLike, other: str | os.PathLike) -> int:
    """How many leading Chunk records two log files have byte for byte the same (compressed, so not
    decompressed): the messages in them are the same messages, with the same times and sequence numbers
    (rig/log/mcap_writer.py makes a chunk's bytes from its messages alone). A file that cannot be opened
    has none."""
    try:
        with open(path, "rb") as a, open(other, "rb") as b:
            n = 0
            for x, y in zip(_chunk_bodies(a), _chunk_bodies(b), strict=False):
                if x != y:
                    break
                n += 1
            return n
    except OSError:
        return 0


def read_log(path: str | os.PathLike, *, validate: bool = False) -> LogData:
    """Read a whole log into memory (LogStream's loop, keeping everything). With validate, every message is
    checked against its channel schema (stored in the file) and the first violation raises LogError. A
    truncated file is read up to its last complete record; a file that is not an MCAP log at all raises
    LogError."""
    out = LogData(os.fspath(path))

    def derived(topic: str, t: int, data: bytes) -> None:
        out.derived.setdefault(topic, []).append((t, data))

    stream = LogStream(path, validate=validate, on_derived=derived)
    out.messages = list(stream)
    out.profile, out.library, out.metadata, out.attachments = (stream.profile, stream.library, stream.metadata,
                                                               stream.attachments)
    out.schemas, out.truncated, out.truncation, out.epoch_ns = (stream.schemas, stream.truncated,
                                                                stream.truncation, stream.epoch_ns)
    for topic in stream.derived_topics:
        out.derived.setdefault(topic, [])
    out.derived = {t: out.derived[t] for t in stream.derived_topics}
    out.derived_schemas = stream.derived_schemas
    out.messages.sort(key=lambda m: m.log_time)  # stable: equal times keep file order
    return out


class Records:
    """The MCAP records of a file's bytes in order, by mcap's own StreamReader (chunks opened, CRCs checked), up
    to the first incomplete or damaged record: for `rig recover`, which writes every record again as it is
    (schemas and channels included), and for the tests that read a log both ways. ``error`` is what
    ended the readable part, None when the data ended where a record did."""

    def __init__(self, raw: bytes):
        self._raw = raw
        self.error: Exception | None = None

    @property
    def stopped(self) -> str:
        """What ended the readable part, one line ('' when nothing did)."""
        e = self.error
        return "" if e is None else f"{type(e).__name__}: {e}" if str(e) else type(e).__name__

    def __iter__(self) -> Iterator[Any]:
        from mcap.stream_reader import StreamReader

        records = StreamReader(io.BytesIO(self._raw), validate_crcs=True).records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except Exception as e:  # noqa: BLE001 - EOF, a chunk cut in half (zstd, struct, CRC): end of data
                self.error = e
                return
            yield record
