"""The data facts behind the leaderboard's footnotes on three_joint (``baselines/explanations.py``).

The footnote for delan and lnn says the training data of both three_joint presets lie on one curve in
configuration space and the loop's reference lies off it, beyond every training sample. If a preset
or the reference changes, these fail and the footnote must be measured again.
"""

from __future__ import annotations

import numpy as np
import pytest

import tasks
from linn_bench.data import get_dataset
from linn_bench.experiment import config


@pytest.fixture(scope="module")
def three_joint(session_results):
    out = {}
    for preset in ("paper", "identifiable"):
        cfg = config.resolve("three_joint", "lnn", {"data.preset": preset})
        train = get_dataset("three_joint", cfg["data"], 0, session_results, progress=False).part("train")
        ref = tasks.SinusoidReference.build(3, **{k: cfg["reference"][k] for k in ("offset", "amplitude", "omega",
                                                                                   "phase")})
        out[preset] = train.q, ref.sample(np.arange(0.0, 20.0, 0.01))[0]
    return out


def _affine_residual(q: np.ndarray, fit_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals of q₃ on an affine function of q₂, fitted on ``fit_q`` and applied to ``q``."""
    X = np.c_[fit_q[:, 1], np.ones(len(fit_q))]
    coef = np.linalg.lstsq(X, fit_q[:, 2], rcond=None)[0]
    return fit_q[:, 2] - X @ coef, q[:, 2] - np.c_[q[:, 1], np.ones(len(q))] @ coef


@pytest.mark.parametrize("preset", ["paper", "identifiable"])
def test_three_joint_training_joints_move_in_phase_and_the_loop_leaves_their_curve(three_joint, preset):
    q_train, q_ref = three_joint[preset]
    corr = np.corrcoef(q_train.T)[np.triu_indices(3, 1)]
    assert corr.min() > 0.999
    spread, off = _affine_residual(q_ref, q_train)
    assert spread.std() < 0.02                       # rad: the data lie on one curve
    assert np.abs(off).min() > 10 * spread.std()     # the reference is off it all the time
    # joint 1's torque depends on (q₂, q₃): no training sample is near the reference there
    dist = np.sqrt(((q_ref[:, None, 1:] - q_train[None, ::2, 1:]) ** 2).sum(-1)).min(axis=1)
    assert dist.min() > 0.1
