"""A complete, indexed MCAP from a log whose writer died (`rig recover`, docs/log-format.md, "A killed run").
The file is read with the log reader's loop (rig/log/reader.py ``Records``) up to the first incomplete or
damaged record; everything before it goes through the rig's own MCAP writer (rig/log/mcap_writer.py, the
one every log of the rig is written with), which adds the chunk indexes, the summary and the footer, as the
mcap CLI's `recover` does.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from itertools import chain, count
from pathlib import Path

from rig import log as L
from rig.errors import UsageError
from rig.log.reader import Records
from rig.run.places import PARTIAL_SUFFIX
from rig.run.runfiles import first_free


class RecoverError(UsageError):
    """A file that cannot be recovered, or a place that cannot be written (one line)."""


@dataclass(frozen=True)
class Recovered:
    path: Path
    messages: int
    attachments: int
    metadata: int
    complete: bool  # the source had its footer: nothing was lost
    stopped_at: str  # what ended the readable part ('' when complete)


def default_output(partial: Path) -> Path:
    """LOG.mcap.partial -> LOG.mcap, or LOG.recovered[-N].mcap when that exists (never replaced)."""
    name = partial.name.removesuffix(PARTIAL_SUFFIX) if partial.name.endswith(PARTIAL_SUFFIX) else partial.name
    base = partial.with_name(name if name.endswith(".mcap") else name + ".mcap")
    return first_free(chain([base], (base.with_name(f"{base.stem}.recovered{'' if n == 1 else f'-{n}'}.mcap")
                                     for n in count(1))))


def recover(partial: Path, out: Path | None = None) -> Recovered:
    try:
        raw = partial.read_bytes()
    except OSError as e:
        raise RecoverError(f"{partial}: cannot read: {e.strerror}") from None
    out = out or default_output(partial)
    if out.exists():
        raise RecoverError(f"--out {out}: exists (recover never replaces a file)")
    # mcap's records and the writer are imported here: every `rig` command imports this module (rig/cli/)
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema

    header: Header | None = None
    body: list = []
    complete = False
    records = Records(raw)
    for record in records:
        if isinstance(record, Header):
            header = record
        elif isinstance(record, Footer):
            complete = True
        elif isinstance(record, Schema | Channel | Message | Metadata | Attachment):
            body.append(record)
    if header is None:
        raise RecoverError(f"{partial}: not an MCAP log (no header: {records.stopped or 'empty'})")
    tmp = out.with_name(out.name + ".tmp")
    try:
        with open(tmp, "xb") as f:
            counts = _write(f, header, body, partial)
        os.replace(tmp, out)
    except FileExistsError:
        raise RecoverError(f"--out {out}: {tmp} exists (another recovery running?)") from None
    except OSError as e:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise RecoverError(f"--out {out}: cannot write: {e.strerror or e}") from None
    except RecoverError:
        tmp.unlink(missing_ok=True)
        raise
    return Recovered(out, *counts, complete, records.stopped)


def _write(f, header, body: list, partial: Path) -> tuple[int, int, int]:
    """The records of ``body`` as a complete MCAP file: (messages, attachments, metadata records) written.
    The schemas and channels go first (the writer registers them before any message), in their order."""
    from mcap.records import Attachment, Channel, Message, Metadata, Schema

    from rig.log.mcap_writer import McapWriter

    w = McapWriter(f, profile=header.profile, library=header.library, chunk_size=L.CHUNK_SIZE)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    for r in body:
        if isinstance(r, Schema) and r.id not in schema_ids:
            schema_ids[r.id] = w.add_schema(r.name, r.encoding, bytes(r.data))
        elif isinstance(r, Channel) and r.id not in channel_ids:
            channel_ids[r.id] = w.add_channel(r.topic, r.message_encoding, schema_ids.get(r.schema_id, 0),
                                              dict(r.metadata))
    n_msg = n_att = n_meta = 0
    columns: tuple[list, list, list, list, list] = ([], [], [], [], [])  # the messages since the last other record

    def add_messages() -> None:
        w.add_messages(*columns)
        for column in columns:
            column.clear()

    for r in body:
        if isinstance(r, Message):
            if r.channel_id not in channel_ids:
                raise RecoverError(f"{partial}: message on unknown channel id {r.channel_id}")
            for column, value in zip(columns, (channel_ids[r.channel_id], r.sequence, r.log_time, r.publish_time,
                                               bytes(r.data)), strict=True):
                column.append(value)
            n_msg += 1
            if len(columns[0]) >= L.BATCH_MESSAGES:
                add_messages()
            continue
        add_messages()
        if isinstance(r, Metadata):
            w.add_metadata(r.name, dict(r.metadata))
            n_meta += 1
        elif isinstance(r, Attachment):
            w.add_attachment(r.name, r.media_type, bytes(r.data), log_time=r.log_time, create_time=r.create_time)
            n_att += 1
    add_messages()
    w.finish()
    return n_msg, n_att, n_meta
