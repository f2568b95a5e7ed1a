"""Protocol Buffers for a recording's channels: their schemas, and many rows encoded at once.

Every message of a channel has the same fields with the same sizes, so every message has the same
bytes except where the numbers are: a **layout** (:class:`RowLayout`) is a byte template of one
message, with the field tags, lengths and constant strings filled in, and the places where each
field's float64 values go. Encoding ``T`` rows is then one copy of the template per row and one
NumPy assignment per field, with no Python work per row (about 1 ms for a 20 s episode at 10 ms,
where one ``orjson`` dump per message costs about 50 ms; CHANGELOG, issue 25).

A channel's message type (``linn_bench.<Type>``, proto3) has one field per payload field, numbered in
order from 1: ``double`` for a number, ``repeated double`` (packed) for an array (flattened; the
shape of a field with more than one axis is kept in the channel's metadata, see
:data:`SHAPE_KEY`), and ``repeated string name`` for the joint names of ``/joint_state``. Numbers
keep every bit of their float64 value, NaN and infinities included.

``foxglove.FrameTransforms`` (Foxglove's published schema, written here as descriptors: field numbers
as in ``foxglove/schemas``) carries the arm's link poses; :class:`FrameTransformsLayout` encodes
them the same way. Its timestamps are varints, written in a fixed width of five bytes (a varint may
carry redundant continuation bytes; protobuf parsers, Python's and protobuf.js alike, accept it),
so that every message has the same length.

Decoding (:func:`message_class`, :func:`decode`) uses only the schema stored in the file, as any
generic reader does.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, timestamp_pb2

from linn_bench.core.errors import UsageError

PACKAGE = "linn_bench"
#: Channel metadata key prefix holding the shape of a field with more than one axis ("2,2").
SHAPE_KEY = "linn_bench.shape."
NAMES_FIELD = "name"
_F = descriptor_pb2.FieldDescriptorProto
_FIXED64, _LENGTH = 1, 2  # protobuf wire types
VARINT_WIDTH = 5  # bytes of a fixed-width varint: values below 2**35


def varint(value: int) -> bytes:
    """``value`` (≥ 0) as a protobuf varint of the fewest bytes."""
    out = bytearray()
    while True:
        low, value = value & 0x7F, value >> 7
        out.append(low | (0x80 if value else 0))
        if not value:
            return bytes(out)


def fixed_varints(values: np.ndarray) -> np.ndarray:
    """(T,) non-negative integers below 2**35 → (T, 5) bytes: varints padded with continuation bytes."""
    v = np.asarray(values, dtype=np.uint64)
    if v.size and int(v.max()) >= 1 << (7 * VARINT_WIDTH):
        raise ValueError("value too large for a five-byte varint")
    out = ((v[:, None] >> _SHIFTS) & np.uint64(0x7F)).astype(np.uint8)
    out |= _CONTINUE
    return out


_SHIFTS = np.arange(VARINT_WIDTH, dtype=np.uint64) * np.uint64(7)
_CONTINUE = np.array([0x80] * (VARINT_WIDTH - 1) + [0], dtype=np.uint8)


def _tag(number: int, wire: int) -> bytes:
    return varint(number << 3 | wire)


def type_name_for(topic: str) -> str:
    """The message type of a topic: ``/joint_state`` → ``JointState``."""
    parts = [p for p in re.split(r"[^A-Za-z0-9]+", topic) if p]
    name = "".join(p[:1].upper() + p[1:] for p in parts) or "Root"
    return name if name[0].isalpha() else f"Topic{name}"


@dataclasses.dataclass(frozen=True)
class Field:
    """One field of a channel's message.

    Attributes:
        name: the field name (a payload key).
        number: its protobuf field number.
        shape: the shape of one row's value: ``()`` for a number (``double``), else an array
            (``repeated double``, flattened).
        strings: for a field of constant strings (the joint names): the strings; ``shape`` is then unused.
    """

    name: str
    number: int
    shape: tuple[int, ...] = ()
    strings: tuple[str, ...] | None = None

    @property
    def size(self) -> int:
        """Numbers per row."""
        return int(np.prod(self.shape, dtype=int)) if self.shape else 1

    def proto(self) -> descriptor_pb2.FieldDescriptorProto:
        """Its descriptor."""
        if self.strings is not None:
            return _F(name=self.name, number=self.number, type=_F.TYPE_STRING, label=_F.LABEL_REPEATED)
        label = _F.LABEL_REPEATED if self.shape else _F.LABEL_OPTIONAL
        return _F(name=self.name, number=self.number, type=_F.TYPE_DOUBLE, label=label)


class RowLayout:
    """The fixed byte layout of one channel's messages, and its schema.

    Args:
        type_name: the message type, e.g. ``JointState`` (its full name is ``linn_bench.JointState``).
        fields: the fields, in order.
    """

    def __init__(self, type_name: str, fields: Sequence[Field]) -> None:
        self.type_name = type_name
        self.full_name = f"{PACKAGE}.{type_name}"
        self.fields = tuple(fields)
        parts: list[bytes] = []
        self.slots: dict[str, tuple[int, int]] = {}  # field → (byte offset, numbers)
        offset = 0
        for field in self.fields:
            if field.strings is not None:
                piece = b"".join(_tag(field.number, _LENGTH) + varint(len(s.encode())) + s.encode()
                                 for s in field.strings)
                parts.append(piece)
                offset += len(piece)
                continue
            if field.shape:
                head = _tag(field.number, _LENGTH) + varint(8 * field.size)
            else:
                head = _tag(field.number, _FIXED64)
            parts.append(head + bytes(8 * field.size))
            self.slots[field.name] = (offset + len(head), field.size)
            offset += len(head) + 8 * field.size
        self.template = np.frombuffer(b"".join(parts), dtype=np.uint8)
        self.size = int(self.template.size)
        numbers = [f for f in self.fields if f.strings is None]  # one message as a record of its numbers
        self.dtype = np.dtype({"names": [f.name for f in numbers], "offsets": [self.slots[f.name][0] for f in numbers],
                               "formats": [("<f8", f.shape) if f.shape else "<f8" for f in numbers],
                               "itemsize": max(self.size, 1)})

    @classmethod
    def of(cls, topic: str, shapes: Mapping[str, tuple[int, ...]],
           strings: Mapping[str, Sequence[str]] | None = None) -> RowLayout:
        """The layout of ``topic``: the constant string fields first, then one field per shape."""
        fields: list[Field] = []
        for name, values in (strings or {}).items():
            fields.append(Field(name, len(fields) + 1, strings=tuple(values)))
        for name, shape in shapes.items():
            fields.append(Field(name, len(fields) + 1, shape=tuple(int(s) for s in shape)))
        return cls(type_name_for(topic), fields)

    def shapes(self) -> dict[str, tuple[int, ...]]:
        """Field → row shape of the number fields."""
        return {f.name: f.shape for f in self.fields if f.strings is None}

    def channel_metadata(self) -> dict[str, str]:
        """The shapes a reader cannot see in the messages (fields with more than one axis)."""
        return {SHAPE_KEY + f.name: ",".join(map(str, f.shape)) for f in self.fields
                if f.strings is None and len(f.shape) > 1}

    def encode(self, columns: Mapping[str, np.ndarray], rows: int) -> np.ndarray:
        """``rows`` messages as a (rows, :attr:`size`) byte array.

        Args:
            columns: field → (rows, *shape) numbers (any real dtype; written as float64).
            rows: the number of rows.

        Raises:
            UsageError: when a field is missing or has another shape than the channel's.
        """
        out = np.empty((rows, self.size), dtype=np.uint8)
        out[:] = self.template
        record = out.view(self.dtype)[:, 0] if self.size else None  # the numbers' places in each message
        for field in self.fields:
            if field.strings is not None:
                continue
            if field.name not in columns:
                raise UsageError(f"{self.full_name}: field {field.name!r} missing; the channel has "
                                 f"{', '.join(self.shapes())}")
            values = np.asarray(columns[field.name])
            if values.shape != (rows, *field.shape):
                raise UsageError(f"{self.full_name}: field {field.name!r} has rows of shape {values.shape[1:]}, "
                                 f"the channel's is {field.shape} (a field keeps its shape)")
            record[field.name] = values
        return out

    def descriptor_set(self) -> bytes:
        """The schema: a serialised ``FileDescriptorSet`` holding this message type."""
        file = descriptor_pb2.FileDescriptorProto(name=f"{PACKAGE}/{self.type_name}.proto", package=PACKAGE,
                                                  syntax="proto3")
        message = file.message_type.add(name=self.type_name)
        message.field.extend(f.proto() for f in self.fields)
        return descriptor_pb2.FileDescriptorSet(file=[file]).SerializeToString()


FRAME_TRANSFORMS = "foxglove.FrameTransforms"


def _foxglove_files() -> list[descriptor_pb2.FileDescriptorProto]:
    """Foxglove's Vector3, Quaternion, FrameTransform and FrameTransforms (proto3, package foxglove)."""
    def message(file_name: str, name: str, fields: list[tuple[str, int, int, int, str]], deps: list[str]):
        file = descriptor_pb2.FileDescriptorProto(name=file_name, package="foxglove", syntax="proto3",
                                                  dependency=deps)
        msg = file.message_type.add(name=name)
        for fname, number, ftype, label, type_name in fields:
            field = msg.field.add(name=fname, number=number, type=ftype, label=label)
            if type_name:
                field.type_name = type_name
        return file

    opt, rep, dbl, msg, string = _F.LABEL_OPTIONAL, _F.LABEL_REPEATED, _F.TYPE_DOUBLE, _F.TYPE_MESSAGE, _F.TYPE_STRING
    timestamp = descriptor_pb2.FileDescriptorProto()
    timestamp_pb2.DESCRIPTOR.CopyToProto(timestamp)
    vector = message("foxglove/Vector3.proto", "Vector3", [(c, i + 1, dbl, opt, "") for i, c in enumerate("xyz")], [])
    quat = message("foxglove/Quaternion.proto", "Quaternion", [(c, i + 1, dbl, opt, "") for i, c in enumerate("xyzw")],
                   [])
    transform = message("foxglove/FrameTransform.proto", "FrameTransform", [
        ("timestamp", 1, msg, opt, ".google.protobuf.Timestamp"),
        ("parent_frame_id", 2, string, opt, ""),
        ("child_frame_id", 3, string, opt, ""),
        ("translation", 4, msg, opt, ".foxglove.Vector3"),
        ("rotation", 5, msg, opt, ".foxglove.Quaternion"),
    ], ["foxglove/Quaternion.proto", "foxglove/Vector3.proto", "google/protobuf/timestamp.proto"])
    transforms = message("foxglove/FrameTransforms.proto", "FrameTransforms", [
        ("transforms", 1, msg, rep, ".foxglove.FrameTransform")], ["foxglove/FrameTransform.proto"])
    return [timestamp, vector, quat, transform, transforms]


