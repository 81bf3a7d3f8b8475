"""Reading a run log back (docs/log-format.md): record by record, so a log whose writer was killed still
yields everything up to the last complete chunk (``LogData.truncated`` says so).
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from rig.errors import LogError
from rig.log.format import MESSAGE_ENCODING, META_TIME, SCHEMA_ENCODING, decode_json

if TYPE_CHECKING:
    from mcap.records import Schema


class Records:
    """The MCAP records of a file's bytes in order (chunks opened, CRCs checked), up to the first incomplete or
    damaged record: the one read loop of the log's readers (read_log, rig recover). ``error`` is what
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


def read_log(path: str | os.PathLike, *, validate: bool = False) -> LogData:
    """Read a whole log. With validate, every message is checked against its channel schema (stored in the
    file) and the first violation raises LogError. A truncated file is read up to its last complete
    record; a file that is not an MCAP log at all raises LogError."""
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema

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
    records = Records(raw)
    for record in records:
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
    if records.error is not None:
        if not out.library and not out.profile and not schemas:
            raise LogError(f"{path}: not an MCAP log ({type(records.error).__name__}: {records.error})")
        out.truncated = True
        out.truncation = records.stopped
    if not seen_footer and not out.truncated:
        out.truncated = True
        out.truncation = "no footer"
    out.messages.sort(key=lambda m: m.log_time)  # stable: equal times keep file order
    return out
