"""`rig recover LOG.partial [--out LOG.mcap]`: a complete, indexed MCAP from a log whose writer died
(docs/log-format.md, "A killed run"). The file is read record by record with mcap's StreamReader up to the
first incomplete or damaged record; everything before it goes through mcap's Writer, which adds the chunk
indexes, the summary and the footer, as the mcap CLI's `recover` does.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from itertools import chain, count
from pathlib import Path

from rig import log as L
from rig.errors import UsageError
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
    # mcap's reader and writer are imported here: every `rig` command imports this module (rig/cli/__init__.py)
    from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, Writer

    records = StreamReader(io.BytesIO(raw), validate_crcs=True).records
    header: Header | None = None
    body: list = []
    complete, stopped = False, ""
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except Exception as e:  # noqa: BLE001 - EOF, half a chunk (zstd, struct, CRC): the end of the data
            stopped = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
            break
        if isinstance(record, Header):
            header = record
        elif isinstance(record, Footer):
            complete = True
        elif isinstance(record, Schema | Channel | Message | Metadata | Attachment):
            body.append(record)
    if header is None:
        raise RecoverError(f"{partial}: not an MCAP log (no header: {stopped or 'empty'})")
    tmp = out.with_name(out.name + ".tmp")
    try:
        n_msg = n_att = n_meta = 0
        with open(tmp, "xb") as f:
            w = Writer(f, chunk_size=L.CHUNK_SIZE, compression=CompressionType.ZSTD)
            w.start(profile=header.profile, library=header.library)
            schema_ids: dict[int, int] = {}
            channel_ids: dict[int, int] = {}
            for r in body:
                if isinstance(r, Schema):
                    if r.id not in schema_ids:
                        schema_ids[r.id] = w.register_schema(r.name, r.encoding, r.data)
                elif isinstance(r, Channel):
                    if r.id not in channel_ids:
                        channel_ids[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                               schema_ids.get(r.schema_id, 0), dict(r.metadata))
                elif isinstance(r, Message):
                    if r.channel_id not in channel_ids:
                        raise RecoverError(f"{partial}: message on unknown channel id {r.channel_id}")
                    w.add_message(channel_ids[r.channel_id], log_time=r.log_time, data=r.data,
                                  publish_time=r.publish_time, sequence=r.sequence)
                    n_msg += 1
                elif isinstance(r, Metadata):
                    w.add_metadata(r.name, dict(r.metadata))
                    n_meta += 1
                elif isinstance(r, Attachment):
                    w.add_attachment(create_time=r.create_time, log_time=r.log_time, name=r.name,
                                     media_type=r.media_type, data=r.data)
                    n_att += 1
            w.finish()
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
    return Recovered(out, n_msg, n_att, n_meta, complete, stopped)
