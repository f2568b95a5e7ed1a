"""Episode recording to MCAP, and reading an episode back as arrays.

An episode file holds JSON messages on a few channels (``/joint_state``, ``/reference``, ``/command``,
...; DESIGN §6). Each channel's ``jsonschema`` is derived from its first payload: an object whose
properties are number arrays or numbers. Log time is simulation time in nanoseconds. Chunks are
zstd-compressed and closed every ``flush_every`` messages, so a run that is killed leaves a file whose
complete chunks are readable. The run configuration goes into an MCAP metadata record named ``"run"``;
an ``"end"`` record written on close says whether the episode ended cleanly.

File life cycle: the recorder writes to a temporary name unique to the process
(``.<name>.<pid>.<random>.tmp`` beside ``path``, see :func:`linn_bench.core.fileio.temp_path`). Closed
with a status in :data:`COMPLETE_STATUSES` (``"complete"``, ``"diverged"``: the episode ran to its
end) it is renamed to ``path``; closed with any other status (``"exception"``, ``"interrupted"``, or
when the ``with`` block ends in an exception) the file is still finished (summary, footer, an ``"end"``
record naming the status and the error) but renamed to the partial name (``episode.partial.mcap`` for
``episode.mcap``), so that a cut-short episode never replaces a complete recording. A process that is
killed leaves its temporary file, which :func:`read_episode` reads with a warning.

Values are JSON numbers. Non-finite values (a diverged run) are written as ``null`` so that every
message is strict JSON; the reader turns ``null`` back into NaN (the sign of an infinity is lost).

The torque: ``/command`` holds the controller's command ``tau`` and, since issue 21, the torque the
arm got ``tau_applied`` (after the actuators' limits) and the saturation mark ``saturated`` (1.0 on a
joint and step where a limit changed the command). Read it with :func:`linn_bench.sim.actuation.command_torque`,
which also reads older recordings (``tau`` alone; see there).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import orjson
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import TMP_SUFFIX, package_versions, temp_path, write_bytes_atomically  # noqa: F401

RUN_METADATA = "run"
BATCH_TIMES = "_t"  # key of a columnar message's per-row log times (ns)
END_METADATA = "end"
#: End statuses of an episode that ran to its end; the file gets its final name.
COMPLETE_STATUSES = ("complete", "diverged")
PARTIAL_SUFFIX = ".partial"

_MCAP_MAGIC = b"\x89MCAP0\r\n"

Payload = Mapping[str, "np.ndarray | float | int | Sequence[float]"]


def _schema_for(payload: Payload) -> dict[str, Any]:
    """A JSON schema describing ``payload``: a number, or (nested, for a matrix) arrays of numbers."""
    properties: dict[str, Any] = {}
    for key, value in payload.items():
        node: dict[str, Any] = {"type": ["number", "null"]}
        for _ in range(np.ndim(value)):
            node = {"type": "array", "items": node}
        properties[key] = node
    return {"type": "object", "properties": properties, "required": list(payload)}


def _plain(value: Any) -> Any:
    """``value`` as JSON-ready Python numbers or (nested) lists."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _jsonable(value: Any) -> Any:
    """``json.dumps`` fallback for metadata: arrays and numpy numbers as numbers, anything else as text."""
    if isinstance(value, (np.ndarray, np.generic)):
        return _plain(value)
    return str(value)


def _encode(payload: Mapping[str, Any]) -> bytes:
    """Serialise a payload (plain values or float64/int64 arrays) to strict JSON bytes.

    orjson writes the shortest repr that round-trips (as ``json`` does) about 25 times faster, and
    NaN and infinities as ``null``.
    """
    return orjson.dumps(payload, option=orjson.OPT_SERIALIZE_NUMPY)