class FrameTransformsLayout:
    """``foxglove.FrameTransforms`` messages of a fixed set of frames, all children of one parent.

    Args:
        children: the child frame ids (one transform each, in this order).
        parent: the parent frame id.
    """

    full_name = FRAME_TRANSFORMS

    def __init__(self, children: Sequence[str], parent: str = "world") -> None:
        self.children = tuple(children)
        self.parent = parent
        stamp = b"\x08" + bytes(VARINT_WIDTH) + b"\x10" + bytes(VARINT_WIDTH)  # seconds = 1, nanos = 2
        vector = b"".join(_tag(i + 1, _FIXED64) + bytes(8) for i in range(3))
        quat = b"".join(_tag(i + 1, _FIXED64) + bytes(8) for i in range(4))
        parts, self.slots, offset = [], [], 0
        for child in self.children:
            body = (_tag(1, _LENGTH) + varint(len(stamp)) + stamp + _string(2, parent) + _string(3, child)
                    + _tag(4, _LENGTH) + varint(len(vector)) + vector + _tag(5, _LENGTH) + varint(len(quat)) + quat)
            head = _tag(1, _LENGTH) + varint(len(body))
            base = offset + len(head)
            seconds = base + 2 + 1  # field tag, length, then the seconds' tag
            translation = base + len(body) - (2 + len(quat)) - len(vector)
            self.slots.append((seconds, seconds + 1 + VARINT_WIDTH, translation, base + len(body) - len(quat)))
            parts.append(head + body)
            offset += len(head) + len(body)
        self.template = np.frombuffer(b"".join(parts), dtype=np.uint8)
        self.size = int(self.template.size)

    def encode(self, log_ns: np.ndarray, position: np.ndarray, xyzw: np.ndarray) -> np.ndarray:
        """(T, :attr:`size`) bytes of T messages.

        Args:
            log_ns: (T,) the transforms' timestamps in ns.
            position: (T, frames, 3) translations.
            xyzw: (T, frames, 4) rotations as quaternions x, y, z, w.
        """
        rows = len(log_ns)
        out = np.empty((rows, self.size), dtype=np.uint8)
        out[:] = self.template
        seconds, nanos = np.divmod(np.asarray(log_ns, dtype=np.int64), 1_000_000_000)
        stamp = np.concatenate([fixed_varints(seconds), np.full((rows, 1), 0x10, np.uint8), fixed_varints(nanos)], axis=1)
        pos = np.ascontiguousarray(position, dtype="<f8").view(np.uint8).reshape(rows, -1, 3, 8)
        rot = np.ascontiguousarray(xyzw, dtype="<f8").view(np.uint8).reshape(rows, -1, 4, 8)
        for i, (sec_at, _, trans_at, rot_at) in enumerate(self.slots):
            out[:, sec_at:sec_at + stamp.shape[1]] = stamp  # seconds, the nanos' tag, nanos
            # each coordinate after its one-byte tag: 9-byte steps
            out[:, trans_at:trans_at + 27].reshape(rows, 3, 9)[:, :, 1:] = pos[:, i]
            out[:, rot_at:rot_at + 36].reshape(rows, 4, 9)[:, :, 1:] = rot[:, i]
        return out

    def descriptor_set(self) -> bytes:
        """The schema: ``foxglove.FrameTransforms`` and the files it depends on."""
        return descriptor_pb2.FileDescriptorSet(file=_foxglove_files()).SerializeToString()


