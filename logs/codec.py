"""Protobuf codecs for the log's high-rate topics, with their schemas built here.

A :class:`Codec` is one message type: its fields, their comments (units), the
``FileDescriptorSet`` that goes into the MCAP file as the channel's schema (so Foxglove and
any protobuf-aware reader decode it without this code), and an encoder. Messages of
doubles only (states, setpoints, plan samples) are encoded by one ``struct`` call in the
protobuf wire format itself (each field as its tag and 8 bytes), about 0.3 us; the rest go
through the protobuf library.

:func:`to_dict` turns a decoded message back into the dict a JSON message gave, so every
reader reads old (JSON) and new (protobuf) logs alike.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message

_FDP = descriptor_pb2.FieldDescriptorProto
_TYPES = {"double": _FDP.TYPE_DOUBLE, "string": _FDP.TYPE_STRING, "bytes": _FDP.TYPE_BYTES,
          "int64": _FDP.TYPE_INT64, "sint32": _FDP.TYPE_SINT32, "sint64": _FDP.TYPE_SINT64,
          "uint32": _FDP.TYPE_UINT32, "uint64": _FDP.TYPE_UINT64, "bool": _FDP.TYPE_BOOL}
_POOL = descriptor_pool.DescriptorPool()  # this process's own types, one file each


@dataclass(frozen=True)
class Field:
    name: str
    kind: str = "double"  # a key of _TYPES
    doc: str = ""  # a comment in the schema: what it is, in which unit
    repeated: bool = False


class Codec:
    """One protobuf message type, ``package.Name``, of ``fields`` in order (numbers 1..n)."""

    def __init__(self, full_name: str, fields: Sequence[Field], doc: str = "") -> None:
        package, _, name = full_name.rpartition(".")
        self.name, self.fields = full_name, tuple(fields)
        fdp = descriptor_pb2.FileDescriptorProto(
            name=full_name.replace(".", "/") + ".proto", package=package, syntax="proto3")
        msg = fdp.message_type.add(name=name)
        info = fdp.source_code_info
        if doc:
            info.location.add(path=[4, 0], span=[0, 0, 0], leading_comments=f" {doc}\n")
        for k, f in enumerate(self.fields):
            msg.field.add(name=f.name, number=k + 1, type=_TYPES[f.kind],
                          label=_FDP.LABEL_REPEATED if f.repeated else _FDP.LABEL_OPTIONAL)
            if f.doc:
                info.location.add(path=[4, 0, 2, k], span=[0, 0, 0],
                                  leading_comments=f" {f.doc}\n")
        try:
            desc = _POOL.FindMessageTypeByName(full_name)
        except KeyError:
            _POOL.Add(fdp)
            desc = _POOL.FindMessageTypeByName(full_name)
        self.cls: type[Message] = message_factory.GetMessageClass(desc)
        self.schema: bytes = descriptor_pb2.FileDescriptorSet(file=[fdp]).SerializeToString()
        self.pack = _packer(self.fields)
        n = _doubles(self.fields)
        # :meth:`pack_rows`' layout: each leading double as its tag and 8 bytes, packed
        self._row = np.dtype([(f, d) for k in range(n)
                              for f, d in ((f"k{k}", "u1"), (f"v{k}", "<f8"))])
        self.row_size = self._row.itemsize

    def pack_rows(self, values: np.ndarray) -> bytes:
        """:meth:`pack` of every row of ``values`` (..., n: the leading doubles), bit for
        bit, in one buffer: row ``j`` is ``row_size`` bytes at ``j * row_size`` (a plan's
        samples: a team of 1,024 at 10 Hz is ten thousand a second)."""
        rows = np.empty(values.shape[:-1], self._row)
        for k in range(values.shape[-1]):
            rows[f"k{k}"] = ((k + 1) << 3) | 1
            rows[f"v{k}"] = values[..., k]
        return rows.tobytes()

    def encode(self, message: dict) -> bytes:
        return self.cls(**message).SerializeToString()

    def string(self, name: str, value: str) -> bytes:
        """Field ``name`` (a string) alone, encoded: appended to :meth:`pack`'s bytes it
        completes the message (protobuf reads concatenated fields as one message)."""
        return self.cls(**{name: value}).SerializeToString()


def _doubles(fields: Sequence[Field]) -> int:
    """How many fields lead as plain doubles."""
    n = 0
    while n < len(fields) and fields[n].kind == "double" and not fields[n].repeated:
        n += 1
    return n


def _packer(fields: Sequence[Field]) -> Callable[..., bytes] | None:
    """``pack(v1, ..., vn)`` for the leading doubles: each as its tag (wire type 1, 64-bit)
    and its 8 bytes, zeros too (a decoder reads them as it reads absent fields). Generated
    with the tags in its code, as :mod:`dataclasses` generates methods: one ``struct``
    call, no loop. Later string fields are appended with :meth:`Codec.string`."""
    n = _doubles(fields)
    if n == 0:
        return None
    args = ", ".join(f"v{k}" for k in range(n))
    body = ", ".join(f"{((k + 1) << 3) | 1}, v{k}" for k in range(n))
    scope = {"_pack": struct.Struct("<" + "Bd" * n).pack}
    exec(f"def pack({args}):\n    return _pack({body})", scope)
    return scope["pack"]


def _unpacker(fields: Sequence[Field]) -> Callable[[bytes], dict | None] | None:
    """The reverse of :func:`_packer` (and of short strings after the doubles): a dict, or
    None when ``data`` is not laid out so (another writer may omit zeros or order fields
    otherwise: the library decodes it)."""
    n = _doubles(fields)
    tail = fields[n:]
    if n == 0 or any(f.kind != "string" or f.repeated for f in tail):
        return None
    s = struct.Struct("<" + "Bd" * n)
    names = tuple(f.name for f in fields[:n])
    tags = tuple(((k + 1) << 3) | 1 for k in range(n))
    strings = {((n + k + 1) << 3) | 2: f.name for k, f in enumerate(tail)}
    size = s.size

    def unpack(data: bytes) -> dict | None:
        if len(data) < size:
            return None
        v = s.unpack_from(data)
        if v[::2] != tags:
            return None
        out = dict(zip(names, v[1::2], strict=True))
        for name in strings.values():
            out[name] = ""
        k = size
        while k < len(data):
            name = strings.get(data[k])
            length = data[k + 1] if k + 1 < len(data) else 128
            if name is None or length > 127:
                return None
            out[name] = data[k + 2:k + 2 + length].decode()
            k += 2 + length
        return out if k == len(data) else None
    return unpack


# -- MAVLink messages, one type per message as pymavlink defines it ----------------------
_MAV_INT = {"int8_t": "sint32", "int16_t": "sint32", "int32_t": "sint32", "int64_t": "sint64",
            "uint8_t": "uint32", "uint16_t": "uint32", "uint32_t": "uint32",
            "uint64_t": "uint64", "float": "double", "double": "double"}
_MAVLINK: dict[str, tuple[Codec, tuple[str, ...]]] = {}


def mavlink_codec(msg: object) -> tuple[Codec, tuple[str, ...]]:
    """The codec of a pymavlink message's type (``mavlink.<NAME>``), and its field names."""
    name = msg.get_type()  # type: ignore[attr-defined]
    known = _MAVLINK.get(name)
    if known is not None:
        return known
    lengths = dict(zip(msg.ordered_fieldnames, msg.array_lengths, strict=True))  # type: ignore
    fields = []
    for fname, ftype in zip(msg.fieldnames, msg.fieldtypes, strict=True):  # type: ignore
        if ftype == "char":
            fields.append(Field(fname, "string"))
        else:
            fields.append(Field(fname, _MAV_INT.get(ftype, "double"),
                                repeated=lengths.get(fname, 0) > 0))
    codec = Codec(f"mavlink.{name}", fields, f"MAVLink {name}, as pymavlink decodes it")
    _MAVLINK[name] = known = (codec, tuple(msg.fieldnames))  # type: ignore
    return known


