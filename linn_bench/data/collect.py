"""Collect datasets through the dm-control tasks, and cache them by a hash of their configuration."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

import tasks
from linn_bench.core import paths
from linn_bench.core.checks import check_joints, check_range
from linn_bench.core.dataset import Dataset
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import file_lock, lock_path, package_versions, remove_stale_temps
from linn_bench.core.text import warn
from linn_bench.data.presets import default_data_config, plan_episodes
from linn_bench.sim import runner
from linn_bench.sim.recording import EpisodeRecorder

FORMAT_VERSION = paths.DATASET_FORMAT


def resolve_data_config(task: str, data_config: dict | None) -> dict:
    """Fill a (possibly partial) data configuration from its preset's defaults, checking the keys.

    Raises:
        UsageError: for an unknown task, preset or key.
    """
    data_config = dict(data_config or {})
    base = default_data_config(task, data_config.get("preset"))
    unknown = sorted(set(data_config) - set(base))
    if unknown:
        raise UsageError(f"unknown data key(s) {', '.join(unknown)} for {task}/{base['preset']}; "
                         f"allowed: {', '.join(sorted(base))}")
    cfg = {**base, **data_config}
    check_data_config(task, cfg)
    return cfg


#: The data's sampling period (s): ``tasks.DATA_PERIOD`` where the control period is a setting, else
#: the one constant period.
DATA_PERIOD = float(getattr(tasks, "DATA_PERIOD", None) or getattr(tasks, "CONTROL_PERIOD"))
#: Range of each known data key: (low, high, low included, integer). Lists are checked element-wise.
DATA_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "n_samples": (2, 1_000_000, True, True),
    "bit_period": (DATA_PERIOD, 10.0, True, False),
    "qd_bound": (0.0, 1e3, False, False),
    "noise_std_q": (0.0, 10.0, True, False),
    "noise_std_qd": (0.0, 100.0, True, False),
    "setpoint_period": (DATA_PERIOD, 1e3, True, False),
    "nominal_mass_scale": (0.0, 100.0, False, False),
}
#: Per-joint data keys: (low, high).
DATA_JOINT_RANGES: dict[str, tuple[float, float]] = {
    "setpoint_range": (0.0, 10.0), "kp": (0.0, 1e5), "kd": (0.0, 1e4), "prbs_amplitude": (0.0, 1e4),
    "offset_deg": (-360.0, 360.0), "amplitude_deg": (0.0, 360.0), "dither_amplitude": (0.0, 1e4),
}


def check_data_config(task: str, cfg: dict) -> None:
    """Check a resolved data configuration: finite numbers, ranges, shapes, a split that leaves both parts.

    ``bit_period`` is at least one 10 ms sample, ``0 < n_train < n_samples``, ``levels`` is
    ``n_joints`` × 2, per-joint keys have one entry per joint, ``test_periods`` are among ``periods``
    and leave at least one for training.

    Raises:
        UsageError: naming the key and what is allowed.
    """
    n = tasks.get_arm(task).n_joints
    for key, value in cfg.items():
        if key in DATA_RANGES:
            lo, hi, closed, integer = DATA_RANGES[key]
            check_range(f"data.{key}", value, lo, hi, closed, integer)
        elif key in DATA_JOINT_RANGES:
            check_joints(f"data.{key}", value, n, *DATA_JOINT_RANGES[key])
    if "n_train" in cfg:
        if not isinstance(cfg.get("n_samples"), int):
            raise UsageError("data.n_train needs data.n_samples")
        n_train = cfg["n_train"]
        if not (isinstance(n_train, int) and not isinstance(n_train, bool) and 0 < n_train < cfg["n_samples"]):
            raise UsageError(f"data.n_train must be a whole number with 0 < n_train < data.n_samples = "
                             f"{cfg['n_samples']}, got {json.dumps(n_train)}")
    if "levels" in cfg:
        levels = cfg["levels"]
        ok = (isinstance(levels, list) and len(levels) == n
              and all(isinstance(row, list) and len(row) == 2 for row in levels)
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and abs(v) <= 1e4
                      for row in levels for v in row))
        if not ok:
            raise UsageError(f"data.levels must be {n} pairs [low, high] of finite torques (N m, |x| <= 1e4), "
                             f"one per joint, got {json.dumps(levels)}")
    if "periods" in cfg:
        periods = cfg["periods"]
        if not (isinstance(periods, list) and periods
                and all(isinstance(p, (int, float)) and not isinstance(p, bool) and np.isfinite(p)
                        and 2 * DATA_PERIOD <= p <= 600 for p in periods)):
            raise UsageError(f"data.periods must be a non-empty list of periods in [{2 * DATA_PERIOD:g}, 600] s, "
                             f"got {json.dumps(periods)}")
        tests = cfg.get("test_periods", [])
        # a test period is one of data.periods (held out of training) or an extra trajectory of its own
        if not (isinstance(tests, list) and all(isinstance(t, (int, float)) and not isinstance(t, bool)
                                                and np.isfinite(t) and 2 * tasks.DATA_PERIOD <= t <= 600 for t in tests)):
            raise UsageError(f"data.test_periods must be a list of periods in [{2 * tasks.DATA_PERIOD:g}, 600] s "
                             f"(some of data.periods, or extra trajectories), got {json.dumps(tests)}")
        if all(p in tests for p in periods):
            raise UsageError(f"data.test_periods {json.dumps(tests)} leave no period of data.periods for training")


def config_hash(task: str, cfg: dict, seed: int) -> str:
    """Short stable hash of what determines a dataset (:func:`linn_bench.core.paths.dataset_key`)."""
    return paths.dataset_key(task, cfg, seed)


def dataset_path(task: str, cfg: dict, seed: int, results_dir: Path) -> Path:
    """Where the cached dataset of this configuration lives (:func:`linn_bench.core.paths.dataset_path`)."""
    return paths.dataset_path(results_dir, task, cfg, seed)


def load_cached(task: str, cfg: dict, seed: int, path: Path, repair: bool = False) -> Dataset | None:
    """The dataset cached at ``path``, None when there is none or it is damaged.

    With ``repair`` (only under the entry's lock) a damaged entry is reported in one line and removed.
    """
    if not path.is_file() and not path.with_suffix(".json").is_file():
        return None
    try:
        dataset = Dataset.load(path)
        if dataset.meta.get("config") != cfg or dataset.meta.get("task") != task or dataset.meta.get("seed") != seed:
            raise ValueError(f"cannot read dataset {path}: its metadata does not match its configuration")
    except ValueError as err:
        if repair:
            reason = " ".join(str(err).split())
            warn(f"damaged dataset cache ({reason}); collecting it again")
            for stale in (path, path.with_suffix(".json")):
                stale.unlink(missing_ok=True)
        return None
    return dataset


def get_dataset(task: str, data_config: dict | None, seed: int, results_dir: Path, progress: bool = True,
                record: bool = True) -> Dataset:
    """Return the dataset of this configuration, collecting it only when the cache lacks it.

    Two processes that need the same dataset at once do not both collect it: the cache entry is
    guarded by a file lock beside it, and the cache is looked at again once the lock is held. A
    damaged entry (unreadable ``.npz``, bad CRC, metadata missing or not matching) is reported in
    one line on stderr and collected again.

    Args:
        task: an arm of ``tasks.ARMS``.
        data_config: a (partial) data configuration; missing keys take the preset's defaults.
        seed: seed of every random draw of the excitation.
        results_dir: root of the results tree; the dataset goes to ``datasets/<task>/``.
        progress: print a line to stderr when collecting.
        record: also write each collection episode to MCAP beside the dataset.
    """
    cfg = resolve_data_config(task, data_config)
    path = dataset_path(task, cfg, seed, results_dir)
    dataset = load_cached(task, cfg, seed, path)
    if dataset is not None:
        return dataset
    path.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(lock_path(path)):
        dataset = load_cached(task, cfg, seed, path, repair=True)  # another process may have collected it meanwhile
        if dataset is not None:
            return dataset
        remove_stale_temps(path.parent)
        if progress:
            print(f"collecting {task} dataset ({cfg['preset']} preset, seed {seed}) ...", file=sys.stderr, flush=True)
        dataset = collect(task, cfg, seed, mcap_dir=path.parent / path.stem if record else None)
        dataset.save(path)
    return dataset


def collect(task: str, cfg: dict, seed: int, mcap_dir: Path | None = None) -> Dataset:
    """Run the preset's episodes and assemble a dataset (not cached)."""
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
        except BaseException as err:
            if recorder is not None:
                status = "interrupted" if isinstance(err, (KeyboardInterrupt, SystemExit)) else "exception"
                recorder.close(status=status, error=f"{type(err).__name__}: {err}")
            if isinstance(err, RuntimeError) and "data collection kept only" in str(err):
                raise UsageError(f"{err} of episode {plan.label!r}: the arm kept leaving its bounds and restarting; "
                                 f"the data settings ({', '.join(f'{k}={v}' for k, v in cfg.items() if k != 'preset')}) "
                                 "drive it too hard (e.g. raise data.qd_bound or lower data.levels)") from None
            raise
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
    if tasks.get_arm(task).presets[cfg["preset"]].split == "test_periods":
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
    """An MCAP recorder for a collection episode."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return EpisodeRecorder(path, {"task": task, "method": "collect", "seed": seed, "config": {"data": cfg, "episode": label}})
