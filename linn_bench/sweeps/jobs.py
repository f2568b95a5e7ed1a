"""A sweep's jobs: the runs a spec expands to, each configuration resolved up front, and whether one is done.

A job is a pure function of its configuration that writes its normal run directory
(:func:`linn_bench.core.paths.run_dir`), so a job whose run directory holds a complete ``result.json``
with the same config hash is done (a sweep resumes by skipping it).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path
from typing import Any

from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.methods.registry import get_method
from linn_bench.sweeps.spec import SweepSpec


@dataclasses.dataclass
class Job:
    """One run of a sweep.

    Attributes:
        task, method, seed: what runs.
        overrides: ``[set]`` plus the grid point, as given to ``experiment.run``.
        point: the grid point alone.
        cfg: the resolved configuration.
        config_hash: :func:`linn_bench.core.paths.config_hash` of ``cfg``.
        run_dir: the run directory, relative to the results directory.
        train_key: the model cache entry it needs (relative path), or None for a method without a model.
        reference: the run goes into the reference tree (``sweep --into reference``), not the user's.
    """

    task: str
    method: str
    seed: int
    overrides: dict[str, Any]
    point: dict[str, Any]
    cfg: dict[str, Any]
    config_hash: str
    run_dir: str
    train_key: str | None
    reference: bool = False

    @property
    def label(self) -> str:
        """``task/method/seed<k>`` plus the grid point."""
        point = " ".join(f"{k}={json.dumps(v)}" for k, v in self.point.items())
        return f"{self.task}/{self.method}/seed{self.seed}" + (f" {point}" if point else "")

    def payload(self) -> dict[str, Any]:
        """What a worker needs to run it."""
        # the method's ref, not its name: a worker finds a plugin given as package.module:attribute by it
        out = {"task": self.task, "method": get_method(self.method).ref, "seed": self.seed, "overrides": self.overrides}
        return {**out, "reference": True} if self.reference else out


#: The most jobs a spec may expand to unless the caller raises it (``sweep --max-jobs``): resolving
#: a configuration takes about 50 µs, so a spec of millions of jobs would sit silent for minutes.
MAX_JOBS = 100_000


def count_jobs(spec: SweepSpec) -> int:
    """How many jobs ``spec`` expands to at most, counted without resolving any configuration
    (jobs that resolve to the same configuration are one job, so :func:`expand` may give fewer)."""
    total = 0
    for task in spec.tasks:
        for block in spec.grid:
            if block.tasks is not None and task not in block.tasks:
                continue
            points = math.prod(len(v) for v in block.axes.values())
            for method in spec.methods:
                once = spec.seed_independent_once and get_method(method).seed_independent
                total += points * (1 if once else len(spec.seeds))
    return total


def check_job_count(spec: SweepSpec, max_jobs: int | None = MAX_JOBS) -> int:
    """:func:`count_jobs`, refused above ``max_jobs`` (None: no limit).

    Raises:
        UsageError: naming the count, the limit and how to raise it.
    """
    n = count_jobs(spec)
    if max_jobs is not None and n > max_jobs:
        raise UsageError(f"sweep {spec.name}: the spec expands to {n:,} jobs, more than the limit of {max_jobs:,}; "
                         f"split it into smaller sweeps, or pass --max-jobs {n} to run them all")
    return n


def expand(spec: SweepSpec, results_dir: Path, max_jobs: int | None = MAX_JOBS, reference: bool = False) -> list[Job]:
    """Every job of ``spec``, each configuration resolved (and so validated) now.

    Args:
        spec: the sweep.
        results_dir: root of the results tree the run directories and model cache entries are under.
        max_jobs: refuse a spec of more jobs than this (:func:`check_job_count`) before resolving any;
            None: no limit.
        reference: the runs go into the reference tree (:func:`linn_bench.core.paths.run_dir`).

    Returns:
        One job per task, grid point, method and seed, in that order; a job whose configuration
        another job has already (same task, method, seed and config hash) is left out.

    Raises:
        UsageError: naming the first job whose configuration is invalid, or when there are more than
            ``max_jobs``.
    """
    check_job_count(spec, max_jobs)
    results_dir = Path(results_dir)
    jobs: list[Job] = []
    seen: set[tuple[str, str, int, str]] = set()
    for task in spec.tasks:
        for block in spec.grid:
            if block.tasks is not None and task not in block.tasks:
                continue
            keys = list(block.axes)
            for values in itertools.product(*(block.axes[k] for k in keys)):
                point = dict(zip(keys, values))
                for method in spec.methods:
                    overrides = {**spec.set, **point}
                    try:
                        cfg = config.resolve(task, method, overrides)
                        if cfg["episode"]["duration"] <= 0:
                            raise UsageError(f"episode.duration must be > 0, got {cfg['episode']['duration']}")
                    except UsageError as err:
                        shown = " ".join(f"{k}={json.dumps(v)}" for k, v in overrides.items())
                        raise UsageError(f"sweep {spec.name}: job {task}/{method} ({shown or 'defaults'}): "
                                         f"{err}") from None
                    chash = paths.config_hash(cfg)
                    m = get_method(method)
                    seeds = spec.seeds[:1] if spec.seed_independent_once and m.seed_independent else spec.seeds
                    for seed in seeds:
                        if (task, method, seed, chash) in seen:
                            continue
                        seen.add((task, method, seed, chash))
                        run = paths.relative(paths.run_dir(results_dir, task, method, seed, cfg, reference=reference),
                                             results_dir)
                        train_key = None
                        if m.learned:
                            model = paths.model_dir(results_dir, task, m.model_method, seed, cfg)
                            train_key = paths.relative(model, results_dir)
                        jobs.append(Job(task, method, seed, overrides, point, cfg, chash, run, train_key, reference))
    return jobs


def is_complete(results_dir: Path, job: Job) -> bool:
    """True when the job's run directory holds a complete result.json of the same configuration."""
    result = read_result(Path(results_dir) / job.run_dir)
    if result is None or result.get("status") not in ("ok", "diverged"):
        return False
    stored = result.get("config_hash")
    if stored is None and isinstance(result.get("config"), dict):
        stored = paths.config_hash(result["config"])
    return stored == job.config_hash


def read_result(run_dir: Path) -> dict[str, Any] | None:
    """The run directory's result.json, or None when it is missing or not a complete JSON object."""
    try:
        result = json.loads((Path(run_dir) / "result.json").read_text())
    except (OSError, ValueError):
        return None
    return result if isinstance(result, dict) and "status" in result else None

