"""The Python API of linn-bench, for notebooks and scripts; the ``linn-bench`` command is a thin layer over it.

Names become objects once, here::

    from linn_bench import api

    spec = api.spec("two_joint", "linn", seed=0, overrides={"episode.duration": 5.0})
    result = api.run(spec, results_dir="results")
    print(result.status, result.metrics["tracking_rmse_final"])
    episode = result.episode()                    # the recorded MCAP, as arrays
    board = api.leaderboard("results")            # pandas.DataFrame, one row per task x method
    env = api.environment("panda", seed=0)        # the arm's dm-control environment

A method may be a built-in name, an installed plugin's name, or ``package.module:attribute``
(see ``docs/plugins.md``). Every function raises :class:`linn_bench.core.errors.UsageError`, one line
naming what was wrong and what is allowed, for bad input.
"""

from __future__ import annotations

import dataclasses
import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tasks
from linn_bench.core.errors import UsageError
from linn_bench.experiment import run as experiment
from linn_bench.experiment.spec import RunSpec
from linn_bench.methods.protocol import Method
from linn_bench.methods.registry import all_methods, get_method
from linn_bench.models.base import DynamicsModel
from linn_bench.reports import board as board_mod
from linn_bench.reports import render as render_mod
from linn_bench.sim.recording import Episode, find_episode, read_episode
from linn_bench.training import train as training
from tasks.arm import Arm

__all__ = ["Arm", "Method", "RunResult", "RunSpec", "TrainedModel", "arm", "arms", "environment", "leaderboard",
           "load_run", "method", "methods", "run", "spec", "train"]


def arms() -> dict[str, Arm]:
    """Every arm of the benchmark, by name."""
    return dict(tasks.ARMS)


def arm(name: str) -> Arm:
    """The arm of ``name`` (``two_joint``, ``three_joint``, ``ur5e``, ``panda``, ``iiwa14``)."""
    return tasks.get_arm(name)


def methods() -> dict[str, Method]:
    """Every method a name finds: the built-in ones and the installed plugins."""
    return all_methods()


def method(name: str) -> Method:
    """The method of a name, or of a plugin's ``package.module:attribute``."""
    return get_method(name)


def spec(arm: str | Arm, method: str | Method, seed: int = 0, overrides: Mapping[str, Any] | None = None,
         duration: float | None = None, name: str | None = None) -> RunSpec:
    """A checked run specification (:meth:`linn_bench.experiment.spec.RunSpec.build`).

    Args:
        arm, method: objects or names.
        seed: in [0, 2^32).
        overrides: dotted configuration keys to values, as ``--set`` takes them.
        duration: the episode's length in seconds.
        name: a name for the run's configuration folder instead of its hash.
    """
    return RunSpec.build(arm, method, seed, overrides, duration, name)


@dataclasses.dataclass(frozen=True)
class RunResult:
    """A finished run, as its ``result.json`` records it.

    Attributes:
        task, method, seed: what ran.
        status: ``"ok"`` or ``"diverged"`` (a diverged run is a result, with ``diverge_reason``).
        metrics: tracking and identification metrics (per-joint lists where a metric is per joint).
        config: the resolved configuration; ``config_hash`` names its folder.
        run_dir: the run's folder.
        timing: training seconds, episode wall seconds, controller microseconds per step.
        raw: the whole ``result.json``.
    """

    task: str
    method: str
    seed: int
    status: str
    metrics: dict[str, Any]
    config: dict[str, Any]
    config_hash: str
    run_dir: Path
    timing: dict[str, Any]
    raw: dict[str, Any]

    @property
    def ok(self) -> bool:
        """True when the episode ran to its end."""
        return self.status == "ok"

    @property
    def diverge_reason(self) -> str | None:
        """Why the loop stopped early, or None."""
        return self.raw.get("diverge_reason")

    @property
    def episode_path(self) -> Path | None:
        """The run's MCAP recording, or None when it was not recorded."""
        name = (self.raw.get("files") or {}).get("episode")
        return self.run_dir / name if name else None

    def episode(self) -> Episode:
        """The recorded episode (``/joint_state``, ``/command``, ... as arrays).

        Raises:
            UsageError: when the run was not recorded.
        """
        if self.episode_path is None:
            raise UsageError(f"{self.run_dir} holds no recording (episode.record was false)")
        return read_episode(self.episode_path)

    @classmethod
    def from_json(cls, result: dict[str, Any], run_dir: Path) -> "RunResult":
        """The result of a ``result.json`` dict whose run lives in ``run_dir``."""
        return cls(task=result["task"], method=result["method"], seed=int(result["seed"]), status=result["status"],
                   metrics=dict(result.get("metrics") or {}), config=dict(result.get("config") or {}),
                   config_hash=str(result.get("config_hash")), run_dir=Path(run_dir),
                   timing=dict(result.get("timing") or {}), raw=result)


