"""Episode recording to MCAP: one message per sample, in schemas that generic MCAP tools decode.

Every time-series channel (``/joint_state``, ``/reference``, ``/command``, ...; DESIGN §6) holds one
protobuf message per sample, logged (log time and publish time) at the sample's simulation time in
nanoseconds, in a schema stored in the file (``linn_bench.<Type>``, see
:mod:`linn_bench.sim.protowire`): Foxglove, the ``mcap`` CLI and any protobuf-aware MCAP reader read
each channel as a time series without knowing this project. Why protobuf and not JSON: one JSON
message per sample costs more than the episode's speed budget leaves (CHANGELOG, issue 25), while
the fixed protobuf layout encodes a whole simulated second in one NumPy operation per field.

When the arm is known (the recorder's ``arm``, or the MJCF named by the ``task`` metadata),
``/joint_state`` also carries the joint names (``name``), and every ``/joint_state`` sample gets a
``foxglove.FrameTransforms`` message on ``/tf`` with every link's pose (MuJoCo's ``xpos``/``xquat``
from the logged ``q``), and ``/scene`` one ``foxglove.SceneUpdate`` (JSON) with the arm's shapes in
the link frames: Foxglove's 3-D panel draws the arm (:mod:`linn_bench.sim.frames`; the layout file
``linn_bench/viewer/foxglove_layout.json``, docs/recordings.md).

Chunks are zstd-compressed and written at every :meth:`EpisodeRecorder.flush` (the tracking loop
flushes every simulated second; :meth:`EpisodeRecorder.record` every ``flush_every`` messages), so
a run that is killed leaves a file whose complete chunks are readable. The run configuration goes
into an MCAP metadata record named ``"run"``; an ``"end"`` record written on close says whether the
episode ended cleanly.

File life cycle: the recorder writes to a temporary name unique to the process
(``.<name>.<pid>.<random>.tmp`` beside ``path``, see :func:`linn_bench.core.fileio.temp_path`). Closed
with a status in :data:`COMPLETE_STATUSES` (``"complete"``, ``"diverged"``: the episode ran to its
end) it is renamed to ``path``; closed with any other status (``"exception"``, ``"interrupted"``, or
when the ``with`` block ends in an exception) the file is still finished (summary, footer, an ``"end"``
record naming the status and the error) but renamed to the partial name (``episode.partial.mcap`` for
``episode.mcap``), so that a cut-short episode never replaces a complete recording. A process that is
killed leaves its temporary file, which :func:`read_episode` reads with a warning.

The torque: ``/command`` holds the controller's command ``tau`` and, since issue 21, the torque the
arm got ``tau_applied`` (after the actuators' limits) and the saturation mark ``saturated`` (1.0 on a
joint and step where a limit changed the command). Read it with :func:`linn_bench.sim.actuation.command_torque`,
which also reads older recordings (``tau`` alone; see there).

Reading (:func:`read_episode`, :mod:`linn_bench.sim.episode_file`) takes these files and those of the
recorders before issue 25 (JSON).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import mujoco
import numpy as np

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import TMP_SUFFIX, package_versions, temp_path, write_bytes_atomically  # noqa: F401
from linn_bench.sim.episode_file import (BATCH_TIMES, END_METADATA, JOINT_STATE, RUN_METADATA,  # noqa: F401
                                         Episode, read_episode)
from linn_bench.sim.frames import SCENE_SCHEMA, ArmFrames, scene_schema
from linn_bench.sim.mcapfile import McapWriter
from linn_bench.sim.protowire import NAMES_FIELD, FrameTransformsLayout, RowLayout

#: End statuses of an episode that ran to its end; the file gets its final name.
COMPLETE_STATUSES = ("complete", "diverged")
PARTIAL_SUFFIX = ".partial"
TRANSFORMS_TOPIC = "/tf"
SCENE_TOPIC = "/scene"

Payload = Mapping[str, "np.ndarray | float | int | Sequence[float]"]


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


@dataclasses.dataclass
class _Channel:
    id: int
    layout: RowLayout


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
        flush_every: write a chunk after this many :meth:`record` calls, so that at most this many
            messages are lost when the process is killed.
        arm: the arm's joint names, link frames and shape; by default the MJCF named by the
            ``task`` metadata, if there is one (:meth:`use_model` sets the simulated plant's).
    """

    def __init__(self, path: Path, metadata: Mapping[str, Any], flush_every: int = 100,
                 arm: ArmFrames | None = None) -> None:
        if flush_every < 1:
            raise UsageError(f"flush_every must be a positive number of messages, got {flush_every}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp_path = temp_path(self.path)
        self.partial_path = partial_path(self.path)
        self.final_path = self.path
        self.flush_every = int(flush_every)
        run = dict(metadata)
        if "versions" not in run:
            run["versions"] = package_versions()
        self._arm, self._task = arm, run.get("task")
        self._file = open(self.tmp_path, "xb")
        self._mcap = McapWriter(self._file)
        self._mcap.add_metadata(RUN_METADATA, {k: json.dumps(v, default=_jsonable) for k, v in run.items()})
        self._file.flush()
        self._channels: dict[str, _Channel] = {}
        self._rows: dict[str, list[tuple[int, Payload]]] = {}  # record() rows waiting for the next chunk
        self._transforms: tuple[int, FrameTransformsLayout] | None = None
        self._unflushed = 0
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

    @property
    def message_count(self) -> int:
        """Messages recorded so far (the frame transforms and the scene included)."""
        return self._mcap.message_count + sum(map(len, self._rows.values()))

    @property
    def arm(self) -> ArmFrames | None:
        """The arm (joint names, link frames, shape), read from the ``task``'s MJCF when first needed."""
        if self._arm is None and self._task is not None:
            self._arm, self._task = ArmFrames.for_task(self._task), None
        return self._arm

    def use_model(self, model: mujoco.MjModel) -> None:
        """Take the joint names, link frames and shape from ``model`` (before ``/joint_state`` is written)."""
        if JOINT_STATE not in self._channels:
            self._arm, self._task = ArmFrames(model), None

    def _channel(self, topic: str, shapes: dict[str, tuple[int, ...]]) -> _Channel:
        """The channel of ``topic``, registering its schema on first use."""
        channel = self._channels.get(topic)
        if channel is None:
            names = None
            if topic == JOINT_STATE and self.arm is not None and shapes.get("q") == (self.arm.nq,) \
                    and NAMES_FIELD not in shapes:
                names = {NAMES_FIELD: self.arm.joint_names}
            layout = RowLayout.of(topic, shapes, names)
            schema = self._mcap.add_schema(layout.full_name, "protobuf", layout.descriptor_set())
            channel = _Channel(self._mcap.add_channel(topic, "protobuf", schema, layout.channel_metadata()), layout)
            self._channels[topic] = channel
        return channel

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"recorder for {self.path} is closed")

    def _add_rows(self, log_ns: np.ndarray, topics: Mapping[str, dict[str, np.ndarray]]) -> None:
        """Queue one message per row and topic (field → (T, *shape)), all at the times ``log_ns``."""
        parts = []
        for topic, columns in topics.items():
            channel = self._channel(topic, {k: v.shape[1:] for k, v in columns.items()})
            parts.append((channel.id, channel.layout.encode(columns, len(log_ns))))
            q = columns.get("q")
            if topic == JOINT_STATE and q is not None and self.arm is not None and q.shape[1:] == (self.arm.nq,):
                parts.append(self._transforms_part(log_ns, q))
        self._mcap.add_block(log_ns, parts)

    def _transforms_part(self, log_ns: np.ndarray, q: np.ndarray) -> tuple[int, np.ndarray]:
        """The link poses at ``q`` for ``/tf``; on first use also the arm's shape on ``/scene``."""
        arm = self.arm
        if self._transforms is None:
            layout = FrameTransformsLayout(arm.body_names)
            schema = self._mcap.add_schema(layout.full_name, "protobuf", layout.descriptor_set())
            self._transforms = (self._mcap.add_channel(TRANSFORMS_TOPIC, "protobuf", schema), layout)
            scene_id = self._mcap.add_schema(SCENE_SCHEMA, "jsonschema", json.dumps(scene_schema()).encode())
            scene = self._mcap.add_channel(SCENE_TOPIC, "json", scene_id)
            self._mcap.add_message(scene, int(log_ns[0]), json.dumps(arm.scene()).encode())
        channel_id, layout = self._transforms
        position, xyzw = arm.poses(q)
        return channel_id, layout.encode(log_ns, position, xyzw)

    def record(self, topic: str, t: float, payload: Payload) -> None:
        """Log one message; called at every step of data collection, so it only queues the row.

        Args:
            topic: the channel, e.g. ``"/joint_state"``; created with the fields and shapes of its
                first payload (a later payload must have the same).
            t: simulation time in seconds; the log time is ``round(t * 1e9)`` ns.
            payload: field name → number array (any fixed shape, read back as (T, *shape)) or number.
        """
        self._check_open()
        self._rows.setdefault(topic, []).append((int(round(t * 1e9)), payload))
        self._unflushed += 1
        if self._unflushed >= self.flush_every:
            self.flush()

    def _queue_rows(self) -> None:
        """Encode the rows :meth:`record` queued: one block per set of times (topics logged together)."""
        groups: dict[bytes, tuple[np.ndarray, dict[str, dict[str, np.ndarray]]]] = {}
        for topic, rows in self._rows.items():
            if not rows:
                continue
            fields = list(rows[0][1])
            try:
                columns = {f: np.array([row[f] for _, row in rows], dtype=float) for f in fields}
            except (KeyError, ValueError, TypeError) as err:
                raise UsageError(f"record({topic!r}): every message of a channel needs the fields "
                                 f"{', '.join(fields)} with one fixed shape each ({type(err).__name__}: {err})") from None
            log_ns = np.array([ns for ns, _ in rows], dtype=np.int64)
            groups.setdefault(log_ns.tobytes(), (log_ns, {}))[1][topic] = columns
        self._rows = {}
        for log_ns, topics in groups.values():
            self._add_rows(log_ns, topics)

    def record_rows(self, times: np.ndarray | Sequence[float], topics: Mapping[str, Mapping[str, Any]]) -> None:
        """Log a run of rows on several topics at once, one message per row and topic (the tracking loop
        writes every simulated second this way).

        Args:
            times: (T,) simulation times in seconds, shared by every topic.
            topics: topic → (field name → array whose first axis has length T).

        Raises:
            UsageError: when a field's first axis does not match ``times``.
        """
        self._check_open()
        times = np.asarray(times, dtype=float).reshape(-1)
        if times.size == 0:
            return
        arrays: dict[str, dict[str, np.ndarray]] = {}
        for topic, payload in topics.items():
            columns = arrays[topic] = {}
            for key, value in payload.items():
                array = np.asarray(value)
                if array.ndim == 0 or array.shape[0] != times.shape[0]:
                    raise UsageError(f"record_batch({topic!r}): field {key!r} has shape {array.shape}, "
                                     f"expected a first axis of length {times.shape[0]} (one row per time)")
                columns[key] = array
        self._add_rows(np.round(times * 1e9).astype(np.int64), arrays)

    def record_batch(self, topic: str, times: np.ndarray | Sequence[float], payload: Mapping[str, Any]) -> None:
        """Log a run of rows on one topic, one message each (:meth:`record_rows` of one topic).

        Args:
            topic: the channel.
            times: (T,) simulation times in seconds.
            payload: field name → array whose first axis has length T.

        Raises:
            UsageError: when a field's first axis does not match ``times``.
        """
        self.record_rows(times, {topic: payload})

    def record_columns(self, topic: str, times: np.ndarray | Sequence[float], payload: Mapping[str, Any],
                       rows_per_message: int = 1000) -> None:
        """Log a whole series at once (e.g. the post-episode ``/simulation``): one message per row,
        a chunk every ``rows_per_message`` rows (the name is kept from the columnar recorder).

        Args:
            topic: the channel.
            times: (T,) simulation times in seconds.
            payload: field name → array whose first axis has length T (row ``i`` goes with
                ``times[i]``), or a (T,) array for a scalar field.
            rows_per_message: rows per chunk.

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
        """Write what was recorded since the last flush as a chunk and push it to the operating system
        (readable after a kill)."""
        self._queue_rows()
        self._mcap.flush()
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
        problem = None
        try:
            try:
                self.flush()
            except UsageError as err:  # rows that cannot be written: finish the file as cut short, then say so
                self._rows, problem = {}, err
                status, error = "exception", error or str(err)
            end = {**self._end_notes, "status": status, "messages": str(self._mcap.message_count)}
            if error is not None:
                end["error"] = error
            self._mcap.add_metadata(END_METADATA, end)
            self._mcap.finish()
            os.fsync(self._file.fileno())
        except BaseException:
            self._file.close()
            with contextlib.suppress(OSError):
                os.unlink(self.tmp_path)
            raise
        self._file.close()
        self.final_path = self.path if status in COMPLETE_STATUSES else self.partial_path
        os.replace(self.tmp_path, self.final_path)
        if problem is not None:
            raise problem
        return self.final_path


def partial_path(path: Path) -> Path:
    """The name of a cut-short recording of ``path``: ``episode.mcap`` -> ``episode.partial.mcap``."""
    path = Path(path)
    return path.with_name(path.stem + PARTIAL_SUFFIX + path.suffix)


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
