"""Reading an episode file back as arrays: this recorder's protobuf channels and the older JSON ones.

Formats, by a channel's message encoding:

* ``protobuf`` (since issue 25): one message per sample, schema ``linn_bench.<Type>``
  (:mod:`linn_bench.sim.protowire`); decoded with the schema stored in the file. Channels of
  Foxglove's schemas (``foxglove.FrameTransforms`` on ``/tf``, ``foxglove.SceneUpdate`` on
  ``/scene``) are for viewers and are not part of :attr:`Episode.channels`.
* ``json`` (every recorder before issue 25): one object per message, either one sample (log time =
  its time) or, from the columnar recorder, many rows with their times in a ``"_t"`` list; ``null``
  is NaN.

Anything else (another tool's MCAP: ``ros2msg``, ``cdr``, ...) is refused with a one-line error naming
the encoding. The file is read sequentially, so a file whose writer died (no summary, no footer,
maybe a torn last chunk) still yields every complete chunk, with a warning.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from linn_bench.core.errors import UsageError
from linn_bench.sim.protowire import SHAPE_KEY, message_class
from linn_bench.sim.protowire import decode as decode_protobuf

RUN_METADATA = "run"
END_METADATA = "end"
BATCH_TIMES = "_t"  # key of a columnar JSON message's per-row log times (ns), recorders before issue 25
JOINT_STATE = "/joint_state"
VIEWER_SCHEMAS = "foxglove."  # schema-name prefix of the channels that are for viewers, not series
_MCAP_MAGIC = b"\x89MCAP0\r\n"
_FORMATS = "protobuf (linn_bench.* schemas) or, from recorders before issue 25, json"


@dataclasses.dataclass
class Episode:
    """One recorded episode, as arrays.

    Attributes:
        path: the file it was read from.
        metadata: the ``"run"`` record, values JSON-decoded (task, method, seed, config, versions).
        channels: topic → {"t": (T,) seconds, field: (T, n) float array, or (T,) for a number field};
            messages sorted by log time.
        end: the ``"end"`` record (``status``, ``messages``, maybe ``error``), or None when the
            writer never closed the file.
        complete: False when the file was truncated (no footer) and only its complete chunks were read.
        joint_names: the joint names of ``/joint_state`` (None in recordings without them).
    """

    path: Path
    metadata: dict[str, Any]
    channels: dict[str, dict[str, np.ndarray]]
    end: dict[str, str] | None = None
    complete: bool = True
    joint_names: list[str] | None = None

    def channel(self, topic: str) -> dict[str, np.ndarray]:
        """The arrays of ``topic``.

        Raises:
            UsageError: when the episode has no such channel.
        """
        if topic not in self.channels:
            raise UsageError(f"{self.path} has no channel {topic}; it has: {', '.join(sorted(self.channels)) or 'none'}")
        return self.channels[topic]


def _decode_value(value: str) -> Any:
    try:
        return json.loads(value)
    except json.JSONDecodeError:
        return value  # written by another tool as a plain string


def _as_array(rows: list[Any], topic: str, field: str, path: Path) -> np.ndarray:
    """Stack one field's values; JSON ``null`` becomes NaN (numpy does that for float arrays)."""
    try:
        return np.array(rows, dtype=float)
    except (ValueError, TypeError) as err:
        raise UsageError(f"{path}: channel {topic} field {field!r} does not hold numbers of a fixed size") from err


def _json_rows(topic: str, items: list[tuple[int, bytes]], path: Path) -> tuple[list[int], dict[str, list]]:
    """Times and field rows of a JSON channel (one sample per message, or columnar ``_t`` messages)."""
    try:
        decoded = [json.loads(data) for _, data in items]
    except (ValueError, UnicodeDecodeError):
        raise UsageError(f"{path}: channel {topic} holds messages that are not JSON "
                         "(not an episode written by linn-bench)") from None
    if not all(isinstance(d, dict) for d in decoded):
        raise UsageError(f"{path}: channel {topic} holds messages that are not JSON objects "
                         "(not an episode written by linn-bench)")
    if decoded and BATCH_TIMES in decoded[0]:  # columnar messages: one per run of rows
        try:
            times = [int(ns) for d in decoded for ns in d[BATCH_TIMES]]
            rows = {f: [r for d in decoded for r in d.get(f, [None] * len(d[BATCH_TIMES]))]
                    for f in decoded[0] if f != BATCH_TIMES}
        except (KeyError, TypeError, ValueError):
            raise UsageError(f"{path}: channel {topic} holds columnar messages without a list of "
                             f"{BATCH_TIMES!r} times (not an episode written by linn-bench)") from None
        return times, rows
    return [ns for ns, _ in items], {f: [d.get(f) for d in decoded] for f in (decoded[0] if decoded else [])}


