"""The rig's own MCAP writer: the records of the MCAP specification (https://mcap.dev/spec), nothing else.

Why not ``mcap.writer.Writer``: its per-message path (a ``Message`` object, five small writes with a seek
back for the length, a statistics update) costs about twice the JSON encoding of the message, and it cannot
be made faster through its public API; the bytes it writes are also its own choice and may change with an
mcap release, which would silently change every log. This writer packs each Message record with one
``struct.pack`` into the open chunk and fixes the file layout here, so the log's bytes depend only on the
messages and on zstd. It is checked against the mcap library's readers (the stream reader with CRCs, the
indexed reader with the summary) and against @mcap/core's indexed reader in Node
(tests/rig/log/test_mcap_writer.py).

Layout: magic, Header, the Schema and Channel records (outside any chunk: a truncated file still names its
channels), then Chunks (zstd, records = Message records) each followed by one MessageIndex per channel
that has messages in it (channel id order), Metadata and Attachment records between chunks (the open chunk
is closed first), DataEnd (with the data section's CRC-32), the summary (Schemas, Channels, Statistics,
ChunkIndexes, AttachmentIndexes, MetadataIndexes, then the SummaryOffsets of those groups), Footer (with
the summary CRC), magic.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterable
from typing import BinaryIO

import zstandard
from mcap.opcode import Opcode

MAGIC = b"\x89MCAP0\r\n"
ZSTD_LEVEL = 3  # zstd's default level (higher levels: measured 6 % smaller logs, 30 % more writer CPU)
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD_HEAD = struct.Struct("<BQ")
# opcode, record length, channel id, sequence, log_time, publish_time: the fixed part of a Message record
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIXED = _MESSAGE_HEAD.size - _RECORD_HEAD.size
_OP_MESSAGE = int(Opcode.MESSAGE)
_pack_message_head = _MESSAGE_HEAD.pack


def _string(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _string_map(m: dict[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in m.items())
    return _U32.pack(len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEAD.pack(opcode, len(body)) + body


class _IndexRecords:
    """The summary's index records of one kind (ChunkIndex, AttachmentIndex, MetadataIndex), encoded as
    they are made and kept end to end in one buffer: a long run keeps a few hundred bytes per chunk, not a
    Python object (with a dict of channel offsets) per chunk, which grew the soak's memory by ~400 bytes per
    episode (bench/soak.py)."""

    __slots__ = ("data", "count")

    def __init__(self) -> None:
        self.data = bytearray()
        self.count = 0

    def add(self, record: bytes) -> None:
        self.data += record
        self.count += 1


class McapWriter:
    """Writes one MCAP file to a binary stream with ``write`` and ``tell`` (not closed here).

    Schemas and channels are registered before the first message (``add_schema``, ``add_channel`` return
    the ids 1, 2, ...). A chunk closes when its records pass ``chunk_size`` bytes, on ``flush`` and before a
    metadata or attachment record; every record is written to the stream as soon as it is complete.
    """

    def __init__(self, stream: BinaryIO, *, profile: str, library: str, chunk_size: int = 256 * 1024):
        self._out = stream
        self._chunk_size = chunk_size
        self._crc = 0  # CRC-32 of the data section so far
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        # The open chunk: its records, and per channel [log_time, offset, log_time, offset, ...] (the
        # MessageIndex); its time range and message count are taken from these when it closes, not kept per
        # message.
        self._buf = bytearray()
        self._index: dict[int, list[int]] = {}
        self._chunk_indexes = _IndexRecords()
        self._attachment_indexes = _IndexRecords()
        self._metadata_indexes = _IndexRecords()
        self._message_counts: dict[int, int] = {}
        self._message_count = 0
        self._start = 0
        self._end = 0
        self._compressor = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._finished = False
        self._emit(MAGIC)
        self._emit(_record(Opcode.HEADER, _string(profile) + _string(library)))

    def _emit(self, data: bytes) -> None:
        self._crc = zlib.crc32(data, self._crc)
        self._out.write(data)

    # ---- registration ----
    def add_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        rec = _record(Opcode.SCHEMA, _U16.pack(sid) + _string(name) + _string(encoding) + _U32.pack(len(data)) + data)
        self._schemas.append(rec)
        self._emit(rec)
        return sid

    def add_channel(self, topic: str, message_encoding: str, schema_id: int,
                    metadata: dict[str, str] | None = None) -> int:
        if self._message_count or self._index:
            raise ValueError("channels are registered before the first message")
        cid = len(self._channels) + 1
        rec = _record(Opcode.CHANNEL, _U16.pack(cid) + _U16.pack(schema_id) + _string(topic)
                      + _string(message_encoding) + _string_map(metadata or {}))
        self._channels.append(rec)
        self._message_counts[cid] = 0
        self._emit(rec)
        return cid

    # ---- messages (the hot path) ----
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        self.add_messages(((channel_id, sequence, log_time, publish_time, data),))

    def add_messages(self, messages: Iterable[tuple[int, int, int, int, bytes]]) -> None:
        """add_message of each (channel id, sequence, log time, publish time, data) (the Message record's
        fields in its order), in one call: the rig's log writer adds a batch of messages at a time."""
        buf, chunk_index, chunk_size = self._buf, self._index, self._chunk_size
        for channel_id, sequence, log_time, publish_time, data in messages:
            index = chunk_index.get(channel_id)
            if index is None:  # the channel's first message in this chunk
                if channel_id not in self._message_counts:
                    raise ValueError(f"message on unregistered channel id {channel_id}")
                index = chunk_index[channel_id] = []
            index += (log_time, len(buf))
            buf += _pack_message_head(_OP_MESSAGE, _MESSAGE_FIXED + len(data), channel_id, sequence, log_time,
                                      publish_time)
            buf += data
            if len(buf) > chunk_size:
                self._close_chunk()
                buf, chunk_index = self._buf, self._index

    def _close_chunk(self) -> None:
        chunk_index = self._index
        if not chunk_index:
            return
        records = bytes(self._buf)
        start = min(min(entries[0::2]) for entries in chunk_index.values())
        end = max(max(entries[0::2]) for entries in chunk_index.values())
        compressed = self._compressor.compress(records)
        body = (_U64.pack(start) + _U64.pack(end) + _U64.pack(len(records))
                + _U32.pack(zlib.crc32(records)) + _string("zstd") + _U64.pack(len(compressed)) + compressed)
        chunk_offset = self._out.tell()
        chunk_record = _record(Opcode.CHUNK, body)
        index_offsets = bytearray()  # (channel id u16, offset u64) per MessageIndex: the ChunkIndex's map
        indexes = bytearray()
        index_start = chunk_offset + len(chunk_record)
        messages = 0
        for cid in sorted(chunk_index):
            entries = chunk_index[cid]
            count = len(entries) // 2
            messages += count
            self._message_counts[cid] += count
            index_offsets += _U16.pack(cid) + _U64.pack(index_start + len(indexes))
            pairs = struct.pack(f"<{len(entries)}Q", *entries)
            indexes += _record(Opcode.MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(pairs)) + pairs)
        self._emit(chunk_record + indexes)  # one write: the chunk and its indexes land together
        if self._message_count == 0:
            self._start, self._end = start, end
        else:
            self._start, self._end = min(self._start, start), max(self._end, end)
        self._message_count += messages
        self._chunk_indexes.add(_record(Opcode.CHUNK_INDEX, _U64.pack(start) + _U64.pack(end)
                                        + _U64.pack(chunk_offset) + _U64.pack(len(chunk_record))
                                        + _U32.pack(len(index_offsets)) + index_offsets + _U64.pack(len(indexes))
                                        + _string("zstd") + _U64.pack(len(compressed)) + _U64.pack(len(records))))
        self._buf = bytearray()
        self._index = {}

    def flush(self) -> None:
        """Close the open chunk (it is then in the stream)."""
        self._close_chunk()

    # ---- records outside chunks ----
    def add_metadata(self, name: str, metadata: dict[str, str]) -> None:
        self._close_chunk()
        offset = self._out.tell()
        rec = _record(Opcode.METADATA, _string(name) + _string_map(metadata))
        self._emit(rec)
        self._metadata_indexes.add(_record(Opcode.METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(rec))
                                           + _string(name)))

    def add_attachment(self, name: str, media_type: str, data: bytes, log_time: int, create_time: int) -> None:
        self._close_chunk()
        offset = self._out.tell()
        fields = (_U64.pack(log_time) + _U64.pack(create_time) + _string(name) + _string(media_type)
                  + _U64.pack(len(data)) + data)
        rec = _record(Opcode.ATTACHMENT, fields + _U32.pack(zlib.crc32(fields)))
        self._emit(rec)
        self._attachment_indexes.add(_record(
            Opcode.ATTACHMENT_INDEX, _U64.pack(offset) + _U64.pack(len(rec)) + _U64.pack(log_time)
            + _U64.pack(create_time) + _U64.pack(len(data)) + _string(name) + _string(media_type)))

    # ---- the end ----
    def finish(self) -> None:
        if self._finished:
            return
        self._finished = True
        self._close_chunk()
        self._emit(_record(Opcode.DATA_END, _U32.pack(self._crc)))
        summary_start = self._out.tell()
        summary = bytearray()
        offsets = bytearray()

        def group(opcode: int, records: bytes | bytearray) -> None:
            if not records:
                return
            start = len(summary)
            summary.extend(records)
            offsets.extend(_record(Opcode.SUMMARY_OFFSET, bytes((opcode,)) + _U64.pack(summary_start + start)
                                   + _U64.pack(len(summary) - start)))

        counts = b"".join(_U16.pack(cid) + _U64.pack(n) for cid, n in sorted(self._message_counts.items()) if n)
        statistics = _record(Opcode.STATISTICS, _U64.pack(self._message_count) + _U16.pack(len(self._schemas))
                             + _U32.pack(len(self._channels)) + _U32.pack(self._attachment_indexes.count)
                             + _U32.pack(self._metadata_indexes.count) + _U32.pack(self._chunk_indexes.count)
                             + _U64.pack(self._start) + _U64.pack(self._end) + _U32.pack(len(counts)) + counts)
        group(Opcode.SCHEMA, b"".join(self._schemas))
        group(Opcode.CHANNEL, b"".join(self._channels))
        group(Opcode.STATISTICS, statistics)
        group(Opcode.CHUNK_INDEX, self._chunk_indexes.data)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes.data)
        group(Opcode.METADATA_INDEX, self._metadata_indexes.data)
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = _RECORD_HEAD.pack(Opcode.FOOTER, 8 + 8 + 4) + _U64.pack(summary_start) \
            + _U64.pack(summary_offset_start)
        summary_crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._out.write(bytes(summary) + footer_head + _U32.pack(summary_crc) + MAGIC)
