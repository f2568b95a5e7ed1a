"""The fused control step (one regressor, one product, one outer-product update) equals the general one."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from linn_variants import SMALL, ids
from linn_variants import VARIANTS as _VARIANTS

from linn_bench.control import SlidingModeController
from linn_bench.experiment import config
from linn_bench.models import analytic
from linn_bench.models.linn import build

VARIANTS = _VARIANTS + [("three_joint", {"variant": "linear", "features": "eq21"})]
IDS = ids(VARIANTS)


def _model(task, cfg, activation="tanh"):
    torch.manual_seed(0)
    n = analytic.n_joints(task)
    model = build(task, n, {**cfg, **SMALL, "activation": activation})
    if cfg["variant"] != "convex":
        with torch.no_grad():
            model.nets["H"].out.bias.add_(3.0 * torch.eye(n).flatten())
    return model


@pytest.mark.parametrize("leak", ["zero", "offline"])
@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize(("task", "cfg"), VARIANTS, ids=IDS)
def test_fused_step_equals_the_general_step_over_an_episode(task, cfg, robust, leak):
    model = _model(task, cfg)
    control = {**config.resolve(task, "linn")["control"], "robust": robust, "leak": leak, "f": 3.0, "kappa": 0.2,
               "adapt": True}
    n = model.n_joints
    control["eps_N"] = [0.05] * n
    fast = SlidingModeController(control, model.control_model(), 0.01)
    slow = SlidingModeController(control, model.control_model(), 0.01, fused=False)
    assert fast.fused and not slow.fused
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-1, 1, n), rng.uniform(-1, 1, n)
    for k in range(200):  # a short closed loop on a toy double integrator, so the states depend on the weights
        t = 0.01 * k
        ref = (0.3 * np.sin(t + np.arange(n)), 0.3 * np.cos(t + np.arange(n)), -0.3 * np.sin(t + np.arange(n)))
        a, b = fast.compute(q, qd, *ref), slow.compute(q, qd, *ref)
        for field in ("e", "s", "s1", "s2", "p_hat", "tau", "H_hat"):
            np.testing.assert_allclose(getattr(a, field), getattr(b, field), rtol=1e-12, atol=1e-12)
        tau = a.tau.copy()
        fast.adapt()
        slow.adapt()
        for part in slow.model.weights:
            np.testing.assert_allclose(fast.model.weights[part], slow.model.weights[part], rtol=1e-12, atol=1e-12)
        qd = qd + 0.01 * np.clip(tau, -50, 50) / 5.0
        q = q + 0.01 * qd
    assert not np.allclose(fast.model.theta, model.control_model().theta)  # the weights did move


def test_fused_leaky_relu_mlp_equals_the_general_step():
    model = _model("two_joint", {"variant": "mlp", "features": "eq21"}, activation="leaky_relu")
    control = {**config.resolve("two_joint", "linn")["control"], "adapt": True, "normalize_mu": 0.3}
    fast = SlidingModeController(control, model.control_model(), 0.01)
    slow = SlidingModeController(control, model.control_model(), 0.01, fused=False)
    q, qd = np.array([0.2, -0.4]), np.array([0.5, 0.1])
    ref = (np.array([0.1, 0.0]), np.array([0.2, -0.1]), np.array([0.0, 0.3]))
    for _ in range(20):
        a, b = fast.compute(q, qd, *ref), slow.compute(q, qd, *ref)
        np.testing.assert_allclose(a.tau, b.tau, rtol=1e-12, atol=1e-12)
        fast.adapt()
        slow.adapt()
    np.testing.assert_allclose(fast.model.theta, slow.model.theta, rtol=1e-12, atol=1e-12)
