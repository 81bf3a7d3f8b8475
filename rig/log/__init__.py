"""The run log (docs/log-format.md): its format and channels, the writer, the reader, the Foxglove mirror and
``rig recover``'s repair of a killed run's log.

The names most callers need are here, one import for a whole run log (``from rig import log as L``); each
is defined once in its module: format.py (schemas, JSON, header strings, metadata names), writer.py
(LogWriter, NullLog), reader.py (read_log, LogData), channels.py (the topics), mcap_writer.py (the MCAP
records), foxglove_mirror.py, recover.py.
"""

from rig.errors import LogError
from rig.log.format import (
    ATTACHMENT_MEDIA_TYPE,
    BATCH_MESSAGES,
    CHANNELS,
    CHUNK_SIZE,
    EPISODE_FLUSH_BYTES,
    LIBRARY,
    LOG_DEBUG,
    LOG_ERROR,
    LOG_FATAL,
    LOG_FORMAT_VERSION,
    LOG_INFO,
    LOG_WARNING,
    MESSAGE_ENCODING,
    META_FIRMWARE,
    META_RUN,
    META_SCENARIO,
    META_TIME,
    META_VERSIONS,
    PROFILE,
    SCHEMA_DIR,
    SCHEMA_ENCODING,
    TIME_EPOCH_NS,
    TIME_EPOCH_UTC,
    decode_json,
    encode_json,
    log_record,
    schema,
    schema_text,
    seconds_to_ns,
    validate_message,
)
from rig.log.reader import LogAttachment, LogData, LogMessage, LogStream, identical_chunks, read_log
from rig.log.writer import LogWriter, NullLog

__all__ = [
    "ATTACHMENT_MEDIA_TYPE", "BATCH_MESSAGES", "CHANNELS", "CHUNK_SIZE", "EPISODE_FLUSH_BYTES", "LIBRARY",
    "LOG_DEBUG", "LOG_ERROR", "LOG_FATAL", "LOG_FORMAT_VERSION", "LOG_INFO", "LOG_WARNING", "MESSAGE_ENCODING",
    "META_FIRMWARE", "META_RUN", "META_SCENARIO", "META_TIME", "META_VERSIONS", "PROFILE", "SCHEMA_DIR",
    "SCHEMA_ENCODING", "TIME_EPOCH_NS", "TIME_EPOCH_UTC", "LogAttachment", "LogData", "LogError", "LogMessage",
    "LogStream", "LogWriter", "NullLog", "decode_json", "encode_json", "identical_chunks", "log_record", "read_log",
    "schema", "schema_text",
    "seconds_to_ns", "validate_message",
]
