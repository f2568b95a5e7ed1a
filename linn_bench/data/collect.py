"""Collect datasets through the dm-control tasks, and cache them by a hash of their configuration."""

from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

import tasks
from linn_bench.data.dataset import Dataset
from linn_bench.data.presets import default_data_config, plan_episodes
from linn_bench.errors import UsageError
from linn_bench.fileio import package_versions

FORMAT_VERSION = 1


def resolve_data_config(task: str, data_config: dict | None) -> dict:
    """Fill a (possibly partial) data configuration from its preset's defaults, checking the keys.

    Raises:
        UsageError: for an unknown task, preset or key.
    """
    data_config = dict(data_config or {})
    base = default_data_config(task, data_config.get("preset", "paper"))
    unknown = sorted(set(data_config) - set(base))
    if unknown:
        raise UsageError(f"unknown data key(s) {', '.join(unknown)} for {task}/{base['preset']}; "
                         f"allowed: {', '.join(sorted(base))}")
    return {**base, **data_config}


def config_hash(task: str, cfg: dict, seed: int) -> str:
    """Short stable hash of what determines a dataset."""
    blob = json.dumps({"task": task, "cfg": cfg, "seed": seed, "format": FORMAT_VERSION}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def dataset_path(task: str, cfg: dict, seed: int, results_dir: Path) -> Path:
    """Where the cached dataset of this configuration lives."""
    return Path(results_dir) / "datasets" / task / f"{cfg['preset']}-seed{seed}-{config_hash(task, cfg, seed)}.npz"


def get_dataset(task: str, data_config: dict | None, seed: int, results_dir: Path, progress: bool = True,
                record: bool = True) -> Dataset:
    """Return the dataset of this configuration, collecting it only when the cache lacks it.

    Args:
        task: ``two_joint`` or ``three_joint``.
        data_config: a (partial) data configuration; missing keys take the preset's defaults.
        seed: seed of every random draw of the excitation.
        results_dir: root of the results tree; the dataset goes to ``datasets/<task>/``.
        progress: print a line to stderr when collecting.
        record: also write each collection episode to MCAP beside the dataset.
    """
    cfg = resolve_data_config(task, data_config)
    path = dataset_path(task, cfg, seed, results_dir)
    if path.is_file() and path.with_suffix(".json").is_file():
        try:
            return Dataset.load(path)
        except ValueError:
            pass  # damaged cache: collect again
    if progress:
        print(f"collecting {task} dataset ({cfg['preset']} preset, seed {seed}) ...", file=sys.stderr, flush=True)
    dataset = collect(task, cfg, seed, mcap_dir=path.parent / path.stem if record else None)
    dataset.save(path)
    return dataset


def collect(task: str, cfg: dict, seed: int, mcap_dir: Path | None = None) -> Dataset:
    """Run the preset's episodes and assemble a dataset (not cached)."""
    from linn_bench import runner

    start = time.perf_counter()
    plans = plan_episodes(task, cfg, seed)
    test_labels = {f"T={p:g}s" for p in cfg.get("test_periods", [])}
    plans = sorted(plans, key=lambda p: p.label in test_labels)  # test episodes last: contiguous split
    logs, labels, seg_offset = [], [], 0
    for index, plan in enumerate(plans):
        recorder = None
        if mcap_dir is not None:
            recorder = _open_recorder(mcap_dir / f"episode{index}.mcap", task, seed, cfg, plan.label)
        try:
            log = runner.run_excitation(task, plan, seed=seed + 1000 * index, recorder=recorder)
        finally:
            if recorder is not None:
                recorder.close()
        log.segment = log.segment + seg_offset
        seg_offset = int(log.segment.max()) + 1 if len(log.segment) else seg_offset
        logs.append(log)
        labels.append(plan.label)
    cat = {k: np.concatenate([getattr(lg, k) for lg in logs]) for k in ("t", "q0", "qd0", "tau", "q1", "qd1", "segment")}
    dt = tasks.DATA_PERIOD
    rng = np.random.default_rng(seed + 7)
    for key, std_key in (("q0", "noise_std_q"), ("q1", "noise_std_q"), ("qd0", "noise_std_qd"), ("qd1", "noise_std_qd")):
        if cfg.get(std_key, 0.0) > 0:
            cat[key] = cat[key] + rng.normal(0.0, cfg[std_key], size=cat[key].shape)
    q = 0.5 * (cat["q0"] + cat["q1"])
    qd = 0.5 * (cat["qd0"] + cat["qd1"])
    qdd = (cat["qd1"] - cat["qd0"]) / dt
    n_total = len(q)
    if task == "three_joint":
        n_test = sum(len(lg.t) for lg, lab in zip(logs, labels) if lab in test_labels)
        n_train = n_total - n_test
    else:
        n_train = int(cfg["n_train"])
    meta = {
        "task": task,
        "seed": seed,
        "config": cfg,
        "dt": dt,
        "n_samples": n_total,
        "episodes": [{"label": lab, "samples": int(len(lg.t)), "restarts": int(lg.restarts)} for lg, lab in zip(logs, labels)],
        "restarts": int(sum(lg.restarts for lg in logs)),
        "ranges": {
            "q_min": q.min(axis=0).tolist(), "q_max": q.max(axis=0).tolist(),
            "qd_min": qd.min(axis=0).tolist(), "qd_max": qd.max(axis=0).tolist(),
        },
        "collect_s": time.perf_counter() - start,
        "versions": package_versions(),
        "qdd": "interval mean (qd1 - qd0) / dt paired with the midpoint state",
        "format": FORMAT_VERSION,
    }
    return Dataset(t=cat["t"], q=q, qd=qd, qdd=qdd, tau=cat["tau"], q0=cat["q0"], qd0=cat["qd0"], q1=cat["q1"],
                   qd1=cat["qd1"], segment=cat["segment"], split={"train": [0, n_train], "test": [n_train, n_total]},
                   meta=meta)


def _open_recorder(path: Path, task: str, seed: int, cfg: dict, label: str):
    """An MCAP recorder for a collection episode, or None while recording is unavailable."""
    try:
        from linn_bench.recording import EpisodeRecorder
    except ImportError:
        return None
    path.parent.mkdir(parents=True, exist_ok=True)
    return EpisodeRecorder(path, {"task": task, "method": "collect", "seed": seed, "config": {"data": cfg, "episode": label}})
