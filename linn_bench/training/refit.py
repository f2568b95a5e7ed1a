"""Fitting a model offline on recorded closed-loop episodes (issue 9, item 4; the paper's closing remark).

``linn-bench train TASK --method M --episodes RUN_DIR_OR_MCAP ...`` reads each episode's
``/joint_state`` (q, qd at every control step) and ``/command`` (the torque held over that step)
through :func:`linn_bench.sim.recording.read_episode`, turns consecutive steps into samples exactly like
the collected datasets (midpoint state, interval-mean acceleration, DESIGN §3), and fits the model
on them alone (``--episodes-only``) or added to the preset's training data. The test part is always
the preset's (a held-out trajectory), so the refit and the offline model are scored on the same data.
The result is a checkpoint folder that ``--set control.init_from=<folder>`` starts a run from.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.dataset import ARRAY_FIELDS, Dataset
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import jsonable
from linn_bench.core.paths import refit_dir
from linn_bench.data import get_dataset
from linn_bench.methods.registry import get_method
from linn_bench.metrics import identification as metrics
from linn_bench.sim.recording import find_episode, read_episode
from linn_bench.training import checkpoint
from linn_bench.training import train as training


def _times_match(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, atol=1e-9))


def episode_samples(path: Path, task: str | None = None, segment: int = 0) -> dict[str, np.ndarray]:
    """The samples of one recorded episode: start state, held torque and end state of every step.

    Args:
        path: an ``episode.mcap`` or a run directory holding one.
        task: when given, the episode must be of this task.
        segment: the segment id given to this episode's samples.

    Raises:
        UsageError: when the file lacks the channels or is of another task.
    """
    episode = read_episode(find_episode(Path(path)))
    if task is not None and episode.metadata.get("task") not in (None, task):
        raise UsageError(f"{path} is an episode of {episode.metadata.get('task')!r}, not {task!r}")
    state, command = episode.channel("/joint_state"), episode.channel("/command")
    t, q, qd, tau = state["t"], state["q"], state["qd"], command["tau"]
    if not _times_match(t, command["t"]):
        raise UsageError(f"{path}: /joint_state and /command are not logged at the same times")
    keep = np.ones(len(t) - 1, dtype=bool) if len(t) > 1 else np.zeros(0, dtype=bool)
    if "/excitation" in episode.channels:  # a data-collection episode: drop the steps that restarted the arm
        keep &= episode.channels["/excitation"]["restarted"][:-1] == 0
    rows = {"t": t[:-1], "q0": q[:-1], "qd0": qd[:-1], "tau": tau[:-1], "q1": q[1:], "qd1": qd[1:]}
    finite = np.all(np.isfinite(np.concatenate([rows["q0"], rows["qd0"], rows["tau"], rows["q1"], rows["qd1"]],
                                               axis=1)), axis=1) if len(t) > 1 else keep
    keep &= finite
    if not keep.any():
        raise UsageError(f"{path} holds no complete control step (it needs at least two /joint_state messages)")
    dt_all = np.diff(t)
    dt = float(np.median(dt_all))
    rows = {k: v[keep] for k, v in rows.items()}
    rows["dt"] = dt_all[keep]
    # a break (dropped step) starts a new segment
    index = np.flatnonzero(keep)
    rows["segment"] = segment + np.concatenate([[0], np.cumsum(np.diff(index) != 1)]).astype(int)
    rows["period"] = np.full(len(index), dt)
    return rows


def episodes_dataset(paths: list[Path], task: str) -> Dataset:
    """All samples of the recorded episodes ``paths`` as one dataset (no test part)."""
    if not paths:
        raise UsageError("--episodes needs at least one episode.mcap or run directory")
    parts, seg = [], 0
    for path in paths:
        rows = episode_samples(path, task, seg)
        seg = int(rows["segment"].max()) + 1
        parts.append(rows)
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return _as_dataset(cat, {"source": "recorded episodes", "episodes": [str(p) for p in paths],
                             "dt": float(np.median(cat["period"]))})


def _as_dataset(cat: dict[str, np.ndarray], meta: dict[str, Any]) -> Dataset:
    q = 0.5 * (cat["q0"] + cat["q1"])
    qd = 0.5 * (cat["qd0"] + cat["qd1"])
    qdd = (cat["qd1"] - cat["qd0"]) / cat["dt"][:, None]
    n = len(q)
    return Dataset(t=cat["t"], q=q, qd=qd, qdd=qdd, tau=cat["tau"], q0=cat["q0"], qd0=cat["qd0"], q1=cat["q1"],
                   qd1=cat["qd1"], segment=cat["segment"], split={"train": [0, n], "test": [n, n]}, meta=meta)


def combine(train_parts: list[Dataset], test: Dataset, meta: dict[str, Any]) -> Dataset:
    """One dataset whose training part is ``train_parts`` (in order) and whose test part is ``test``."""
    parts = [*train_parts, test]
    offset, arrays = 0, {f: [] for f in ARRAY_FIELDS}
    for part in parts:
        for f in ARRAY_FIELDS:
            value = getattr(part, f)
            arrays[f].append(value + offset if f == "segment" else value)
        offset += int(part.segment.max()) + 1 if part.n_samples else 0
    cat = {f: np.concatenate(v) for f, v in arrays.items()}
    n_train = sum(p.n_samples for p in train_parts)
    return Dataset(**cat, split={"train": [0, n_train], "test": [n_train, n_train + test.n_samples]},
                   meta={**meta, "dt": test.dt})


def refit_key(task: str, method: str, seed: int, cfg: dict, episodes: list[Path], episodes_only: bool = False) -> dict:
    """What a refit depends on: the run's data / model / train sections and the episodes' SHA-256
    (:func:`linn_bench.core.paths.refit_dir` hashes it)."""
    return {"task": task, "method": method, "seed": int(seed), "data": cfg["data"], "model": cfg["model"],
            "train": cfg["train"], "episodes_only": bool(episodes_only),
            "episodes_sha256": [checkpoint.file_sha256(find_episode(Path(p))) for p in episodes]}


def refit(task: str, method: str, seed: int, cfg: dict, episodes: list[Path], results_dir: Path,
          episodes_only: bool = False, out_dir: Path | None = None, progress: bool = True) -> tuple[Any, dict, Path]:
    """Fit ``method``'s model on recorded episodes (alone or added to the preset's training data).

    Args:
        task, method, seed: as for ``linn-bench train``; the seed drives initialisation and batches.
        cfg: the resolved run config (its ``data``, ``model`` and ``train`` sections are used).
        episodes: episode files or run directories.
        results_dir: root of the results tree (the preset's dataset cache, the default output folder).
        episodes_only: train on the episodes alone (default: preset training data + episodes).
        out_dir: where to write the checkpoint and ``train.json`` (default :func:`linn_bench.core.paths.refit_dir`).

    Returns:
        The model, its train.json and the folder written.
    """

    spec = get_method(method)
    if not spec.learned or spec.trained_as is not None:
        raise UsageError(f"method {method!r} does not train a model of its own")
    episodes = [Path(p) for p in episodes]
    recorded = episodes_dataset(episodes, task)
    preset = get_dataset(task, cfg["data"], seed, Path(results_dir), progress=progress)
    train_parts = [recorded] if episodes_only else [preset.part("train"), recorded]
    data = combine(train_parts, preset.part("test"),
                   {"task": task, "source": "episodes" if episodes_only else "preset + episodes",
                    "episodes": [str(p) for p in episodes]})
    key = refit_key(task, method, seed, cfg, episodes, episodes_only)
    folder = Path(out_dir) if out_dir is not None else refit_dir(results_dir, task, method, seed, key)
    model = spec.build_model(task, data.n_joints, cfg["model"])
    fit_info = training.fit(model, data, cfg["train"], seed, progress=progress)
    t0 = time.perf_counter()
    test = data.part("test")
    id_metrics = metrics.identification_metrics(model, test, task) if test.n_samples else {}
    id_metrics["train_tau_mse"] = float(np.mean(metrics.tau_metrics(model, data.part("train"))["test_tau_mse"]))
    id_metrics["recorded_tau_mse"] = float(np.mean(metrics.tau_metrics(model, recorded)["test_tau_mse"]))
    train_json = {
        "task": task, "method": method, "seed": int(seed), "config": key, "n_joints": data.n_joints,
        "n_test": test.n_samples, "n_recorded": recorded.n_samples,
        "training": {k: fit_info[k] for k in ("solver", "epochs", "n_train", "n_val", "train_loss",
                                              "best_val_loss", "stopped_early")},
        "timing": {"train_s": fit_info["train_s"], "seconds_per_epoch": fit_info["seconds_per_epoch"],
                   "metrics_s": time.perf_counter() - t0},
        "metrics": id_metrics, "versions": checkpoint.versions(),
    }
    checkpoint.save(model, folder, method=method, task=task, extra={"seed": int(seed), "refit": key})
    checkpoint.write_json(folder / "train.json", jsonable(train_json))
    return model, train_json, folder