class EpisodeRecorder:
    """Writes one episode to an MCAP file; a context manager.

    Example::

        with EpisodeRecorder(run_dir / "episode.mcap", {"task": "two_joint", "method": "linn"}) as rec:
            for k in range(steps):
                rec.record("/joint_state", t, {"q": q, "qd": qd})

    Args:
        path: the final file name; the file is written to a temporary name unique to this process
            and renamed on close (to :func:`partial_path` of it when the episode was cut short).
        metadata: the run configuration (task, method, seed, resolved config, ...). Each value is
            stored JSON-encoded in the ``"run"`` metadata record; ``"versions"`` is filled in from
            :func:`package_versions` unless given.
        flush_every: close the current chunk after this many messages, so that at most this many
            messages are lost when the process is killed.
    """

    def __init__(self, path: Path, metadata: Mapping[str, Any], flush_every: int = 100) -> None:
        if flush_every < 1:
            raise UsageError(f"flush_every must be a positive number of messages, got {flush_every}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp_path = temp_path(self.path)
        self.partial_path = partial_path(self.path)
        self.final_path = self.path
        self.flush_every = int(flush_every)
        self._file = open(self.tmp_path, "xb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="linn-bench")
        run = dict(metadata)
        run.setdefault("versions", package_versions())
        self._writer.add_metadata(RUN_METADATA, {k: json.dumps(v, default=_jsonable) for k, v in run.items()})
        self._file.flush()
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        self._unflushed = 0
        self.message_count = 0
        self._closed = False
        self._end_notes: dict[str, str] = {}

    def __enter__(self) -> "EpisodeRecorder":
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc is None:
            self.close()
        else:
            self.close(status="exception", error=f"{exc_type.__name__}: {exc}" if exc_type else str(exc))

    def _channel(self, topic: str, payload: Mapping[str, Any]) -> int:
        """The channel id of ``topic``, registering its schema and channel on first use."""
        schema = json.dumps(_schema_for(payload)).encode()
        schema_id = self._writer.register_schema(topic.strip("/").replace("/", ".") or "root", "jsonschema", schema)
        channel_id = self._writer.register_channel(topic, "json", schema_id)
        self._channels[topic] = channel_id
        self._sequence[channel_id] = 0
        return channel_id

    def record(self, topic: str, t: float, payload: Payload) -> None:
        """Log one message; called at every control step, so it is kept cheap.

        Args:
            topic: the channel, e.g. ``"/joint_state"``; created on first use with a schema derived
                from this payload.
            t: simulation time in seconds; the log time is ``round(t * 1e9)`` ns.
            payload: field name → number array (any fixed shape, read back as (T, *shape)) or number.
        """
        plain = {k: v.tolist() if isinstance(v, np.ndarray) else _plain(v) for k, v in payload.items()}
        self._write(topic, t, plain)

    def _write(self, topic: str, t: float, plain: Mapping[str, Any]) -> None:
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = self._channel(topic, plain)
        ns = int(round(t * 1e9))
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(channel_id, ns, _encode(plain), ns, seq)
        self.message_count += 1
        self._unflushed += 1
        if self._unflushed >= self.flush_every:
            self.flush()

    def record_batch(self, topic: str, times: np.ndarray | Sequence[float], payload: Mapping[str, Any]) -> None:
        """Log a run of rows as ONE columnar message (the loop writes one per topic and simulated second).

        The message is ``{"_t": [log time ns, ...], field: [row, ...], ...}``; :func:`read_episode`
        expands it into one row per time, so readers see the same arrays as with :meth:`record`. Its log
        time is the first row's. Do not mix :meth:`record` and this method on one topic.

        Args:
            topic: the channel.
            times: (T,) simulation times in seconds.
            payload: field name → array whose first axis has length T.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        if times.size == 0:
            return
        plain: dict[str, Any] = {BATCH_TIMES: np.round(times * 1e9).astype(np.int64)}
        for key, value in payload.items():
            array = np.ascontiguousarray(value, dtype=np.float64)
            if array.ndim == 0 or array.shape[0] != times.shape[0]:
                raise UsageError(f"record_batch({topic!r}): field {key!r} has shape {array.shape}, "
                                 f"expected a first axis of length {times.shape[0]}")
            plain[key] = array
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")
        channel_id = self._channels.get(topic)
        if channel_id is None:
            schema = {"type": "object", "properties": {
                BATCH_TIMES: {"type": "array", "items": {"type": "integer"}},
                **{k: {"type": "array", "items": v} for k, v in
                   _schema_for({k: np.asarray(v)[0] for k, v in payload.items()})["properties"].items()}},
                "required": list(plain)}
            schema_id = self._writer.register_schema(topic.strip("/").replace("/", ".") or "root", "jsonschema",
                                                     json.dumps(schema).encode())
            channel_id = self._writer.register_channel(topic, "json", schema_id)
            self._channels[topic] = channel_id
            self._sequence[channel_id] = 0
        ns = int(plain[BATCH_TIMES][0])
        seq = self._sequence[channel_id]
        self._sequence[channel_id] = seq + 1
        self._writer.add_message(channel_id, ns, _encode(plain), ns, seq)
        self.message_count += len(times)

    def record_columns(self, topic: str, times: np.ndarray | Sequence[float], payload: Mapping[str, Any],
                       rows_per_message: int = 1000) -> None:
        """Log a whole series at once (e.g. the post-episode ``/simulation``): columnar messages of
        ``rows_per_message`` rows (:meth:`record_batch`), each closing its chunk.

        :func:`read_episode` gives the same arrays as one message per time would.

        Args:
            topic: the channel.
            times: (T,) simulation times in seconds.
            payload: field name → array whose first axis has length T (row ``i`` goes with
                ``times[i]``), or a (T,) array for a scalar field.
            rows_per_message: rows per message (and chunk).

        Raises:
            UsageError: when a field's first axis does not match ``times``.
        """
        times = np.asarray(times, dtype=float).reshape(-1)
        columns: dict[str, np.ndarray] = {}
        for key, value in payload.items():
            array = np.asarray(value, dtype=float)
            if array.ndim == 0 or array.shape[0] != times.shape[0]:
                raise UsageError(
                    f"record_columns({topic!r}): field {key!r} has shape {array.shape}, "
                    f"expected a first axis of length {times.shape[0]} (one row per time)"
                )
            columns[key] = array
        step = max(1, int(rows_per_message))
        for a in range(0, len(times), step):
            self.record_batch(topic, times[a:a + step], {k: v[a:a + step] for k, v in columns.items()})
            self.flush()

    def note_end(self, **fields: Any) -> None:
        """Fields to add to the ``"end"`` record at :meth:`close` (e.g. ``diverged_at_s``); None is left out."""
        self._end_notes.update({k: str(v) for k, v in fields.items() if v is not None})

    def flush(self) -> None:
        """Close the current chunk and push it to the operating system (readable after a kill)."""
        self._writer.flush()
        self._unflushed = 0

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has run."""
        return self._closed

    def close(self, status: str = "complete", error: str | None = None) -> Path:
        """Finish the file (``"end"`` record, summary, footer) and give it its name.

        Args:
            status: ``"complete"`` or ``"diverged"`` when the episode ran to its end (the file is
                renamed to :attr:`path`); ``"exception"`` or ``"interrupted"`` when it was cut short
                (renamed to :attr:`partial_path`, leaving any file at :attr:`path` alone).
            error: what cut it short, if anything.

        Returns:
            The final path. Closing twice is harmless.
        """
        if self._closed:
            return self.final_path
        self._closed = True
        try:
            self._writer.flush()
            end = {**self._end_notes, "status": status, "messages": str(self.message_count)}
            if error is not None:
                end["error"] = error
            self._writer.add_metadata(END_METADATA, end)
            self._writer.finish()
            self._file.flush()
            os.fsync(self._file.fileno())
        except BaseException:
            self._file.close()
            with contextlib.suppress(OSError):
                os.unlink(self.tmp_path)
            raise
        self._file.close()
        self.final_path = self.path if status in COMPLETE_STATUSES else self.partial_path
        os.replace(self.tmp_path, self.final_path)
        return self.final_path


def partial_path(path: Path) -> Path:
    """The name of a cut-short recording of ``path``: ``episode.mcap`` -> ``episode.partial.mcap``."""
    path = Path(path)
    return path.with_name(path.stem + PARTIAL_SUFFIX + path.suffix)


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
    """

    path: Path
    metadata: dict[str, Any]
    channels: dict[str, dict[str, np.ndarray]]
    end: dict[str, str] | None = None
    complete: bool = True

    def channel(self, topic: str) -> dict[str, np.ndarray]:
        """The arrays of ``topic``.

        Raises:
            UsageError: when the episode has no such channel.
        """
        if topic not in self.channels:
            raise UsageError(f"{self.path} has no channel {topic}; it has: {', '.join(sorted(self.channels)) or 'none'}")
        return self.channels[topic]


EPISODE_FILE = "episode.mcap"


def find_episode(path: Path) -> Path:
    """Resolve PATH given on the command line to an episode file.

    Args:
        path: an episode file (``.mcap``, or a temporary ``.tmp`` left by a killed run), or a run
            directory holding ``episode.mcap`` — or, failing that, ``episode.partial.mcap`` or a
            temporary recording (a run that was cut short or killed).

    Raises:
        UsageError: when ``path`` is neither.
    """
    path = Path(path)
    if path.is_dir():
        for name in (EPISODE_FILE, partial_path(Path(EPISODE_FILE)).name, EPISODE_FILE + TMP_SUFFIX):
            if (path / name).is_file():
                return path / name
        temps = sorted(path.glob(f".{EPISODE_FILE}.*{TMP_SUFFIX}"))
        if temps:
            return temps[-1]
        raise UsageError(f"{path} holds no {EPISODE_FILE}; pass an episode.mcap or a run directory holding one")
    if path.is_file() and (path.suffix == ".mcap" or path.name.endswith(TMP_SUFFIX)):
        return path
    if not path.exists():
        raise UsageError(f"no such file or directory: {path}; pass an episode.mcap or a run directory holding one")
    raise UsageError(f"{path} is not an episode.mcap or a run directory holding one")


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


def read_episode(path: Path) -> Episode:
    """Read an episode file written by :class:`EpisodeRecorder`.

    The file is read sequentially, so a file whose writer died (no summary, no footer, maybe a torn
    last chunk) still yields every complete chunk; a warning then names the file and the number of
    messages recovered.

    Args:
        path: an ``episode.mcap`` (or a leftover ``episode.mcap.tmp``).

    Returns:
        The episode's metadata and channels.

    Raises:
        UsageError: when the file is missing or is not MCAP.
    """
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"no episode file at {path}")
    with open(path, "rb") as fh:
        if fh.read(len(_MCAP_MAGIC)) != _MCAP_MAGIC:
            raise UsageError(f"{path} is not an MCAP file (expected an episode.mcap written by linn-bench)")
        fh.seek(0)
        topics: dict[int, str] = {}
        messages: dict[str, list[tuple[int, bytes]]] = {}
        metadata: dict[str, dict[str, str]] = {}
        footer = False
        problem = ""
        try:
            for record in StreamReader(fh).records:
                if isinstance(record, Message):
                    topic = topics.get(record.channel_id)
                    if topic is not None:
                        messages[topic].append((record.log_time, record.data))
                elif isinstance(record, Channel):
                    topics[record.id] = record.topic
                    messages.setdefault(record.topic, [])
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    footer = True
        except Exception as err:  # any damage past the magic: keep the complete chunks read so far
            problem = type(err).__name__
    complete = footer and not problem

    channels: dict[str, dict[str, np.ndarray]] = {}
    total = 0
    for topic, items in messages.items():
        items.sort(key=lambda item: item[0])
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
        else:
            times = [ns for ns, _ in items]
            rows = {f: [d.get(f) for d in decoded] for f in (decoded[0] if decoded else [])}
        total += len(times)
        arrays: dict[str, np.ndarray] = {"t": np.array(times, dtype=np.int64) / 1e9}
        for field, values in rows.items():
            arrays[field] = _as_array(values, topic, field, path)
        channels[topic] = arrays

    if not complete:
        detail = f" ({problem})" if problem else ""
        warnings.warn(
            f"{path} is truncated{detail}: recovered {total} messages from its complete chunks",
            stacklevel=2,
        )
    run = {k: _decode_value(v) for k, v in metadata.get(RUN_METADATA, {}).items()}
    return Episode(path=path, metadata=run, channels=channels, end=metadata.get(END_METADATA), complete=complete)

