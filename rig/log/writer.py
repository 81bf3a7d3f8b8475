"""Writing the run log: one MCAP file per run, JSON messages, a JSON Schema per channel (docs/log-format.md).

The writer is deterministic: it stamps messages with the time the caller gives (emulated time on the
emulated board), serialises JSON with sorted keys, registers every channel up front in a fixed order and
writes fixed header strings, so two runs with the same messages give byte-identical files. The MCAP records
are written by rig/log/mcap_writer.py (the file layout fixed there, not by an mcap release); the mcap library
reads them back (rig/log/reader.py).
"""

from __future__ import annotations

import os
from itertools import count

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
    encode_json_batch,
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
        # channel id -> the sequence numbers of its messages from 1 (ids run 1..n: index 0 unused)
        self._sequences = [count(1) for _ in range(len(self._channel_ids) + len(self._fx_ids) + 1)]
        self._topics = {cid: topic for topic, cid in self._channel_ids.items()}
        self._writer.add_metadata(META_TIME, {"epoch_ns": str(TIME_EPOCH_NS), "epoch_utc": TIME_EPOCH_UTC,
                                              "clock": "log_time = epoch_ns + the rig's clock (emulated time on "
                                                       "the emulated board, host time since the link opened on a "
                                                       "real one)"})
        # the qrobot channels that have Foxglove messages
        self._mirrored_ids = frozenset(self._channel_ids[t] for t in self._mirror.topics)
        self._add_messages = self._writer.add_messages
        self._pending = 0
        self._batch: list[tuple[int, int, dict]] = []   # (channel id, t_ns, message)
        self._given = 0   # messages given to ``message`` before the batch
        self.closed = False

    def message(self, topic: str, t_ns: int, data: dict) -> None:
        if self.validate:
            validate_message(topic, data)
        channel_id = self._channel_ids.get(topic)
        if channel_id is None:
            raise LogError(f"unknown log channel {topic}")
        batch = self._batch
        batch.append((channel_id, t_ns, data))
        if len(batch) >= BATCH_MESSAGES:
            self._write_batch()

    @property
    def message_count(self) -> int:
        """The rig's messages given to ``message`` so far (the Foxglove mirror's not counted)."""
        return self._given + len(self._batch)

    def _write_batch(self) -> None:
        """Encode the queued messages, derive their Foxglove messages and add them all to the MCAP file, as
        columns (McapWriter.add_messages). A message that cannot be encoded raises here, after the messages
        before it are written (as when each message was added at once)."""
        batch, self._batch = self._batch, []
        if not batch:
            return
        self._given += len(batch)
        channel_ids, t_ns, data = zip(*batch, strict=True)
        payloads, error = encode_json_batch(data)
        n = len(payloads)
        channel_ids, t_ns = channel_ids[:n], t_ns[:n]
        times = list(map(TIME_EPOCH_NS.__add__, t_ns))
        columns: tuple[list, list, list] = ([], [], [])  # channel ids, log times, payloads
        try:
            self._mirror_batch(columns, channel_ids, t_ns, data, times, payloads)
        finally:
            ids, times, payloads = columns
            sequences = list(map(next, map(self._sequences.__getitem__, ids)))
            self._add_messages(ids, sequences, times, times, payloads)
            self._pending += sum(map(len, payloads))
        if error is not None:
            raise error

    def _mirror_batch(self, columns: tuple[list, list, list], channel_ids, t_ns, data, times, payloads) -> None:
        """Fill the columns with the batch's messages, each mirrored one followed by its Foxglove messages.
        If deriving one fails, the columns end with that message (as when each was added at once)."""
        out_ids, out_times, out_payloads = columns
        done = 0  # the batch's messages copied to the columns so far
        i = -1    # the mirrored message being derived
        derive, topics, fx_ids, mirrored = self._mirror.derive, self._topics, self._fx_ids, self._mirrored_ids
        try:
            for i in [i for i, cid in enumerate(channel_ids) if cid in mirrored]:
                derived = derive(topics[channel_ids[i]], t_ns[i], data[i])
                if not derived:
                    continue
                out_ids += channel_ids[done:i + 1]
                out_times += times[done:i + 1]
                out_payloads += payloads[done:i + 1]
                done = i + 1
                t = times[i]
                for fx_topic, fx_payload in derived:
                    out_ids.append(fx_ids[fx_topic])
                    out_times.append(t)
                    out_payloads.append(fx_payload)
        except BaseException:  # a Ctrl-C or a signal too (rig/cli/signals.py): the log keeps what was given
            end = max(i + 1, done)
            raise
        else:
            end = len(payloads)
        finally:
            out_ids += channel_ids[done:end]
            out_times += times[done:end]
            out_payloads += payloads[done:end]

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
