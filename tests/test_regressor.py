"""The exact regressor ``Y π = H q̈_r + C q̇_r + G + F`` and the Slotine–Li controller built on it."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

import tasks
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.control.regressor import ArmRegressor, true_parameters
from linn_bench.control.slotine_li import SlotineLiController, build, guess_parameters
from linn_bench.control.smc import SlidingModeController
from linn_bench.models import analytic
from linn_bench.sim.runner import run_tracking
from tasks import closed_form

ALL = tuple(tasks.ALL_DOMAINS)
CONTROL = {"Lambda": 5.0, "Kv": 20.0, "robust": True, "eps_N": 0.01, "gamma": 0.05, "f": 1.0, "kappa": 0.0,
           "leak": "zero", "adapt": True}


def _setup(arm: str):
    path = tasks.ALL_DOMAINS[arm].xml_path()
    model = mujoco.MjModel.from_xml_path(str(path))
    return model, ArmRegressor(path), true_parameters(model)


def _states(model, rng, count=25):
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.pi)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.pi)
    for _ in range(count):
        yield (rng.uniform(lo, hi), rng.uniform(-3, 3, model.nv), rng.uniform(-3, 3, model.nv),
               rng.uniform(-10, 10, model.nv))


@pytest.mark.parametrize("arm", ALL)
def test_regressor_identity_against_mujoco(arm):
    """``Y π`` equals MuJoCo's ``M q̈_r``, polarised bias ``C q̇_r + G`` and friction to 1e-9."""
    model, Y, theta = _setup(arm)
    plant = MujocoPlantModel(model)
    for q, qd, qd_r, qdd_r in _states(model, np.random.default_rng(0)):
        np.testing.assert_allclose(Y(q, qd, qd_r, qdd_r) @ theta, plant.torque(q, qd, qdd_r, qd_r), atol=1e-9, rtol=0)
        np.testing.assert_allclose(Y.mass_matrix(q, theta), plant.mass_matrix(q, qd), atol=1e-9, rtol=0)
    # with q̇_r = q̇ and q̈_r = q̈ it is the inverse dynamics, which MuJoCo's bias states directly
    data = mujoco.MjData(model)
    q, qd, _, qdd = next(_states(model, np.random.default_rng(1)))
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    expected = M @ qdd + data.qfrc_bias + model.dof_frictionloss * np.sign(qd)
    np.testing.assert_allclose(Y(q, qd, qd, qdd) @ theta, expected, atol=1e-9, rtol=0)


@pytest.mark.parametrize("task", ("two_joint", "three_joint"))
def test_regressor_identity_against_the_closed_form(task):
    """``Y π`` against ``analytic.py``: eq. (20)'s H, printed C and G, and the yaw–pitch–pitch arm."""
    model, Y, theta = _setup(task)
    for q, qd, qd_r, qdd_r in _states(model, np.random.default_rng(2)):
        expected = (analytic.H(task, q) @ qdd_r + analytic.C(task, q, qd) @ qd_r + analytic.G(task, q)
                    + analytic.friction(task, qd))
        np.testing.assert_allclose(Y(q, qd, qd_r, qdd_r) @ theta, expected, atol=1e-9, rtol=0)


def test_two_joint_parameters_give_the_papers_a():
    """The base parameters of eq. (20) are linear combinations of π: a1 = I1z + I2z + m2 l1², ... ."""
    _, _, theta = _setup("two_joint")
    m1, mc1, I1 = theta[0], theta[1], theta[6]  # joint axis y: I_yy about the joint
    m2, mc2, I2 = theta[10], theta[11], theta[16]
    l1 = 1.0
    a = [I1 + m2 * l1**2, I2, mc2 * l1, mc1 + m2 * l1, mc2]
    np.testing.assert_allclose(a, closed_form.TWO_JOINT_A, atol=1e-12)


def test_parameters_follow_a_payload_and_a_mass_scale():
    env = tasks.load("panda", "track", perturbation=tasks.PlantPerturbation(payload_kg=2.0, mass_scale=1.2))
    model = env.physics.model.ptr
    Y = ArmRegressor(tasks.panda.xml_path())
    theta = true_parameters(model)
    plant = MujocoPlantModel(model)
    for q, qd, qd_r, qdd_r in _states(model, np.random.default_rng(3), count=10):
        np.testing.assert_allclose(Y(q, qd, qd_r, qdd_r) @ theta, plant.torque(q, qd, qdd_r, qd_r), atol=1e-9, rtol=0)
    nominal = true_parameters(mujoco.MjModel.from_xml_path(str(tasks.panda.xml_path())))
    assert theta[0::10][:7].sum() == pytest.approx(1.2 * nominal[0::10][:7].sum() + 2.0)