def encode_mavlink(msg: object) -> tuple[Codec, bytes]:
    codec, names = mavlink_codec(msg)
    values = {n: getattr(msg, n) for n in names}
    try:
        return codec, codec.encode(values)
    except (TypeError, ValueError):  # bytes where a string is due, an out-of-range value
        for n, v in values.items():
            if isinstance(v, bytes | bytearray):
                values[n] = bytes(v).decode("latin-1")
        return codec, codec.encode(values)


# -- decoding back to dicts ----------------------------------------------------------------
_CONVERTERS: dict[str, Callable[[Message], dict]] = {}


def to_dict(msg: Message) -> dict:
    """Every field (zeros too: proto3 does not send them), nested messages as dicts,
    repeated fields as lists, enums as their numbers, bytes as bytes."""
    conv = _CONVERTERS.get(msg.DESCRIPTOR.full_name)
    if conv is None:
        conv = _converter(msg.DESCRIPTOR)
    return conv(msg)


def _converter(desc: Descriptor) -> Callable[[Message], dict]:
    plan: list[tuple[str, Callable | None, bool]] = []
    for f in desc.fields:
        sub = None
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            sub = _CONVERTERS.get(f.message_type.full_name) or _converter(f.message_type)
        rep = f.is_repeated if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED
        plan.append((f.name, sub, rep))
    simple = tuple(name for name, sub, rep in plan if sub is None and not rep)
    rest = tuple(p for p in plan if p[1] is not None or p[2])

    def convert(msg: Message) -> dict:
        out = {name: getattr(msg, name) for name in simple}
        for name, sub, rep in rest:
            v = getattr(msg, name)
            if sub is None:
                out[name] = list(v)
            elif rep:
                out[name] = [sub(x) for x in v]
            else:
                out[name] = sub(v)
        return out

    _CONVERTERS[desc.full_name] = convert
    return convert