def _string(number: int, value: str) -> bytes:
    data = value.encode()
    return _tag(number, _LENGTH) + varint(len(data)) + data


def message_class(name: str, schema: bytes) -> type:
    """The message class of type ``name`` described by a serialised ``FileDescriptorSet``.

    Raises:
        UsageError: when the schema does not parse or does not hold ``name``.
    """
    pool = descriptor_pool.DescriptorPool()
    try:
        files = descriptor_pb2.FileDescriptorSet.FromString(schema).file
        added: set[str] = set()
        pending = list(files)
        while pending:  # dependencies first, whatever order the set lists them in
            ready = [f for f in pending if all(d in added for d in f.dependency)]
            if not ready:
                raise TypeError("unresolved dependencies: " + ", ".join(d for f in pending for d in f.dependency
                                                                         if d not in added))
            for file in ready:
                pool.Add(file)
                added.add(file.name)
                pending.remove(file)
        return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    except Exception as err:  # noqa: BLE001 - protobuf raises several types for a bad descriptor
        raise UsageError(f"protobuf schema {name!r} cannot be read ({type(err).__name__}: {err})") from None


def _repeated(field) -> bool:
    """Whether a field descriptor is repeated (``is_repeated`` in newer protobuf releases, ``label`` before)."""
    repeated = getattr(field, "is_repeated", None)
    return bool(repeated) if repeated is not None else field.label == field.LABEL_REPEATED