@pytest.mark.parametrize("arm", ALL)
def test_slotine_li_with_the_true_parameters_is_the_oracle(arm):
    model, Y, theta = _setup(arm)
    n = model.nv
    oracle = SlidingModeController({**CONTROL, "adapt": False}, MujocoPlantModel(model), dt=0.01)
    sl = SlotineLiController(CONTROL, Y, theta, dt=0.01)
    for q, qd, qd_ref, qdd_ref in _states(model, np.random.default_rng(4), count=10):
        q_ref = q + np.random.default_rng(5).uniform(-0.1, 0.1, n)
        a = oracle.compute(q, qd, q_ref, qd_ref, qdd_ref)
        b = sl.compute(q, qd, q_ref, qd_ref, qdd_ref)
        np.testing.assert_allclose(b.p_hat, a.p_hat, atol=1e-9, rtol=0)
        np.testing.assert_allclose(b.tau, a.tau, atol=1e-9, rtol=0)


def test_update_law_is_gamma_Y_transpose_s_with_the_e_modification():
    model, Y, theta = _setup("three_joint")
    guess = guess_parameters(model)
    np.testing.assert_allclose(guess[:30], 0.8 * theta[:30])
    np.testing.assert_allclose(guess[30:], theta[30:])  # armature and friction are not guessed wrong
    gamma = np.linspace(0.5, 2.0, Y.n_params)
    q, qd, q_ref = np.array([0.1, 0.4, -0.3]), np.array([0.2, -0.1, 0.3]), np.array([0.2, 0.5, -0.1])
    zero = np.zeros(3)
    for kappa, leak, anchor in ((0.0, "zero", 0 * guess), (0.3, "zero", 0 * guess), (0.3, "offline", guess)):
        ctrl = SlotineLiController({**CONTROL, "Gamma": gamma.tolist(), "kappa": kappa, "leak": leak}, Y, guess, 0.01)
        info = ctrl.compute(q, qd, q_ref, zero, zero)
        Ymat = Y(q, qd, info.s2, info.s1)
        ctrl.theta[:] += 0.1  # move off the anchor so that the leak is visible
        before = ctrl.theta.copy()
        ctrl.adapt()
        expected = before + 0.01 * gamma * (Ymat.T @ info.s - kappa * np.linalg.norm(info.s) * (before - anchor))
        np.testing.assert_allclose(ctrl.theta, expected, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ctrl.model.theta, ctrl.theta)  # the model views the live estimate


def _cfg(arm: str, duration: float) -> dict:
    module = tasks.ALL_DOMAINS[arm]
    n = module.N_JOINTS
    return {"reference": module.DEFAULT_REFERENCE, "initial": {"q": list(module.DEFAULT_Q0), "qd": [0.0] * n},
            "plant": {"payload_kg": 0.0, "mass_scale": 1.0, "friction_scale": 1.0},
            "episode": {"duration": duration, "q_bound": 2 * np.pi},
            "control": {"period": tasks.DEFAULT_CONTROL_PERIOD}}


@pytest.mark.parametrize("arm", ALL)
def test_adaptation_from_the_wrong_guess_tracks_better_than_the_frozen_guess(arm):
    """Closed loop in the runner: the arm starts 20 % light; adapting π̂ beats keeping it."""
    cfg = _cfg(arm, 8.0)
    control = {**CONTROL, "Kv": 10.0, "robust": False}
    logs = {}
    for adapt in (True, False):
        ctrl = build(arm, {**control, "adapt": adapt}, dt=tasks.DEFAULT_CONTROL_PERIOD)
        logs[adapt] = run_tracking(arm, cfg, ctrl, seed=0, predictor=ctrl.model)
        assert logs[adapt].status == "ok"
    late = slice(-200, None)
    err = {k: np.sqrt(np.mean(log.e[late] ** 2)) for k, log in logs.items()}
    assert err[True] < 0.7 * err[False]
    # π̂ is not projected onto physically consistent parameters, so Ĥ may lose definiteness for a
    # step (iiwa14: 2 of 800); the runner records such a one-step prediction as NaN.
    assert np.mean(np.all(np.isfinite(logs[True].q_pred), axis=1)) > 0.99


