"""The closed-form models of linn_bench.models.analytic against MuJoCo's mass matrix and bias forces."""

from __future__ import annotations

import numpy as np
import pytest

import tasks
from linn_bench.models import analytic
from tasks import closed_form

N_STATES = 120


def _random_states(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (N_STATES, n)), rng.uniform(-5.0, 5.0, (N_STATES, n))


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_matches_mujoco(task: str) -> None:
    physics = tasks.load(task, "track").physics
    n = physics.n_joints
    q, qd = _random_states(n, seed=1)
    H = analytic.H(task, q)
    bias = np.einsum("bij,bj->bi", analytic.C(task, q, qd), qd) + analytic.G(task, q)
    for i in range(N_STATES):
        physics.set_state_qqd(q[i], qd[i])
        np.testing.assert_allclose(H[i], physics.mass_matrix(), rtol=0, atol=1e-9)
        np.testing.assert_allclose(bias[i], physics.bias(), rtol=0, atol=1e-9)
        physics.set_state_qqd(q[i], np.zeros(n))
        np.testing.assert_allclose(analytic.G(task, q[i]), physics.bias(), rtol=0, atol=1e-9)


def test_three_joint_parameters_match_mjcf() -> None:
    physics = tasks.load("three_joint", "track").physics
    p = closed_form.THREE_JOINT_PARAMS
    np.testing.assert_allclose(physics.named.model.body_mass[["upper_arm", "forearm"]], [p["m2"], p["m3"]])
    np.testing.assert_allclose(physics.named.model.body_inertia["base"][2], p["I1"])
    np.testing.assert_allclose(physics.named.model.dof_frictionloss, closed_form.FRICTION)
    assert physics.model.opt.gravity[2] == pytest.approx(-p["g"])


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_skew_symmetry(task: str) -> None:
    """dH/dt - 2C is skew-symmetric, with dH/dt = sum_k dH/dq_k qd_k from the closed-form dH."""
    n = analytic.n_joints(task)
    q, qd = _random_states(n, seed=2)
    Hdot = np.einsum("bijk,bk->bij", analytic.dH(task, q), qd)
    N = Hdot - 2 * analytic.C(task, q, qd)
    np.testing.assert_allclose(N, -np.swapaxes(N, -1, -2), atol=1e-12)


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_dH_matches_finite_differences(task: str) -> None:
    n = analytic.n_joints(task)
    q, _ = _random_states(n, seed=3)
    eps = 1e-6
    for k in range(n):
        step = np.zeros(n)
        step[k] = eps
        fd = (analytic.H(task, q + step) - analytic.H(task, q - step)) / (2 * eps)
        np.testing.assert_allclose(analytic.dH(task, q)[..., k], fd, atol=1e-7)


def test_two_joint_christoffel_equals_eq20() -> None:
    q, qd = _random_states(2, seed=4)
    np.testing.assert_allclose(closed_form.christoffel_C(closed_form.two_joint_dH(q), qd),
                               closed_form.two_joint_C(q, qd), atol=1e-12)


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_forward_inverts_inverse(task: str) -> None:
    n = analytic.n_joints(task)
    q, qd = _random_states(n, seed=5)
    qdd = np.random.default_rng(6).normal(size=q.shape)
    tau = analytic.inverse_dynamics(task, q, qd, qdd)
    np.testing.assert_allclose(analytic.forward_dynamics(task, q, qd, tau), qdd, atol=1e-9)
    model = analytic.AnalyticControlModel(task)
    np.testing.assert_allclose(model.forward(q[0], qd[0], tau[0]), qdd[0], atol=1e-9)
