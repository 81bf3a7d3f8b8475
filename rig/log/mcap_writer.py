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
from bisect import bisect_right
from collections.abc import Sequence
from itertools import accumulate, chain, repeat
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.opcode import Opcode

MAGIC = b"\x89MCAP0\r\n"
ZSTD_LEVEL = 3  # zstd's default level (higher levels: measured 6 % smaller logs, 30 % more writer CPU)
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_RECORD_HEAD = struct.Struct("<BQ")
# opcode, record length, channel id, sequence, log_time, publish_time: the fixed part of a Message record
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_HEAD_SIZE = _MESSAGE_HEAD.size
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
    they are made and kept end to end: a long run keeps bytes per chunk, not a Python object (with a dict of
    channel offsets) per chunk, which grew the soak's memory by ~400 bytes per episode (bench/soak.py). The
    bytes are kept zstd-compressed in blocks of INDEX_BLOCK: a ChunkIndex is ~200 bytes per chunk of about
    four episodes, 5-6 MB in the 10^6-step soak, and its records (the same channels, offsets that grow
    steadily) compress several times."""

    __slots__ = ("_blocks", "_tail", "count")

    def __init__(self) -> None:
        self._blocks: list[bytes] = []   # compressed, each of INDEX_BLOCK bytes or more
        self._tail = bytearray()         # the records since the last block
        self.count = 0

    def add(self, record: bytes) -> None:
        self._tail += record
        self.count += 1
        if len(self._tail) >= INDEX_BLOCK:
            # (a copy: the compressor's bytes object keeps the allocation of its bound, about the input's size)
            self._blocks.append(bytes(memoryview(_INDEX_COMPRESSOR.compress(bytes(self._tail)))))
            self._tail = bytearray()

    @property
    def data(self) -> bytes:
        """Every record, in order (what the summary writes)."""
        return b"".join([*map(_INDEX_DECOMPRESSOR.decompress, self._blocks), bytes(self._tail)])


INDEX_BLOCK = 16 * 1024
_INDEX_COMPRESSOR = zstandard.ZstdCompressor(level=3)   # (its frames carry their size: decompress needs it)
_INDEX_DECOMPRESSOR = zstandard.ZstdDecompressor()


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
        # The open chunk: its records, and each record's channel id, log time and offset in it (the
        # MessageIndex records, the time range and the message counts are made from these when it closes).
        self._buf = bytearray()
        self._chunk_channels: list[int] = []
        self._chunk_times: list[int] = []
        self._chunk_offsets: list[int] = []
        self._chunk_indexes = _IndexRecords()
        self._attachment_indexes = _IndexRecords()
        self._metadata_indexes = _IndexRecords()
        self._message_counts: dict[int, int] = {}
        self._registered: set[int] = set()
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
        if self._message_count or self._chunk_channels:
            raise ValueError("channels are registered before the first message")
        cid = len(self._channels) + 1
        rec = _record(Opcode.CHANNEL, _U16.pack(cid) + _U16.pack(schema_id) + _string(topic)
                      + _string(message_encoding) + _string_map(metadata or {}))
        self._channels.append(rec)
        self._message_counts[cid] = 0
        self._registered.add(cid)
        self._emit(rec)
        return cid

    # ---- messages (the hot path) ----
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        self.add_messages((channel_id,), (sequence,), (log_time,), (publish_time,), (data,))

    def add_messages(self, channel_ids: Sequence[int], sequences: Sequence[int], log_times: Sequence[int],
                     publish_times: Sequence[int], payloads: Sequence[bytes]) -> None:
        """add_message of each message, given as columns of the Message record's fields (the rig's log writer
        adds a batch of messages at a time). The records are packed with map() and joined in one go, and the
        chunk is cut where the per-message path cut it: right after the record that takes it past
        chunk_size (the offsets' running sum and a bisection find that record), so the bytes are the same."""
        if not self._registered.issuperset(channel_ids):
            bad = next(c for c in channel_ids if c not in self._registered)
            raise ValueError(f"message on unregistered channel id {bad}")
        n = len(payloads)
        sizes = list(map(len, payloads))
        heads = list(map(_pack_message_head, repeat(_OP_MESSAGE, n), map(_MESSAGE_FIXED.__add__, sizes),
                         channel_ids, sequences, log_times, publish_times))
        first = 0
        while first < n:
            buf = self._buf
            # offsets[k]: where record first+k starts in the chunk; offsets[k + 1]: where it ends
            offsets = list(accumulate(map(_MESSAGE_HEAD_SIZE.__add__, sizes[first:]), initial=len(buf)))
            past = bisect_right(offsets, self._chunk_size, 1)  # the first end past chunk_size (len: none)
            count = min(past, n - first)
            last = first + count
            self._chunk_channels += channel_ids[first:last]
            self._chunk_times += log_times[first:last]
            self._chunk_offsets += offsets[:count]
            buf += b"".join(chain.from_iterable(zip(heads[first:last], payloads[first:last], strict=True)))
            if past < len(offsets):
                self._close_chunk()
            first = last

    def _message_indexes(self, index_start: int) -> tuple[bytes, bytes]:
        """The open chunk's MessageIndex records (channel id order, each channel's messages in their order;
        the first at index_start in the file) and the ChunkIndex's map of their offsets (channel id u16,
        offset u64 each). Counts the chunk's messages per channel."""
        # the records' (log_time, offset) pairs grouped by channel (a stable sort keeps each channel's order),
        # then cut per channel: numpy's argsort and bincount (np.unique's first call costs ~8 ms of imports)
        channels = np.array(self._chunk_channels, dtype=np.uint16)
        order = np.argsort(channels, kind="stable")
        counts = np.bincount(channels).tolist()
        pairs = np.empty((len(order), 2), dtype="<u8")
        pairs[:, 0] = np.array(self._chunk_times, dtype=np.uint64)[order]
        pairs[:, 1] = np.array(self._chunk_offsets, dtype=np.uint64)[order]
        grouped = pairs.tobytes()
        index_offsets = bytearray()
        indexes = bytearray()
        first = 0
        for cid, n in enumerate(counts):
            if not n:
                continue
            entries = grouped[first:first + 16 * n]
            first += len(entries)
            self._message_counts[cid] += n
            index_offsets += _U16.pack(cid) + _U64.pack(index_start + len(indexes))
            indexes += _record(Opcode.MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(entries)) + entries)
        return bytes(indexes), bytes(index_offsets)

    def _close_chunk(self) -> None:
        if not self._chunk_channels:
            return
        records = bytes(self._buf)
        compressed = self._compressor.compress(records)
        chunk_offset = self._out.tell()
        start, end = min(self._chunk_times), max(self._chunk_times)
        body = (_U64.pack(start) + _U64.pack(end) + _U64.pack(len(records))
                + _U32.pack(zlib.crc32(records)) + _string("zstd") + _U64.pack(len(compressed)) + compressed)
        chunk_record = _record(Opcode.CHUNK, body)
        indexes, index_offsets = self._message_indexes(chunk_offset + len(chunk_record))
        self._emit(chunk_record + indexes)  # one write: the chunk and its indexes land together
        if self._message_count == 0:
            self._start, self._end = start, end
        else:
            self._start, self._end = min(self._start, start), max(self._end, end)
        self._message_count += len(self._chunk_channels)
        self._chunk_indexes.add(_record(Opcode.CHUNK_INDEX, _U64.pack(start) + _U64.pack(end)
                                        + _U64.pack(chunk_offset) + _U64.pack(len(chunk_record))
                                        + _U32.pack(len(index_offsets)) + index_offsets + _U64.pack(len(indexes))
                                        + _string("zstd") + _U64.pack(len(compressed)) + _U64.pack(len(records))))
        self._buf = bytearray()
        self._chunk_channels, self._chunk_times, self._chunk_offsets = [], [], []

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