@pytest.mark.parametrize("arm", ("panda", "ur5e", "iiwa14"))
def test_coriolis_of_the_regressor_is_christoffel_hdot_minus_2c_skew(arm):
    """The passivity property Slotine–Li's proof rests on: ``Ḣ − 2C`` is skew-symmetric."""
    model, Y, theta = _setup(arm)
    n, h = model.nv, 1e-6
    zero = np.zeros(n)
    for q, qd, _, _ in _states(model, np.random.default_rng(6), count=5):
        H_dot = (Y.mass_matrix(q + h * qd, theta) - Y.mass_matrix(q - h * qd, theta)) / (2 * h)
        base = Y(q, qd, zero, zero) @ theta  # G + F(q̇)
        C = np.stack([Y(q, qd, e, zero) @ theta - base for e in np.eye(n)], axis=1)
        N = H_dot - 2 * C
        np.testing.assert_allclose(N + N.T, 0.0, atol=1e-6)
        assert np.abs(C).max() > 1e-2  # not trivially zero


@pytest.mark.parametrize("arm", ALL)
def test_slotine_li_forward_dynamics_of_the_estimate_equals_the_regressor_path(arm):
    """The CRBA/RNEA path of :class:`SlotineLiModel` (the post-episode metrics') is ``Y π̂`` solved for q̈,
    for a wrong estimate (the ×0.8 guess with perturbed friction), one state and a batch; a zero mass
    falls back to the regressor path."""
    from linn_bench.control.slotine_li import SlotineLiModel
    from linn_bench.models.base import ControlModel

    model, Y, _ = _setup(arm)
    n = model.nv
    theta = guess_parameters(model)
    theta[-2 * n:] += 0.05
    sl = SlotineLiModel(Y, theta)
    rng = np.random.default_rng(6)
    states = list(_states(model, rng, count=8))
    q, qd, tau = (np.array([s[i] for s in states]) for i in (0, 1, 3))
    expected = np.array([ControlModel.forward(sl, *x) for x in zip(q, qd, tau)])  # H and Y π̂ from the regressor
    for i in range(len(q)):
        np.testing.assert_allclose(sl.mass_matrix(q[i], qd[i]), Y.mass_matrix(q[i], theta), atol=1e-10, rtol=1e-10)
        np.testing.assert_allclose(sl.forward(q[i], qd[i], tau[i]), expected[i], atol=1e-8, rtol=1e-8)
        np.testing.assert_allclose(sl.forward_unchecked(q[i], qd[i], tau[i])[0], expected[i], atol=1e-8, rtol=1e-8)
    qdd, H = sl.forward_batch(q, qd, tau)
    np.testing.assert_allclose(qdd, expected, atol=1e-8, rtol=1e-8)
    np.testing.assert_allclose(H @ qdd[..., None], (tau - np.array([sl.torque(a, b, np.zeros(n), b)
                                                                   for a, b in zip(q, qd)]))[..., None], atol=1e-8)
    theta[0] = 0.0  # a massless first link: no pinocchio inertia, the regressor path
    assert sl._estimated_arm() is None
    np.testing.assert_allclose(sl.forward(q[0], qd[0], tau[0]), ControlModel.forward(sl, q[0], qd[0], tau[0]))


@pytest.mark.parametrize("task", ("two_joint", "three_joint"))
def test_slotine_li_forward_with_the_true_parameters_is_the_closed_form(task):
    from linn_bench.control.slotine_li import SlotineLiModel

    model, Y, theta = _setup(task)
    sl = SlotineLiModel(Y, theta)
    for q, qd, _, tau in _states(model, np.random.default_rng(7), count=10):
        rhs = tau - analytic.C(task, q, qd) @ qd - analytic.G(task, q) - analytic.friction(task, qd)
        np.testing.assert_allclose(sl.forward(q, qd, tau), np.linalg.solve(analytic.H(task, q), rhs), atol=1e-7, rtol=1e-7)
