"""The logged-arm dataset: typed arrays, the train/test split, and safe ``.npz`` + JSON storage.

Each sample ``i`` is one control interval of length ``dt`` with a zero-order-hold torque ``tau[i]``.
The learning arrays pair that torque with the interval's midpoint state and mean acceleration
(DESIGN §3), which is second-order accurate:
``q = (q0 + q1) / 2``, ``qd = (qd0 + qd1) / 2``, ``qdd = (qd1 - qd0) / dt``.
The interval's start and end states (``q0``, ``qd0``, ``q1``, ``qd1``) are kept too, for simulating a
learned forward model along the logged trajectory.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.fileio import atomic_write

ARRAY_FIELDS = ("t", "q", "qd", "qdd", "tau", "q0", "qd0", "q1", "qd1", "segment")


@dataclasses.dataclass
class Dataset:
    """Samples of one arm, with their split and metadata.

    Attributes:
        t: start time of each interval within its episode (N,).
        q, qd, qdd: midpoint position, velocity and mean acceleration (N, n).
        tau: the held (applied) torque (N, n).
        q0, qd0, q1, qd1: the interval's start and end states (N, n).
        segment: id of the contiguous stretch the sample belongs to (N,); it changes at an episode
            boundary or a restart, so that ``q1[i] == q0[i + 1]`` within a segment.
        split: ``{"train": [start, stop], "test": [start, stop]}`` row ranges.
        meta: JSON metadata (task, seed, configuration, versions, ranges spanned, ...).
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    q0: np.ndarray
    qd0: np.ndarray
    q1: np.ndarray
    qd1: np.ndarray
    segment: np.ndarray
    split: dict[str, list[int]]
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return int(self.q.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joints."""
        return int(self.q.shape[1])

    @property
    def dt(self) -> float:
        """Sampling period (s)."""
        return float(self.meta.get("dt", 0.01))

    def part(self, name: str) -> "Dataset":
        """The rows of the ``"train"`` or ``"test"`` part, as a dataset of their own."""
        if name not in self.split:
            raise KeyError(f"no split part {name!r}; have: {', '.join(self.split)}")
        start, stop = self.split[name]
        rows = slice(start, stop)
        arrays = {f: getattr(self, f)[rows] for f in ARRAY_FIELDS}
        return Dataset(**arrays, split={"all": [0, stop - start]}, meta=dict(self.meta, part=name))

    def segments(self) -> list[slice]:
        """Row slices of the contiguous stretches, in order."""
        if self.n_samples == 0:
            return []
        breaks = np.flatnonzero(np.diff(self.segment) != 0) + 1
        edges = [0, *breaks.tolist(), self.n_samples]
        return [slice(a, b) for a, b in zip(edges[:-1], edges[1:])]

    def save(self, path: str | Path) -> None:
        """Write ``path`` (.npz, no pickles) and ``path`` with suffix .json, each atomically."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        arrays = {f: np.asarray(getattr(self, f)) for f in ARRAY_FIELDS}
        atomic_write(path, lambda fh: np.savez_compressed(fh, **arrays))
        meta = dict(self.meta, split=self.split)
        atomic_write(path.with_suffix(".json"), lambda fh: fh.write(json.dumps(meta, indent=2, sort_keys=True).encode()))

    @classmethod
    def load(cls, path: str | Path) -> "Dataset":
        """Read a dataset written by :meth:`save`, checking that it is whole.

        Raises:
            ValueError: when the file is not a linn-bench dataset or is damaged (unreadable or
                truncated ``.npz``, a bad CRC, arrays of mismatched lengths, metadata that is not JSON
                or lacks ``split``, a split outside the data).
        """
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {f: np.asarray(npz[f]) for f in ARRAY_FIELDS}
            meta = json.loads(path.with_suffix(".json").read_text())
        except Exception as err:  # zipfile.BadZipFile, zlib.error, EOFError, OSError, KeyError, ValueError, ...
            raise ValueError(f"cannot read dataset {path}: {type(err).__name__}: {err}") from err
        problem = _check(arrays, meta)
        if problem:
            raise ValueError(f"cannot read dataset {path}: {problem}")
        split = meta.pop("split")
        return cls(**arrays, split={k: [int(a), int(b)] for k, (a, b) in split.items()}, meta=meta)


def _check(arrays: dict[str, np.ndarray], meta: Any) -> str:
    """What is wrong with loaded arrays and metadata, or "" when they form a dataset."""
    if not isinstance(meta, dict):
        return "its metadata is not a JSON object"
    n = arrays["q"].shape[0] if arrays["q"].ndim == 2 else -1
    if n < 0:
        return "array q is not (N, n_joints)"
    for f in ARRAY_FIELDS:
        if arrays[f].shape[:1] != (n,) or not np.issubdtype(arrays[f].dtype, np.number):
            return f"array {f} has shape {arrays[f].shape}, expected {n} rows of numbers"
        if f not in ("t", "segment") and arrays[f].shape != arrays["q"].shape:
            return f"array {f} has shape {arrays[f].shape}, expected {arrays['q'].shape}"
    split = meta.get("split")
    if not isinstance(split, dict) or not split:
        return "its metadata has no split"
    for name, rows in split.items():
        if (not isinstance(rows, list) or len(rows) != 2 or not all(isinstance(r, int) for r in rows)
                or not 0 <= rows[0] <= rows[1] <= n):
            return f"split {name!r} = {rows!r} is not a row range within 0..{n}"
    return ""
