"""The reproduction's results, and the numbers read out of them over seeds.

:class:`Results` holds every run's ``result.json`` by (variant, task, method) and seed; the functions
turn them into (seeds, joints) arrays (:func:`metric`, :func:`heldout`, :func:`train_json_metric`)
and into the report's text (:func:`ms`, :func:`diverged_text`).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core import paths
from linn_bench.reproduction.plan import Job
from linn_bench.reproduction.verdicts import MACHINE, th


class Results:
    """Results by (variant, task, method) → {seed: result}.

    Attributes:
        by: the results (``result.json`` plus ``_run_dir``, ``_folder`` and ``_reused``).
        jobs: the first job of each (variant, task, method), for its command line.
        planned: how many runs were planned.
    """

    def __init__(self) -> None:
        self.by: dict[tuple[str, str, str], dict[int, dict]] = {}
        self.jobs: dict[tuple[str, str, str], Job] = {}
        self.planned = 0

    def add(self, job: Job, result: dict) -> None:
        """Record one run's result."""
        self.by.setdefault((job.variant, job.task, job.method), {})[job.seed] = result
        self.jobs.setdefault((job.variant, job.task, job.method), job)

    def get(self, variant: str, task: str, method: str) -> dict[int, dict]:
        """The results by seed of one (variant, task, method), empty if none finished."""
        return self.by.get((variant, task, method), {})

    def command(self, variant: str, task: str, method: str) -> str:
        """The command line of these runs, every seed in one ``--seed {0,1,2}``; ``—`` if unplanned."""
        job = self.jobs.get((variant, task, method))
        if job is None:
            return "—"
        seeds = sorted(self.get(variant, task, method))
        return job.command().replace(f"--seed {job.seed}", f"--seed {{{','.join(map(str, seeds))}}}" if len(seeds) > 1
                                     else f"--seed {job.seed}")

    def n_runs(self) -> int:
        """How many distinct run directories the results come from."""
        return len({r.get("_run_dir") for d in self.by.values() for r in d.values()})


def _stack(rows: list[np.ndarray | None]) -> np.ndarray:
    """Rows of per-joint values as one (rows, joints) array, NaN where a row is None."""
    width = max((len(r) for r in rows if r is not None), default=1)
    return np.array([r if r is not None else np.full(width, np.nan) for r in rows]) if rows else np.full((0, 1), np.nan)


def metric(results: dict[int, dict], key: str, section: str = "metrics", ok_only: bool = True) -> np.ndarray:
    """(seeds, joints) array of one metric over the seeds (NaN where absent; diverged runs NaN if ok_only)."""
    rows = []
    for seed in sorted(results):
        r = results[seed]
        value = (r.get(section) or {}).get(key)
        if value is None or (ok_only and r.get("status") != "ok"):
            rows.append(None)
            continue
        rows.append(np.atleast_1d(np.asarray(value, dtype=float)))
    return _stack(rows)


def heldout(heldout_scores: dict, variant: str, method: str, key: str) -> np.ndarray:
    """(seeds, joints) array of one held-out score of three_joint runs (see ``stages.heldout_scores``)."""
    rows = []
    for seed, scores in sorted(heldout_scores.get(f"{variant}|three_joint|{method}", {}).items()):
        value = scores.get(key)
        rows.append(np.asarray(value, dtype=float) if value is not None else None)
    return _stack(rows)


def read_train_json(result: dict, task: str, model_method: str) -> dict | None:
    """The train.json of the model a run used (the model cache entry of its configuration)."""
    folder, cfg = result.get("_folder"), result.get("config")
    if not folder or not isinstance(cfg, dict):
        return None
    path = paths.model_dir(Path(folder), task, model_method, int(result.get("seed", 0)), cfg) / "train.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def train_json_metric(by_seed: dict[int, dict], task: str, model_method: str, *keys: str) -> np.ndarray:
    """(seeds, joints) array of one entry (``keys``: its path) of the train.json of each run's model."""
    rows = []
    for seed in sorted(by_seed):
        tj = read_train_json(by_seed[seed], task, model_method)
        value: Any = tj
        for k in keys:
            value = value.get(k) if isinstance(value, dict) else None
        rows.append(np.atleast_1d(np.asarray(value, dtype=float)) if value is not None else None)
    return _stack(rows)


def finite_mean(x: np.ndarray) -> float:
    """The mean of the finite entries (NaN if none)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def per_joint_mean(x: np.ndarray) -> np.ndarray:
    """Per-joint mean over seeds of the finite entries (NaN for a joint without any)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    with np.errstate(all="ignore"):
        return np.array([np.nanmean(c) if np.isfinite(c).any() else np.nan for c in x.T])


def ms(x: np.ndarray, fmt: str = ".3g") -> str:
    """Per-joint mean ± std (ddof = 1) over seeds, joints separated by " / "."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if x.size == 0:
        return "—"
    parts = []
    for col in x.T:
        col = col[np.isfinite(col)]
        if not len(col):
            parts.append("—")
        elif len(col) == 1:
            parts.append(format(col[0], fmt))
        else:
            parts.append(f"{format(col.mean(), fmt)} ± {format(col.std(ddof=1), fmt)}")
    return " / ".join(parts)


def lost(result: dict) -> bool:
    """Whether a run that ran to the end lost the reference (final RMSE above the ``lost`` threshold)."""
    value = (result.get("metrics") or {}).get("tracking_rmse_final")
    if result.get("status") != "ok" or value is None:
        return False
    x = np.asarray(value, dtype=float)
    return bool(np.isfinite(x).any() and np.nanmax(x) > th("lost"))


def chaotic(result: dict) -> bool:
    """Whether a run's numbers are machine-dependent: it diverged (or failed) or lost the reference."""
    return result.get("status") != "ok" or lost(result)


def msr(results: dict[int, dict], key: str, fmt: str = ".3g", ok_only: bool = True, section: str = "metrics",
        cols: slice | None = None) -> str:
    """:func:`ms` of one metric over the runs (its joints ``cols``, all by default), marked machine-dependent
    (:data:`MACHINE`) when a run it includes diverged or lost the reference."""
    x = metric(results, key, section, ok_only)
    text = ms(x if cols is None or x.shape[1] < (cols.stop or 0) else x[:, cols], fmt)
    used = [r for r in results.values() if (r.get(section) or {}).get(key) is not None
            and (not ok_only or r.get("status") == "ok")]
    return text + (MACHINE if text != "—" and any(chaotic(r) for r in used) else "")


def n_diverged(results: dict[int, dict]) -> tuple[int, int]:
    """(diverged or failed, total)."""
    return sum(r.get("status") != "ok" for r in results.values()), len(results)


def diverged_text(results: dict[int, dict]) -> str:
    """How many runs diverged, when, and the first error: ``1/3 diverged (at 0.22 s)``."""
    bad = [r for r in results.values() if r.get("status") != "ok"]
    if not bad:
        return f"0/{len(results)} diverged"
    times = [r.get("diverged_at_s") for r in bad if r.get("diverged_at_s") is not None]
    when = f" (at {', '.join(f'{t:.2f}' for t in times)} s{MACHINE})" if times else ""
    errors = [r.get("error") for r in bad if r.get("status") == "error"]
    return f"{len(bad)}/{len(results)} diverged{when}" + (f"; error: {errors[0]}" if errors else "")
