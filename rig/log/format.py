"""The run log's format: its channels' schemas, the JSON of its messages, its fixed header strings and
metadata names (docs/log-format.md). The writer (rig/log/writer.py) and the reader (rig/log/reader.py) share
them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import cache, partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import orjson

from rig.errors import LogError
from rig.log import channels as M

if TYPE_CHECKING:
    import jsonschema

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

# topic -> schema file (rig/log/schemas/<name>.json), from rig/log/channels.py. The order fixes the channel ids.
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


@cache
def schema_text(name: str) -> str:
    return (SCHEMA_DIR / f"{name}.json").read_text()


@cache
def schema(name: str) -> dict:
    return json.loads(schema_text(name))


def _first_error(validator: jsonschema.protocols.Validator, data: Any) -> str | None:
    """jsonschema's most relevant error (best_match) as "field: message", or None."""
    import jsonschema

    err = jsonschema.exceptions.best_match(validator.iter_errors(data))
    if err is None:
        return None
    where = "/".join(str(p) for p in err.absolute_path) or "(message)"
    return f"{where}: {err.message}"


class SchemaChecker:
    """One channel schema's check, built once: the compiled expression (rig/log/schema_check.py) answers for
    the valid messages, jsonschema's validator names the first error of the others. The validator (and
    jsonschema's import, a sixth of `rig check`'s start-up) waits for the first message the expression does
    not pass, or is built at once for a schema the compiler does not know."""

    def __init__(self, s: dict):
        from rig.log.schema_check import compile_schema

        self._schema = s
        self._validator: jsonschema.protocols.Validator | None = None
        self.fast = compile_schema(s)  # None: a schema the compiler does not know (jsonschema alone)
        if self.fast is None:
            self.validator()

    def validator(self) -> jsonschema.protocols.Validator:
        """jsonschema's validator of the schema (the schema itself checked against its metaschema first)."""
        if self._validator is None:
            import jsonschema

            cls = jsonschema.validators.validator_for(self._schema)
            cls.check_schema(self._schema)
            self._validator = cls(self._schema)
        return self._validator

    def error(self, data: Any) -> str | None:
        """None for a valid message, else "field: what is wrong" (jsonschema's words)."""
        fast = self.fast
        if fast is not None:
            try:
                if fast(data):
                    return None
            except Exception:  # noqa: BLE001, S110 - an instance the expression did not expect: jsonschema judges it
                pass
        return _first_error(self.validator(), data)


@cache
def _checker(name: str) -> SchemaChecker:
    return SchemaChecker(schema(name))


def validate_message(topic: str, data: Any) -> None:
    """Raise LogError naming the topic and the first schema violation."""
    if topic not in CHANNELS:
        raise LogError(f"unknown log channel {topic}")
    err = _checker(CHANNELS[topic]).error(data)
    if err is not None:
        raise LogError(f"{topic}: {err}")


# The log's JSON is the json module's with these options: the bytes of every message are defined by it.
_ENCODE = json.JSONEncoder(sort_keys=True, separators=(",", ":"), allow_nan=False).encode  # built once
# orjson writes the same bytes about 5x faster (sorted keys, no spaces, shortest round-trip floats) except
# in five cases, each of which shows in its output, so encode_json falls back to the json module for them:
# a non-ASCII character (orjson writes UTF-8, json a \u escape), DEL (json escapes it), a float under 1e-4
# (json `1e-05`, orjson `0.00001` or `1e-5`: the output then holds `0.0000` or `e-`), NaN or infinity (json
# raises, orjson writes null) and what it cannot encode at all (TypeError: an int past 64 bits, a non-str
# key, ...). A string holding `e-`, `null` or `0.0000` only takes the slower path. tests/rig/log/test_rig_log.py
# checks encode_json against _ENCODE on generated data of every JSON type.
_ORJSON_OPTIONS = orjson.OPT_SORT_KEYS | orjson.OPT_PASSTHROUGH_DATACLASS | orjson.OPT_PASSTHROUGH_DATETIME
_DUMPS = orjson.dumps
_DEL, _MINUS, _POINT = 0x7F, ord("-"), ord(".")


def _needs_json_module(out: bytes) -> bool:
    """Whether orjson's output shows one of the five cases above (then the json module encodes it)."""
    # (a one-byte `in` is a memchr: only an output holding the '-' or the '.' of a small float is searched
    # for `e-` or `0.0000`)
    return (not out.isascii() or _DEL in out or out.find(b"null") >= 0 or (_MINUS in out and out.find(b"e-") >= 0)
            or (_POINT in out and out.find(b"0.0000") >= 0))


def encode_json(data: Any) -> bytes:
    """The message as the log stores it: ``json`` with sorted keys, no spaces, ASCII only, no NaN."""
    try:
        out = _DUMPS(data, option=_ORJSON_OPTIONS)
    except TypeError:
        return _ENCODE(data).encode()
    return _ENCODE(data).encode() if _needs_json_module(out) else out


_DUMPS_SORTED = partial(_DUMPS, option=_ORJSON_OPTIONS)


def encode_json_batch(messages: Sequence[Any]) -> tuple[list[bytes], Exception | None]:
    """encode_json of each message, and the error of the first that cannot be encoded (the list then holds
    the messages before it; None: all encoded). The five cases' marks are looked for once in the batch's
    joined output, not message by message: a mark in a message is one in the joined bytes, so a batch without
    any is exactly orjson's output; in one with a mark (perhaps made by two messages side by side) each
    message is checked on its own and only those that show one are encoded again."""
    try:
        out = list(map(_DUMPS_SORTED, messages))
    except TypeError:
        out = None
    else:
        if not _needs_json_module(b"".join(out)):
            return out, None
    payloads: list[bytes] = []
    for i, data in enumerate(messages):
        try:
            payloads.append(encode_json(data) if out is None or _needs_json_module(out[i]) else out[i])
        except Exception as e:  # noqa: BLE001 - the caller writes the messages before it, then raises it
            return payloads, e
    return payloads, None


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
    tests/rig/log/test_rig_log.py checks it against json.loads on generated data of every JSON type."""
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