def decode(cls: type, messages: Sequence[bytes]) -> tuple[dict[str, list], list[str] | None]:
    """Decode a flat channel's messages: number fields → per-message values, and the joint names.

    Returns:
        (field → list of a number or a list of numbers per message, the ``name`` strings of the first
        message or None).

    Raises:
        UsageError: when a message does not parse or a field is neither numbers nor strings.
    """
    descriptor = cls.DESCRIPTOR
    numeric, names_field = [], None
    for field in descriptor.fields:
        if field.type in (field.TYPE_DOUBLE, field.TYPE_FLOAT):
            numeric.append((field.name, _repeated(field)))
        elif field.type == field.TYPE_STRING and field.name == NAMES_FIELD and _repeated(field):
            names_field = field.name
        else:
            raise UsageError(f"{descriptor.full_name}: field {field.name!r} is not numbers (linn-bench "
                             "channels hold double and repeated double fields)")
    values: dict[str, list] = {name: [] for name, _ in numeric}
    names = None
    try:
        parsed = [cls.FromString(data) for data in messages]
    except Exception as err:  # noqa: BLE001 - DecodeError and friends
        raise UsageError(f"{descriptor.full_name}: a message does not parse ({err})") from None
    for name, repeated in numeric:
        column = values[name]
        if repeated:
            column.extend(list(getattr(m, name)) for m in parsed)
        else:
            column.extend(getattr(m, name) for m in parsed)
    if names_field is not None and parsed:
        names = list(getattr(parsed[0], names_field))
    return values, names
