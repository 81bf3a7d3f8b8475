"""Writing the run log: one MCAP file per run, JSON messages, a JSON Schema per channel (docs/log-format.md).

The writer is deterministic: it stamps messages with the time the caller gives (emulated time on the
emulated board), serialises JSON with sorted keys, registers every channel up front in a fixed order and
writes fixed header strings, so two runs with the same messages give byte-identical files. The MCAP records
are written by rig/log/mcap_writer.py (the file layout fixed there, not by an mcap release); the mcap library
reads them back (rig/log/reader.py).
"""

from __future__ import annotations

import os

from rig.errors import LogError
from rig.log import channels as M
from rig.log.format import (
    ATTACHMENT_MEDIA_TYPE,
    BATCH_MESSAGES,
    CHANNELS,
    CHUNK_SIZE,
    EPISODE_FLUSH_BYTES,
    LIBRARY,
    MESSAGE_ENCODING,
    META_TIME,
    PROFILE,
    SCHEMA_ENCODING,
    TIME_EPOCH_NS,
    TIME_EPOCH_UTC,
    encode_json,
    log_record,
    schema,
    schema_text,
    validate_message,
)

# foxglove-sdk (the mirror, rig/log/foxglove_mirror.py) and the MCAP writer (zstandard) are imported where they
# are used: with jsonschema and mcap's reader they are a quarter of a second of every start-up.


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
        from rig.log.mcap_writer import McapWriter

        self._writer = McapWriter(self._file, profile=PROFILE, library=LIBRARY, chunk_size=chunk_size)
        self._channel_ids: dict[str, int] = {}
        schema_ids: dict[str, int] = {}
        for topic, name in CHANNELS.items():
            if name not in schema_ids:
                title = schema(name)["title"]
                schema_ids[name] = self._writer.add_schema(title, SCHEMA_ENCODING, schema_text(name).encode())
            self._channel_ids[topic] = self._writer.add_channel(topic, MESSAGE_ENCODING, schema_ids[name])
        # Foxglove's well-known channels, derived from the messages above (rig/log/foxglove_mirror.py)
        from rig.log import foxglove_mirror as FX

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
