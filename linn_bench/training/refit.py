"""Fitting a model offline on recorded closed-loop episodes (issue 9, item 4; the paper's closing remark).

``linn-bench train TASK --method M --episodes RUN_DIR_OR_MCAP ...`` reads each episode's
``/joint_state`` (q, qd at every control step) and ``/command`` (the torque held over that step)
through :func:`linn_bench.sim.recording.read_episode`, turns consecutive steps into samples exactly like
the collected datasets (midpoint state, interval-mean acceleration, DESIGN §3), and fits the model
on them alone (``--episodes-only``) or added to the preset's training data. The test part is always
the preset's (a held-out trajectory), so the refit and the offline model are scored on the same data.
The result is a checkpoint folder that ``--set control.init_from=<folder>`` starts a run from.

Every episode is checked before any work (:func:`episodes_dataset`): it must be of the arm being fitted
(its ``task`` and its number of joints) and complete (closed by its writer as ``complete`` or
``diverged``, not cut short or truncated). A sample pairs a state transition with the torque the arm
got over it (``tau_applied``); samples at or after a divergence and samples whose torque a limit cut
(saturated on any joint: the recorded mark, or, for a recording older than that mark, the command
checked against the arm's ``ctrlrange``) are dropped, with one warning line per episode saying how
many; an episode with nothing left is an error naming its file.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

import tasks
from linn_bench.core.dataset import ARRAY_FIELDS, Dataset
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import jsonable
from linn_bench.core.paths import refit_dir
from linn_bench.core.text import warn
from linn_bench.data import get_dataset
from linn_bench.methods.registry import get_method
from linn_bench.metrics import identification as metrics
from linn_bench.sim.actuation import command_torque, ctrl_saturation
from linn_bench.sim.recording import COMPLETE_STATUSES, Episode, find_episode, read_episode
from linn_bench.training import checkpoint
from linn_bench.training import train as training


def _times_match(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, atol=1e-9))


def check_episode(path: Path, task: str | None = None) -> Episode:
    """Read one recorded episode and check it can be fitted on: of ``task`` (when given), complete.

    Raises:
        UsageError: one line naming the file, when it is of another arm, was cut short or truncated,
            or lacks the channels.
    """
    file = find_episode(Path(path))
    with warnings.catch_warnings():  # a truncated file is refused below, in one line
        warnings.simplefilter("ignore")
        episode = read_episode(file)
    status = (episode.end or {}).get("status")
    if not episode.complete or status not in COMPLETE_STATUSES:
        what = "is truncated (its writer never closed it)" if not episode.complete or status is None \
            else f"was cut short (status {status!r})"
        raise UsageError(f"{file} {what}; train --episodes takes complete recordings only")
    if task is not None:
        recorded = episode.metadata.get("task")
        if recorded is None:
            raise UsageError(f"{file} does not say which arm it is of (no 'task' in its run metadata); "
                             f"train --episodes takes recordings of {task} only")
        if recorded != task:
            raise UsageError(f"{file} is an episode of {recorded!r}, not {task!r}")
    state = episode.channel("/joint_state")
    command_torque(episode)  # raises when /command is missing
    if task is not None and state["q"].ndim == 2 and state["q"].shape[1] != tasks.get_arm(task).n_joints:
        raise UsageError(f"{file}: its /joint_state has {state['q'].shape[1]} joints, {task} has "
                         f"{tasks.get_arm(task).n_joints}")
    return episode


def _saturated(episode: Episode, task: str | None) -> np.ndarray | None:
    """Per step, whether a limit cut the torque on any joint (None: not known)."""
    torque = command_torque(episode)
    if torque.saturated is not None:
        return torque.saturated.any(axis=1)
    task = task or episode.metadata.get("task")
    if task is None:
        return None
    model = mujoco.MjModel.from_xml_path(str(tasks.get_arm(task).xml_path()))
    return ctrl_saturation(model, torque.commanded).any(axis=1)


def episode_samples(path: Path, task: str | None = None, segment: int = 0,
                    episode: Episode | None = None) -> dict[str, np.ndarray]:
    """The samples of one recorded episode: start state, applied torque and end state of every step.

    Samples at or after the divergence of a diverged episode and samples with a saturated torque are
    dropped (one warning line says how many); so are a data-collection episode's restarts and
    non-finite rows.

    Args:
        path: an ``episode.mcap`` or a run directory holding one.
        task: when given, the episode must be of this task.
        segment: the segment id given to this episode's samples.
        episode: the episode already read and checked (:func:`check_episode`) from ``path``.

    Raises:
        UsageError: when the file lacks the channels, is of another task, is incomplete, or has no
            sample left.
    """
    episode = episode if episode is not None else check_episode(path, task)
    file = episode.path
    state, torque = episode.channel("/joint_state"), command_torque(episode)
    t, q, qd, tau = state["t"], state["q"], state["qd"], torque.applied
    if not _times_match(t, torque.t):
        raise UsageError(f"{file}: /joint_state and /command are not logged at the same times")
    keep = np.ones(len(t) - 1, dtype=bool) if len(t) > 1 else np.zeros(0, dtype=bool)
    if "/excitation" in episode.channels:  # a data-collection episode: drop the steps that restarted the arm
        keep &= episode.channels["/excitation"]["restarted"][:-1] == 0
    rows = {"t": t[:-1], "q0": q[:-1], "qd0": qd[:-1], "tau": tau[:-1], "q1": q[1:], "qd1": qd[1:]}
    finite = np.all(np.isfinite(np.concatenate([rows["q0"], rows["qd0"], rows["tau"], rows["q1"], rows["qd1"]],
                                               axis=1)), axis=1) if len(t) > 1 else keep
    keep &= finite
    if len(t) < 2:
        raise UsageError(f"{file} holds no complete control step (it needs at least two /joint_state messages)")
    dropped, total = [], 0
    end = episode.end or {}
    if end.get("status") == "diverged":
        at = float(end["diverged_at_s"]) if "diverged_at_s" in end else float(t[-1])
        after = keep & (rows["t"] >= at - 1e-9)
        keep &= ~after
        if after.any():
            dropped.append(f"{int(after.sum())} at or after the divergence at {at:.6g} s")
            total += int(after.sum())
    saturated = _saturated(episode, episode.metadata.get("task", task))
    if saturated is not None:
        cut = keep & saturated[:-1]
        keep &= ~cut
        if cut.any():
            dropped.append(f"{int(cut.sum())} with a saturated torque")
            total += int(cut.sum())
    if dropped:
        warn(f"{file}: dropped {total} of its {len(t) - 1} samples ({' and '.join(dropped)})")
    if not keep.any():
        raise UsageError(f"{file}: no sample left to fit on (after dropping restarts, non-finite rows, "
                         "samples after a divergence and samples with a saturated torque)")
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
    checked = [check_episode(path, task) for path in paths]  # every file, before any work
    parts, seg = [], 0
    for path, episode in zip(paths, checked):
        rows = episode_samples(path, task, seg, episode)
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