def schema_fields(schema_name: str, schema_data: bytes) -> list[Field] | None:
    """The fields of ``schema_name`` in a serialised ``FileDescriptorSet`` as this module
    lays them out (numbered 1..n; kinds ``double``, ``string`` or ``other``), or None for a
    message numbered otherwise, or not in it."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    kinds = {_FDP.TYPE_DOUBLE: "double", _FDP.TYPE_STRING: "string"}
    for fdp in fds.file:
        for mt in fdp.message_type:
            if f"{fdp.package}.{mt.name}".lstrip(".") == schema_name:
                if [f.number for f in mt.field] != list(range(1, len(mt.field) + 1)):
                    return None  # numbered otherwise: not this module's layout
                return [Field(f.name, kinds.get(f.type, "other"),
                              repeated=f.label == _FDP.LABEL_REPEATED) for f in mt.field]
    return None


def leading_doubles(fields: Sequence[Field] | None) -> tuple[str, ...]:
    """The names of the fields that lead as plain doubles: the columns :func:`_packer`
    lays out at 9-byte strides."""
    return tuple(f.name for f in fields[:_doubles(fields)]) if fields else ()


def columns(payloads: list[bytes], names: tuple[str, ...], wanted: Sequence[str]
            ) -> np.ndarray | None:
    """Messages laid out by :func:`_packer` (``names`` its leading doubles), of one length,
    as an (n, len(wanted)) array, decoded by numpy at once; None when they are not all
    laid out so."""
    if not payloads or any(w not in names for w in wanted):
        return None
    size = len(payloads[0])
    if size < 9 * len(names) or any(len(p) != size for p in payloads):
        return None
    dtype = np.dtype({"names": [f"tag{k}" for k in range(len(names))] + list(names),
                      "formats": ["u1"] * len(names) + ["<f8"] * len(names),
                      "offsets": [9 * k for k in range(len(names))] +
                                 [9 * k + 1 for k in range(len(names))],
                      "itemsize": size})
    rec = np.frombuffer(b"".join(payloads), dtype=dtype)
    for k in range(len(names)):
        if not (rec[f"tag{k}"] == ((k + 1) << 3) | 1).all():
            return None
    return np.column_stack([rec[w] for w in wanted])


def decoder(schema_name: str, schema_data: bytes) -> Callable[[bytes], dict]:
    """``decode(data) -> dict`` for a protobuf channel whose schema (a serialised
    ``FileDescriptorSet``) is ``schema_data``: the ``struct`` layout of :func:`_packer`
    when the message is doubles only and the data is laid out so, else the protobuf
    library through ``mcap_protobuf`` (any writer's messages, nested ones included)."""
    from mcap.records import Schema
    from mcap_protobuf.decoder import DecoderFactory

    fields = schema_fields(schema_name, schema_data)
    library = DecoderFactory().decoder_for(
        "protobuf", Schema(id=1, name=schema_name, encoding="protobuf", data=schema_data))
    fast = _unpacker(fields) if fields else None

    def decode(data: bytes) -> dict:
        if fast is not None:
            out = fast(data)
            if out is not None:
                return out
        return to_dict(library(data))
    return decode
