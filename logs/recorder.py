"""MCAP recorder for JSON messages (schema encoding ``jsonschema``).

The recorder never reads a clock: every message carries the log time it is given (mission
time in ns for this project). Channels are registered on first use of a topic, with the
schema registered for that topic's schema name.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import TracebackType
from typing import IO

from mcap.writer import CompressionType, Writer

from logs.errors import LogError

PROFILE = ""  # no ROS profile: plain JSON
# one encoder for every message (json.dumps would build one a call)
_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


class _Interrupt:
    """An interrupt that arrived while a record was half written: an MCAP chunk cut in the
    middle of a record is a corrupt file, so it is raised once the record is whole."""

    writing = False
    pending = False


def interrupt(signum: int, frame: object) -> None:
    """A SIGINT / SIGTERM handler for a process that records: KeyboardInterrupt now, or,
    in the middle of a write, as soon as that write is done."""
    if _Interrupt.writing:
        _Interrupt.pending = True
    else:
        raise KeyboardInterrupt


def _interrupted() -> None:
    _Interrupt.writing = False
    if _Interrupt.pending:
        _Interrupt.pending = False
        raise KeyboardInterrupt


class Recorder:
    """``with Recorder(path) as rec: rec.write(topic, schema, t_ns, message)``.

    ``schemas`` maps a schema name to its JSON Schema (a dict); topics name the schema
    they use when first written. ``close()`` is safe to call twice.
    """

    def __init__(self, path: str | Path, chunk_size: int = 1 << 20,
                 compression: CompressionType = CompressionType.ZSTD,
                 hold_errors: bool = False) -> None:
        self.path = str(path)
        # a write that fails (disk full, file too large, I/O error) raises LogError; with
        # ``hold_errors`` it is kept in ``failed`` instead and every later write is dropped,
        # so a flight can land its vehicles and print its summary before it reports it
        self.hold_errors = hold_errors
        self.failed: LogError | None = None
        try:
            self._file: IO[bytes] = open(path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise LogError(self.path, f"cannot write: {exc.strerror or exc}") from None
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile=PROFILE, library="phantom-track")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._closed = False
        self.count = 0

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def channel(self, topic: str, schema_name: str, schema: dict) -> int:
        """The channel id of ``topic``, registering schema and channel on first use."""
        cid = self._channels.get(topic)
        if cid is None:
            sid = self._schemas.get(schema_name)
            if sid is None:
                sid = self._writer.register_schema(
                    schema_name, "jsonschema", json.dumps(schema).encode())
                self._schemas[schema_name] = sid
            cid = self._writer.register_channel(topic, "json", sid)
            self._channels[topic] = cid
        return cid

    def _fail(self, exc: OSError) -> None:
        self.failed = LogError(self.path, f"write failed: {exc.strerror or exc}")
        if not self.hold_errors:
            raise self.failed from None

    def write(self, topic: str, schema_name: str, schema: dict, log_time_ns: int,
              message: dict) -> None:
        if log_time_ns < 0:
            raise ValueError(f"{topic}: log time {log_time_ns} ns is before the log's start")
        if self.failed is not None:
            return
        data = _encode(message).encode()
        _Interrupt.writing = True
        try:
            cid = self.channel(topic, schema_name, schema)
            self._writer.add_message(cid, log_time_ns, data, log_time_ns)
        except OSError as exc:
            self._fail(exc)
            return
        finally:
            _interrupted()
        self.count += 1

    def flush(self) -> None:
        """Close the open chunk and push it to the file (bounds what a crash can lose)."""
        if self.failed is not None:
            return
        _Interrupt.writing = True
        try:
            self._writer.flush()
            self._file.flush()
        except OSError as exc:
            self._fail(exc)
        finally:
            _interrupted()

    def close(self) -> None:
        """Finish the file (summary and footer). After a failed write the file is closed
        as it is: readable up to its last whole chunk."""
        if self._closed:
            return
        self._closed = True
        _Interrupt.writing = True  # a second Ctrl-C does not cut the summary short
        try:
            if self.failed is None:
                self._writer.finish()
        except OSError as exc:
            self._fail(exc)
        finally:
            try:
                self._file.close()
            except OSError as exc:  # the last buffered bytes did not fit either
                if self.failed is None:
                    self._fail(exc)
            finally:
                _Interrupt.writing = _Interrupt.pending = False
