"""A sweep's jobs: the runs a spec expands to, each configuration resolved up front, and whether one is done.

A job is a pure function of its configuration that writes its normal run directory
(:func:`linn_bench.core.paths.run_dir`), so a job whose run directory holds a complete ``result.json``
with the same config hash is done (a sweep resumes by skipping it).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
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

    @property
    def label(self) -> str:
        """``task/method/seed<k>`` plus the grid point."""
        point = " ".join(f"{k}={json.dumps(v)}" for k, v in self.point.items())
        return f"{self.task}/{self.method}/seed{self.seed}" + (f" {point}" if point else "")

    def payload(self) -> dict[str, Any]:
        """What a worker needs to run it."""
        # the method's ref, not its name: a worker finds a plugin given as package.module:attribute by it
        return {"task": self.task, "method": get_method(self.method).ref, "seed": self.seed, "overrides": self.overrides}


def expand(spec: SweepSpec, results_dir: Path) -> list[Job]:
    """Every job of ``spec``, each configuration resolved (and so validated) now.

    Args:
        spec: the sweep.
        results_dir: root of the results tree the run directories and model cache entries are under.

    Returns:
        One job per task, grid point, method and seed, in that order; a job whose configuration
        another job has already (same task, method, seed and config hash) is left out.

    Raises:
        UsageError: naming the first job whose configuration is invalid.
    """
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
                        run = paths.relative(paths.run_dir(results_dir, task, method, seed, cfg), results_dir)
                        train_key = None
                        if m.learned:
                            model = paths.model_dir(results_dir, task, m.model_method, seed, cfg)
                            train_key = paths.relative(model, results_dir)
                        jobs.append(Job(task, method, seed, overrides, point, cfg, chash, run, train_key))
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

