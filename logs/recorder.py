"""The MCAP recorder: Foxglove's SDK writes the file (its MCAP writer is Rust: about 2 us a
message, where the pure-Python writer took 10), this module gives it the messages.

Three kinds of channel, each self-describing (its schema is in the file):

- protobuf of this project's own types (:mod:`logs.codec`): the high-rate topics;
- Foxglove's well-known types (``foxglove.LocationFix``, ``SceneUpdate``, ``Log``,
  ``FrameTransform``), protobuf, as the SDK encodes them;
- JSON (schema encoding ``jsonschema``) for what is written a few times a second or less.

The recorder never reads a clock: every message carries the log time it is given (mission
time in ns for this project).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from types import TracebackType
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from logs.codec import Codec
from logs.errors import LogError

PROFILE = ""  # no ROS profile
# bytes a chunk holds before the writer closes it (a flight's flushes close it sooner):
# the SDK writes a message index a channel a chunk, and a team of 1,024 has 9,000
# channels; at 1 MiB a 1,024-vehicle flight's chunks held a third of a flush interval, and
# the writer took 3.4 us a message, at 4 MiB 2.8 (and the file is 6 % smaller)
CHUNK_SIZE = 4 << 20
# one encoder for every message (json.dumps would build one a call)
_encode = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode
# the SDK reports a failed write once per message on its logger; the recorder reports it
# once, as one line, from the OSError it saw
_sdk_log = logging.getLogger("foxglove")
_sdk_log.addHandler(logging.NullHandler())
_sdk_log.propagate = False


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


class _File:
    """The file the SDK writes through: it keeps the first OSError (the SDK's own error
    names no cause), and knows its own position. The SDK asks for it before every record
    it writes outside a chunk (a message index: one per channel per chunk, thousands a
    second for a large team); a buffered file answers that by flushing its buffer and
    asking the system."""

    def __init__(self, path: str) -> None:
        self.f = open(path, "wb", buffering=1 << 16)  # noqa: SIM115 - closed in Recorder.close()
        self.error: OSError | None = None
        self.pos = 0

    def write(self, data: bytes) -> int:
        try:
            n = self.f.write(data)
        except OSError as exc:
            self.error = self.error or exc
            raise
        self.pos += n
        return n

    def seek(self, offset: int, whence: int = 0) -> int:
        if whence == 1 and offset == 0:
            return self.pos  # where the next write goes
        self.pos = self.f.seek(offset, whence)
        return self.pos

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        try:
            self.f.flush()
        except OSError as exc:
            self.error = self.error or exc
            raise


class Recorder:
    """``with Recorder(path) as rec: rec.write(topic, schema, t_ns, message)``.

    ``write`` takes a dict (a JSON channel, its JSON Schema a dict), ``write_proto`` the
    bytes a :class:`~logs.codec.Codec` encoded, ``write_foxglove`` one of the SDK's
    ``foxglove.messages``. A topic's channel is made on its first message. ``close()`` is
    safe to call twice.
    """

    def __init__(self, path: str | Path, chunk_size: int = CHUNK_SIZE,
                 compress: bool = True, hold_errors: bool = False) -> None:
        self.path = str(path)
        # a write that fails (disk full, file too large, I/O error) raises LogError; with
        # ``hold_errors`` it is kept in ``failed`` instead and every later write is dropped,
        # so a flight can land its vehicles and print its summary before it reports it
        self.hold_errors = hold_errors
        self.failed: LogError | None = None
        try:
            self._file = _File(self.path)
        except OSError as exc:
            raise LogError(self.path, f"cannot write: {exc.strerror or exc}") from None
        self._context = foxglove.Context()
        options = MCAPWriteOptions(
            compression=MCAPCompression.Zstd if compress else None, profile=PROFILE,
            chunk_size=chunk_size, compression_threads=0)
        self._writer = foxglove.open_mcap(self._file, context=self._context,  # type: ignore
                                          writer_options=options)
        self._channels: dict[str, Any] = {}
        self._logs: dict[str, Any] = {}  # topic -> its channel's log(payload, log_time_ns)
        self._closed = False
        self.count = 0

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- channels --------------------------------------------------------------------------
    def _json_channel(self, topic: str, schema_name: str, schema: dict) -> Any:
        ch = self._channels[topic] = foxglove.Channel(
            topic, message_encoding="json", context=self._context,
            schema=foxglove.Schema(name=schema_name, encoding="jsonschema",
                                   data=json.dumps(schema).encode()))
        return ch.base.log  # bytes, straight to the SDK's writer

    def _proto_channel(self, topic: str, codec: Codec) -> Any:
        ch = self._channels[topic] = foxglove.Channel(
            topic, message_encoding="protobuf", context=self._context,
            schema=foxglove.Schema(name=codec.name, encoding="protobuf", data=codec.schema))
        return ch.base.log

    def _foxglove_channel(self, topic: str, kind: type) -> Any:
        ch = self._channels[topic] = kind(topic, context=self._context)
        return lambda msg, log_time_ns: ch.log(msg, log_time=log_time_ns)

    # -- writing -----------------------------------------------------------------------------
    def _fail(self) -> None:
        exc = self._file.error
        cause = (exc.strerror or str(exc)) if exc is not None else "the MCAP writer stopped"
        self.failed = LogError(self.path, f"write failed: {cause}")
        if not self.hold_errors:
            raise self.failed from None

    def _log(self, topic: str, log: Any, payload: Any, log_time_ns: int) -> None:
        """Every write's one path: ``log``, the topic's channel's, takes ``payload`` (bytes
        for the JSON and protobuf channels, straight to the SDK's writer; a message for
        Foxglove's own types)."""
        if log_time_ns < 0:
            raise ValueError(f"{topic}: log time {log_time_ns} ns is before the log's start")
        _Interrupt.writing = True
        try:
            log(payload, log_time_ns)
        finally:
            _interrupted()
        self._written(1)

    def _written(self, n: int) -> None:
        """``n`` messages handed to the SDK: counted, or the write's failure raised."""
        if self._file.error is not None:
            self._fail()
            return
        self.count += n

    def write(self, topic: str, schema_name: str, schema: dict, log_time_ns: int,
              message: dict) -> None:
        """A JSON message (``schema``: its JSON Schema)."""
        if self.failed is not None:
            return
        log = self._logs.get(topic) or self._logs.setdefault(
            topic, self._json_channel(topic, schema_name, schema))
        self._log(topic, log, _encode(message).encode(), log_time_ns)

    def write_proto(self, topic: str, codec: Codec, log_time_ns: int, data: bytes) -> None:
        """A protobuf message that ``codec`` encoded."""
        if self.failed is not None:
            return
        self._log(topic, self.proto_log(topic, codec), data, log_time_ns)

    def proto_log(self, topic: str, codec: Codec) -> Any:
        """Topic ``topic``'s channel (made now if new) as the function that
        :meth:`write_many` takes in its records: ``log(data, log_time_ns)``."""
        return self._logs.get(topic) or self._logs.setdefault(
            topic, self._proto_channel(topic, codec))

    def write_many(self, records: list[tuple[Any, bytes, int]]) -> None:
        """Protobuf messages, each ``(log, data, log_time_ns)``, ``log`` a channel's
        :meth:`proto_log`: a large team's states, setpoints and samples, tens of thousands
        a second, with one interrupt guard and one error check for them all."""
        if self.failed is not None or not records:
            return
        _Interrupt.writing = True
        try:
            for log, data, log_time_ns in records:
                if log_time_ns < 0:
                    raise ValueError(f"log time {log_time_ns} ns is before the log's start")
                log(data, log_time_ns)
        finally:
            _interrupted()
        self._written(len(records))

    def write_raw(self, topic: str, schema_name: str, schema_encoding: str,
                  schema_data: bytes, message_encoding: str, log_time_ns: int,
                  data: bytes) -> None:
        """A message as another log holds it (its channel's schema and encoding as they
        are there): ``phantom log merge``'s copy."""
        if self.failed is not None:
            return
        log = self._logs.get(topic)
        if log is None:
            ch = self._channels[topic] = foxglove.Channel(
                topic, message_encoding=message_encoding, context=self._context,
                schema=foxglove.Schema(name=schema_name, encoding=schema_encoding,
                                       data=schema_data) if schema_name else None)
            log = self._logs[topic] = ch.base.log
        self._log(topic, log, data, log_time_ns)

    def write_foxglove(self, topic: str, kind: type, log_time_ns: int, msg: Any) -> None:
        """A Foxglove well-known message: ``kind`` its SDK channel class (for instance
        ``foxglove.channels.LocationFixChannel``), ``msg`` a ``foxglove.messages`` object."""
        if self.failed is not None:
            return
        log = self._logs.get(topic) or self._logs.setdefault(
            topic, self._foxglove_channel(topic, kind))
        self._log(topic, log, msg, log_time_ns)

    def flush(self) -> None:
        """Close the open chunk and push it to the file (bounds what a crash can lose)."""
        if self.failed is not None or self._closed:
            return
        _Interrupt.writing = True
        try:
            self._writer.flush()
        except RuntimeError:
            self._fail()
        finally:
            _interrupted()
        if self._file.error is not None and self.failed is None:
            self._fail()

    def close(self) -> None:
        """Finish the file (summary and footer). After a failed write the file is closed
        as it is: readable up to its last whole chunk."""
        if self._closed:
            return
        self._closed = True
        _Interrupt.writing = True  # a second Ctrl-C does not cut the summary short
        try:
            try:
                self._writer.close()
            except RuntimeError:
                if self.failed is None:
                    self._fail()
            try:
                self._file.f.close()
            except OSError as exc:  # the last buffered bytes did not fit either
                self._file.error = self._file.error or exc
                if self.failed is None:
                    self._fail()
        finally:
            _Interrupt.writing = _Interrupt.pending = False
