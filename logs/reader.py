"""Reading flight and plan logs, finished or not, of either encoding: protobuf (this
project's types and Foxglove's, since 0.2) and JSON (every channel before, the low-rate
ones now). :meth:`LogReader.messages` gives dicts either way.

A finished MCAP is read through its summary. An unfinished one (the recorder was killed)
has no footer: the stream reader then yields every message of every complete chunk and
stops quietly at the torn end, so a crash loses at most the last unflushed chunk.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

from logs import codec
from logs.errors import LogError

MAGIC = b"\x89MCAP0\r\n"
_RECORD = struct.Struct("<BQH")  # opcode, length, and a message's channel id
_LOG_TIME = struct.Struct("<Q")
_MESSAGE_DATA = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, two times


@dataclass
class LogSummary:
    complete: bool  # a proper footer and summary: the file was closed
    messages: int = 0
    topics: dict[str, tuple[str, int]] = field(default_factory=dict)  # topic -> (schema, n)
    start_ns: int | None = None
    end_ns: int | None = None


class Kind:
    """A channel's encoding and schema, and its decoder (made on first use)."""

    __slots__ = ("_decode", "_doubles", "data", "encoding", "name")

    def __init__(self, name: str, encoding: str, data: bytes) -> None:
        self.name, self.encoding, self.data = name, encoding, data
        self._decode: Callable[[bytes], dict] | None = None
        self._doubles: tuple[str, ...] | None = None

    @classmethod
    def of(cls, schema: Schema | None, encoding: str) -> Kind:
        """The kind of a channel of ``encoding`` with ``schema`` (None: schemaless)."""
        return cls(schema.name if schema else "", encoding, schema.data if schema else b"")

    def columns(self, payloads: list[bytes], fields: tuple[str, ...]) -> np.ndarray:
        """Many messages' ``fields`` as an (n, len(fields)) array: numpy decodes them at
        once when they are laid out as this project writes them, else one by one."""
        if self.encoding == "protobuf":
            if self._doubles is None:
                try:
                    self._doubles = codec.leading_doubles(
                        codec.schema_fields(self.name, self.data))
                except Exception:  # an unreadable schema: decode() says so below
                    self._doubles = ()
            table = codec.columns(payloads, self._doubles, fields)
            if table is not None:
                return table
        rows = [[m[f] for f in fields] for m in map(self.decode, payloads)]
        return np.array(rows, dtype=float).reshape(len(rows), len(fields))

    def decode(self, payload: bytes) -> dict:
        """The message as a dict; ValueError when it is not what its channel says."""
        if self.encoding == "json":
            return json.loads(payload)
        if self.encoding != "protobuf":
            raise ValueError(f"message encoding {self.encoding!r} is not read here")
        if self._decode is None:
            try:
                self._decode = codec.decoder(self.name, self.data)
            except Exception as exc:  # a schema that is no FileDescriptorSet
                raise ValueError(f"its protobuf schema {self.name} is unreadable "
                                 f"({type(exc).__name__})") from None
        try:
            return self._decode(payload)
        except Exception as exc:  # the library's DecodeError, a torn message
            raise ValueError(f"not a {self.name} ({type(exc).__name__})") from None


def _one_line(text: str) -> str:
    text = " ".join(text.split())
    return text if len(text) <= 200 else text[:197] + "..."


def _messages(data: bytes, topic_of: dict[int, str], kinds: dict[int, Kind]
              ) -> Iterator[tuple[str, int, bytes, Kind]]:
    """The messages of an uncompressed chunk whose channel is in ``topic_of``."""
    head, stamp, end, k = _RECORD.unpack_from, _LOG_TIME.unpack_from, len(data), 0
    message = Opcode.MESSAGE
    while k + 11 <= end:
        opcode, length, cid = head(data, k)
        nxt = k + 9 + length
        if opcode == message and cid in topic_of:
            if nxt > end or length < _MESSAGE_DATA - 9:
                raise McapError(f"a message record runs past its chunk (offset {k})")
            yield topic_of[cid], stamp(data, k + 15)[0], data[k + _MESSAGE_DATA:nxt], \
                kinds[cid]
        k = nxt