def run(spec: RunSpec, results_dir: str | Path = "results", progress: bool = False) -> RunResult:
    """Run one tracking episode (collecting the data and training the model when the caches lack them).

    The run's folder is written whole or not at all: a failed or interrupted run never replaces a
    complete one (:func:`linn_bench.experiment.run.run`).
    """
    results_dir = Path(results_dir)
    result = experiment.run_spec(spec, results_dir, progress)
    return RunResult.from_json(result, results_dir / result["run_dir"])


def load_run(path: str | Path) -> RunResult:
    """A recorded run: its folder (``runs/<task>/<method>/<config>/seed<k>/``) or its ``result.json``.

    Raises:
        UsageError: when there is no readable ``result.json`` there.
    """
    path = Path(path)
    file = path / "result.json" if path.is_dir() else path
    try:
        result = json.loads(file.read_text())
    except (OSError, ValueError) as err:
        raise UsageError(f"{file}: not a readable result.json ({err})") from None
    problem = board_mod.check_result(result)
    if problem:
        raise UsageError(f"{file}: {problem}")
    return RunResult.from_json(result, file.parent)


@dataclasses.dataclass(frozen=True)
class TrainedModel:
    """A trained model and what its training recorded.

    Attributes:
        model: the torch model (:class:`linn_bench.models.base.DynamicsModel`).
        train_json: the training record (configuration, timing, offline identification scores).
        reused: True when it came from the cache.
    """

    model: DynamicsModel
    train_json: dict[str, Any]
    reused: bool


def train(spec: RunSpec, results_dir: str | Path = "results", progress: bool = False) -> TrainedModel:
    """The trained model of a learned method's run specification, from the cache or trained now.

    Raises:
        UsageError: for a method without a learned model.
    """
    if not spec.method.learned:
        raise UsageError(f"method {spec.method.name!r} has no learned model to train")
    model, train_json, reused = training.ensure_trained(spec.task, spec.method.name, spec.seed, spec.config_dict(),
                                                        Path(results_dir), progress)
    return TrainedModel(model, train_json, bool(reused))


def leaderboard(results_dir: str | Path = "results", every: bool = False, config: str | None = None):
    """The leaderboard as a ``pandas.DataFrame``: one row per task x method (x configuration).

    The same rows and columns as ``leaderboard.csv`` (per-joint means and deviations over seeds, then
    the scores with their bootstrap intervals: ``tracking_score_mean``, ``_lo``, ``_hi``, ``_n``, …), read
    from the ``result.json`` files under ``results_dir``; nothing is written.

    Args:
        every: every configuration, not only each task x method's default.
        config: only this configuration hash (or run name).
    """
    import pandas as pd

    board = board_mod.collect(Path(results_dir), every=every, config=config)
    return pd.read_csv(io.StringIO(render_mod.render_csv(board.rows)))


def environment(arm: str | Arm, task: str = "track", seed: int | None = None, **kwargs: Any):
    """The arm's dm-control environment (``task``: ``track`` or ``excite``); ``kwargs`` go to the task.

    Example: ``api.environment("two_joint", perturbation=tasks.PlantPerturbation(payload_kg=0.5))``.
    """
    name = arm.name if isinstance(arm, Arm) else tasks.get_arm(arm).name
    try:
        return tasks.load(name, task, seed=seed, **kwargs)
    except ValueError as err:
        raise UsageError(str(err)) from None


def episode(path: str | Path) -> Episode:
    """An episode recording, from its ``episode.mcap`` or its run folder."""
    return read_episode(find_episode(Path(path)))
