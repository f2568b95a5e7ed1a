"""A sweep's cost model: estimated seconds of a dataset collection, a training and a run.

The scheduler (:mod:`linn_bench.sweeps.schedule`) starts the longest chains (a training and the runs
that need its model) first, so the cores stay busy until the end; only the order depends on these
estimates, never a result.
"""

from __future__ import annotations

from typing import Any

#: Estimated seconds of one dataset collection.
COLLECT_S = 5.0
#: Estimated seconds per training epoch of each Adam-fitted model method on a two-joint arm, one
#: quiet core (issue 12's measurements); scaled by n_joints / 2 and the configured epochs.
TRAIN_EPOCH_S = {"lnn": 0.15, "delan": 0.075, "linn-convex": 0.15, "linn-mlp": 0.15, "linn": 0.02}
#: Seconds a training spends besides its epochs (data, the identification metrics of train.json).
TRAIN_FIXED_S = 5.0
#: Estimated seconds per control step of a run's episode (with its model), by method.
RUN_STEP_S = {"lnn": 1.0e-3, "delan": 6e-4, "linn-mlp": 4e-4, "linn-convex": 2.5e-4, "linn-aug": 1.2e-4,
              "linn": 1.2e-4, "linn-offline": 1.2e-4, "oracle": 2e-4, "pd": 7e-5}
#: Seconds a run spends besides its episode's control steps (model loading, metrics, files).
RUN_FIXED_S = 3.0


def train_cost(cfg: dict[str, Any], model_method: str) -> float:
    """Estimated seconds of one training (the scheduler starts the longest chains first).

    Args:
        cfg: the resolved configuration of a run that needs the model.
        model_method: the method whose model is trained (``Method.model_method``).

    Returns:
        :data:`TRAIN_FIXED_S` for a least-squares fit; else that plus the method's seconds per epoch
        times the configured epochs, scaled by the arm's joints / 2.
    """
    train = cfg.get("train", {})
    if train.get("solver") == "lstsq":
        return TRAIN_FIXED_S
    n_joints = len(cfg.get("initial", {}).get("q", [0, 0]))
    epochs = float(train.get("epochs", 300))
    return TRAIN_FIXED_S + TRAIN_EPOCH_S.get(model_method, 0.15) * epochs * n_joints / 2


def run_cost(cfg: dict[str, Any], method: str) -> float:
    """Estimated seconds of one run: its control steps times the method's cost per step.

    Args:
        cfg: the run's resolved configuration (episode duration and control period).
        method: the run's method.

    Returns:
        :data:`RUN_FIXED_S` plus the episode's control steps times :data:`RUN_STEP_S` of the method.
    """
    steps = float(cfg["episode"]["duration"]) / float(cfg.get("control", {}).get("period", 0.01))
    return RUN_FIXED_S + RUN_STEP_S.get(method, 4e-4) * steps