def _records(path: Path) -> tuple[dict, dict, dict, dict, bool, str]:
    """Schemas, channels, messages per channel id, metadata, whether the footer was reached, and the
    name of the error that stopped the reading (empty when none)."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: dict[int, list[tuple[int, bytes]]] = {}
    metadata: dict[str, dict[str, str]] = {}
    footer, problem = False, ""
    with open(path, "rb") as fh:
        if fh.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            raise UsageError(f"{path} is not an MCAP file (expected an episode.mcap written by linn-bench)")
        fh.seek(0)
        try:
            for record in StreamReader(fh).records:
                if isinstance(record, Message):
                    items = messages.get(record.channel_id)
                    if items is not None:
                        items.append((record.log_time, record.data))
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    messages.setdefault(record.id, [])
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = True
        except Exception as err:  # any damage past the magic: keep the complete chunks read so far
            problem = type(err).__name__
    return schemas, channels, messages, metadata, footer, problem


def read_episode(path: Path) -> Episode:
    """Read an episode file written by :class:`~linn_bench.sim.recording.EpisodeRecorder`, of any version.

    Args:
        path: an ``episode.mcap`` (or a leftover temporary recording).

    Returns:
        The episode's metadata and channels.

    Raises:
        UsageError: when the file is missing, is not MCAP, or holds channels of a format this
            reader does not know (the message names the format).
    """
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"no episode file at {path}")
    schemas, channels, messages, metadata, footer, problem = _records(path)
    complete = footer and not problem
    arrays_of: dict[str, dict[str, np.ndarray]] = {}
    joint_names = None
    total = 0
    for channel_id, items in messages.items():
        channel = channels[channel_id]
        topic, encoding = channel.topic, channel.message_encoding
        schema = schemas.get(channel.schema_id)
        if schema is not None and schema.name.startswith(VIEWER_SCHEMAS):
            continue
        items.sort(key=lambda item: item[0])
        if encoding == "json":
            times, rows = _json_rows(topic, items, path)
        elif encoding == "protobuf" and schema is not None:
            rows, names = decode_protobuf(message_class(schema.name, schema.data), [data for _, data in items])
            times = [ns for ns, _ in items]
            if topic == JOINT_STATE and names:
                joint_names = names
        else:
            raise UsageError(f"{path}: channel {topic} holds {encoding or 'unnamed'}-encoded messages"
                             f"{'' if schema is None else f' (schema {schema.name!r})'}, not JSON or protobuf: "
                             f"linn-bench reads only its own recordings ({_FORMATS})")
        total += len(times)
        arrays: dict[str, np.ndarray] = {"t": np.array(times, dtype=np.int64) / 1e9}
        for field, values in rows.items():
            array = _as_array(values, topic, field, path)
            shape = channel.metadata.get(SHAPE_KEY + field)
            if shape and array.size:
                array = array.reshape(len(times), *(int(s) for s in shape.split(",")))
            arrays[field] = array
        arrays_of[topic] = arrays

    if not complete:
        detail = f" ({problem})" if problem else ""
        warnings.warn(f"{path} is truncated{detail}: recovered {total} messages from its complete chunks",
                      stacklevel=2)
    run = {k: _decode_value(v) for k, v in metadata.get(RUN_METADATA, {}).items()}
    return Episode(path=path, metadata=run, channels=arrays_of, end=metadata.get(END_METADATA), complete=complete,
                   joint_names=joint_names)