class LogReader:
    """``LogReader(path).messages(topics)`` -> ``(topic, log_time_ns, data)``, ``data``
    the decoded JSON. Raises :class:`LogError` (one line) for what is not an MCAP log."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(MAGIC))
                f.seek(0, 2)
                self.size = f.tell()
        except OSError as exc:
            raise LogError(self.path, f"cannot read: {exc.strerror or exc}") from None
        if head != MAGIC:
            raise LogError(self.path, "not an MCAP file (no MCAP magic at its start)")
        self.complete = self._has_summary()
        # called with the fraction of the file read (0-1) now and then while reading
        self.progress: Callable[[float], None] | None = None

    def _has_summary(self) -> bool:
        try:
            with open(self.path, "rb") as f:
                return make_reader(f).get_summary() is not None
        except (McapError, ValueError, EOFError, OSError, KeyError):
            return False
        except Exception:  # a torn file can trip the reader anywhere
            return False

    def topic_names(self) -> list[str] | None:
        """Every topic, from the summary (``None`` for an unfinished file: it is not known
        without reading it all)."""
        if not self.complete:
            return None
        with open(self.path, "rb") as f:
            summary = make_reader(f).get_summary()
        return sorted({c.topic for c in summary.channels.values()})

    def raw(self, topics: Iterable[str] | None = None, ordered: bool = True
            ) -> Iterator[tuple[str, int, bytes, Kind]]:
        """``(topic, log_time_ns, data bytes, kind)``, in log-time order when ``ordered``
        and the file is finished, else in file order (much faster: no merge)."""
        wanted = None if topics is None else set(topics)
        if self.complete and not ordered:
            yield from self._chunked(wanted)
            return
        if self.complete:
            kinds: dict[int, Kind] = {}
            with open(self.path, "rb") as f:
                try:
                    for k, (schema, channel, message) in enumerate(
                            make_reader(f).iter_messages(
                                topics=list(wanted) if wanted is not None else None,
                                log_time_order=ordered)):
                        if self.progress is not None and k % 4096 == 0:
                            self.progress(f.tell() / max(self.size, 1))
                        kind = kinds.get(channel.id)
                        if kind is None:
                            kind = kinds[channel.id] = Kind.of(schema,
                                                               channel.message_encoding)
                        yield channel.topic, message.log_time, message.data, kind
                except McapError as exc:
                    raise LogError(self.path, _one_line(f"corrupt MCAP: {exc}")) from None
                except Exception as exc:
                    # anywhere (a bad zstd frame, a record naming no channel): say so
                    raise LogError(self.path, _one_line(
                        f"corrupt MCAP ({type(exc).__name__}: {exc})")) from None
            return
        yield from self._recover(wanted)

    def _chunked(self, wanted: set[str] | None) -> Iterator[tuple[str, int, bytes, Kind]]:
        """A finished file in file order, fast: the library reads the summary and each
        chunk record and decompresses it; the chunk's records are then walked here by
        their headers alone, so a message of a topic not asked for costs one ``struct``
        call (the library's reader builds an object of every record: ten times more)."""
        with open(self.path, "rb") as f:
            try:
                summary = make_reader(f).get_summary()
                schemas = summary.schemas
                topic_of, kinds = {}, {}
                for cid, ch in summary.channels.items():
                    if wanted is None or ch.topic in wanted:
                        topic_of[cid] = ch.topic
                        kinds[cid] = Kind.of(schemas.get(ch.schema_id), ch.message_encoding)
                chunks = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
                for k, index in enumerate(chunks):
                    if not topic_of.keys() & index.message_index_offsets.keys():
                        continue  # nothing asked for in this chunk: not even decompressed
                    if self.progress is not None:
                        self.progress(k / max(len(chunks), 1))
                    f.seek(index.chunk_start_offset)
                    opcode, _ = struct.unpack("<BQ", f.read(9))
                    if opcode != Opcode.CHUNK:
                        raise McapError(f"no chunk at offset {index.chunk_start_offset}")
                    stream, size = get_chunk_data_stream(
                        Chunk.read(ReadDataStream(f)), validate_crc=True)
                    data = stream.read(size)
                    yield from _messages(data, topic_of, kinds)
            except McapError as exc:
                raise LogError(self.path, _one_line(f"corrupt MCAP: {exc}")) from None
            except LogError:
                raise
            except Exception as exc:
                raise LogError(self.path, _one_line(
                    f"corrupt MCAP ({type(exc).__name__}: {exc})")) from None

    def _recover(self, wanted: set[str] | None) -> Iterator[tuple[str, int, bytes, Kind]]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, str] = {}
        kind_of: dict[int, Kind] = {}
        with open(self.path, "rb") as f:
            records = StreamReader(f, skip_magic=False).records
            k = 0
            while True:
                k += 1
                if self.progress is not None and k % 4096 == 0:
                    self.progress(f.tell() / max(self.size, 1))
                try:
                    record = next(records)
                except StopIteration:
                    return
                except Exception:  # the torn end of an unfinished file
                    return
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record.topic
                    kind_of[record.id] = Kind.of(schemas.get(record.schema_id),
                                                 record.message_encoding)
                elif isinstance(record, Message):
                    topic = channels.get(record.channel_id)
                    if topic is not None and (wanted is None or topic in wanted):
                        yield topic, record.log_time, record.data, \
                            kind_of[record.channel_id]

    def messages(self, topics: Iterable[str] | None = None, ordered: bool = True
                 ) -> Iterator[tuple[str, int, dict]]:
        for topic, t, data, kind in self.raw(topics, ordered):
            yield topic, t, self._decoded(topic, t, data, kind)

    def _decoded(self, topic: str, t: int, data: bytes, kind: Kind) -> dict:
        try:
            return kind.decode(data)
        except ValueError as exc:
            what = "not JSON" if kind.encoding == "json" else str(exc)
            raise LogError(self.path, f"message on {topic} at {t * 1e-9:.3f} s is "
                           f"{what}") from None

    def table(self, columns: dict[str, tuple[str, ...]], messages: Iterable[str] = ()
              ) -> tuple[dict[str, np.ndarray], list[tuple[str, int, dict]]]:
        """One pass over the log: for each topic of ``columns`` (samples, states) the
        fields it names as an (n, k) float array in the order of the first field (time),
        and the ``messages`` topics' messages as :meth:`messages` gives them (file
        order)."""
        payloads: dict[str, list[bytes]] = {t: [] for t in columns}
        kinds: dict[str, Kind] = {}
        others: list[tuple[str, int, dict]] = []
        for topic, t, data, kind in self.raw([*columns, *messages], ordered=False):
            got = payloads.get(topic)
            if got is None:
                others.append((topic, t, self._decoded(topic, t, data, kind)))
                continue
            if not got:
                kinds[topic] = kind
            got.append(data)
        out = {}
        for topic, blobs in payloads.items():
            if not blobs:
                continue
            fields = columns[topic]
            try:
                arr = kinds[topic].columns(blobs, fields)
            except (ValueError, KeyError, TypeError) as exc:
                raise LogError(self.path, f"messages on {topic} do not hold "
                               f"{', '.join(fields)} ({exc})") from None
            out[topic] = arr[np.argsort(arr[:, 0], kind="stable")]
        return out, others

    def summary(self) -> LogSummary:
        s = LogSummary(self.complete)
        for topic, t, _, kind in self.raw(ordered=False):
            name, n = s.topics.get(topic, (kind.name, 0))
            s.topics[topic] = (name, n + 1)
            s.messages += 1
            s.start_ns = t if s.start_ns is None else min(s.start_ns, t)
            s.end_ns = t if s.end_ns is None else max(s.end_ns, t)
        if s.messages == 0 and not self.complete:
            raise LogError(self.path, "an unfinished MCAP with no complete chunk: nothing "
                           "to recover")
        return s
