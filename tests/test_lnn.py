"""LNN: the Euler–Lagrange machinery against MuJoCo, the NumPy fast path, and learning."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch
from torch.func import jacfwd, vmap

import tasks
from baselines.lnn import LNN, apply_inverse, build, lagrangian_forward, lagrangian_inverse
from linn_bench import analytic
from linn_bench.errors import UsageError

torch.set_num_threads(1)
F64 = torch.float64
A1, A2, A3, A4, A5 = 2.9, 0.76, 0.87, 3.04, 0.87  # eq. (20), written out independently
GRAV = 9.8


def two_joint_lagrangian(q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
    """``T − V`` of eq. (20): ``T = ½ qdᵀ H(q) qd``, ``V = a4 g sin q1 + a5 g sin(q1 + q2)``.

    With q1 from the horizontal and positive q raising the arm, ``∂V/∂q`` is the paper's
    ``G = [a4 g cos q1 + a5 g cos(q1 + q2), a5 g cos(q1 + q2)]``.
    """
    c2 = torch.cos(q[1])
    h11 = A1 + A2 + 2 * A3 * c2
    h12 = A2 + A3 * c2
    T = 0.5 * (h11 * qd[0] ** 2 + 2 * h12 * qd[0] * qd[1] + A2 * qd[1] ** 2)
    V = A4 * GRAV * torch.sin(q[0]) + A5 * GRAV * torch.sin(q[0] + q[1])
    return T - V


def _random_states(seed: int, B: int):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (B, 2)), rng.uniform(-5, 5, (B, 2)), rng.uniform(-60, 60, (B, 2)))


@pytest.fixture(scope="module")
def physics():
    phys = tasks.load("two_joint", "track").physics
    phys.model.dof_frictionloss[:] = 0.0
    return phys


def _mujoco_qacc(physics, q, qd, tau) -> np.ndarray:
    m, d = physics.model.ptr, physics.data.ptr
    out = np.empty_like(q)
    for i in range(q.shape[0]):
        d.qpos[:] = q[i]
        d.qvel[:] = qd[i]
        d.ctrl[:] = 0.0
        d.qfrc_applied[:] = tau[i]
        mujoco.mj_forward(m, d)
        out[i] = d.qacc
    d.qfrc_applied[:] = 0.0
    return out


@pytest.mark.parametrize("solver", ["pinv", "solve", "damped"])
def test_analytic_lagrangian_reproduces_mujoco_forward_dynamics(physics, solver):
    q, qd, tau = _random_states(0, 50)
    damping = 1e-14 if solver == "damped" else 0.0
    qdd = lagrangian_forward(two_joint_lagrangian, *(torch.as_tensor(x) for x in (q, qd, tau)),
                             solver=solver, damping=damping).numpy()
    np.testing.assert_allclose(qdd, _mujoco_qacc(physics, q, qd, tau), rtol=0, atol=1e-8)


def test_analytic_lagrangian_inverse_matches_mujoco(physics):
    q, qd, qdd = _random_states(1, 30)
    tau = lagrangian_inverse(two_joint_lagrangian, *(torch.as_tensor(x) for x in (q, qd, qdd))).numpy()
    m, d = physics.model.ptr, physics.data.ptr
    for i in range(q.shape[0]):
        d.qpos[:], d.qvel[:] = q[i], qd[i]
        mujoco.mj_forward(m, d)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(tau[i], M @ qdd[i] + d.qfrc_bias, rtol=0, atol=1e-9)


def test_components_split_of_the_analytic_lagrangian():
    """With the exact L, H / c / G are eq. (20)'s: G = −∇_q L(q, 0) is the true gravity."""
    q, qd, _ = _random_states(2, 20)
    model = LNN(2)
    model.lagrangian = two_joint_lagrangian  # the machinery, fed the exact Lagrangian
    comp = model.components(torch.as_tensor(q), torch.as_tensor(qd))
    H = analytic.two_joint_H(q)
    C = analytic.two_joint_C(q, qd)
    np.testing.assert_allclose(comp.H.numpy(), H, atol=1e-10)
    np.testing.assert_allclose(comp.c.numpy(), np.einsum("bij,bj->bi", C, qd), atol=1e-10)
    np.testing.assert_allclose(comp.G.numpy(), analytic.two_joint_G(q), atol=1e-10)


def test_pinv_and_damped_solve():
    H = torch.tensor([[[2.0, 0.0], [0.0, 0.0]]], dtype=F64)  # singular: pinv gives the min-norm answer
    rhs = torch.tensor([[[4.0], [3.0]]], dtype=F64)
    np.testing.assert_allclose(apply_inverse(H, rhs, "pinv", 0.0).numpy().ravel(), [2.0, 0.0])
    H = torch.tensor([[[2.0, 0.5], [0.5, 1.0]]], dtype=F64)
    expected = np.linalg.solve(H[0].numpy(), rhs[0].numpy())
    np.testing.assert_allclose(apply_inverse(H, rhs, "damped", 1e-12).numpy()[0], expected, atol=1e-9)
    # Tikhonov on the spectrum: each singular value s becomes s / (s^2 + λ).
    lam = 0.3
    Hd = torch.diag(torch.tensor([2.0, 0.5], dtype=F64))[None]
    np.testing.assert_allclose(apply_inverse(Hd, rhs, "damped", lam).numpy().ravel(),
                               [4.0 * 2 / (4 + lam), 3.0 * 0.5 / (0.25 + lam)])
    with pytest.raises(ValueError):
        LNN(2, solver="inverse")


def _small_lnn(seed: int, **kw) -> LNN:
    torch.manual_seed(seed)
    return LNN(2, **{"width": 32, **kw})


@pytest.mark.parametrize("wrap", [True, False])
def test_numpy_fast_path_matches_torch_func(wrap):
    model = _small_lnn(3, depth=3, wrap_angles=wrap)
    cm = model.control_model()
    q, qd, a = (torch.as_tensor(x) for x in _random_states(4, 6))
    v = torch.as_tensor(_random_states(5, 6)[1])
    comp = model.components(q, qd)
    dH = vmap(jacfwd(lambda q1, qd1: torch.func.hessian(model.lagrangian, 1)(q1, qd1), 0))(q, qd)
    C = analytic.christoffel_C(dH.detach().numpy(), qd.numpy())  # Christoffel symbols of H(·, qd)
    r = comp.c.detach().numpy() - np.einsum("bij,bj->bi", C, qd.numpy())
    tau_ref = (np.einsum("bij,bj->bi", comp.H.detach().numpy(), a.numpy())
               + np.einsum("bij,bj->bi", C, v.numpy()) + r + comp.G.detach().numpy())
    inv_ref = model.inverse_dynamics(q, qd, a).detach().numpy()
    for i in range(6):
        x = [t[i].numpy() for t in (q, qd, a, v)]
        np.testing.assert_allclose(cm.torque(*x), tau_ref[i], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(cm.inverse(*x[:3]), inv_ref[i], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(cm.torque(x[0], x[1], x[2], x[1]), inv_ref[i], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(cm.mass_matrix(x[0], x[1]), comp.H[i].detach().numpy(), rtol=1e-10, atol=1e-12)


def test_angle_wrapping_makes_the_lagrangian_periodic_in_q():
    model = _small_lnn(10)
    plain = _small_lnn(10, wrap_angles=False)
    plain.load_state_dict(model.state_dict())
    q, qd, qdd = (torch.as_tensor(x) for x in _random_states(11, 6))
    shift = 2 * np.pi * torch.tensor([1.0, -2.0], dtype=F64)
    torch.testing.assert_close(model.inverse_dynamics(q + shift, qd, qdd), model.inverse_dynamics(q, qd, qdd),
                               rtol=1e-9, atol=1e-9)
    inside = torch.remainder(q, 2 * np.pi)  # where the wrap is the identity, the two models agree
    torch.testing.assert_close(model.inverse_dynamics(q, qd, qdd), plain.inverse_dynamics(inside, qd, qdd),
                               rtol=1e-12, atol=1e-12)
    assert build("two_joint", 2, {}).config()["wrap_angles"] is True


def test_reference_initialisation():
    net = LNN(2, width=400, depth=3).net
    torch.manual_seed(0)
    for lin in net:  # the generic trainer re-initialises through reset_parameters
        torch.nn.init.ones_(lin.weight)
        lin.reset_parameters()
    stds = [float(lin.weight.std()) for lin in net]
    expected = [2.2 / 400**0.5, 0.58 * 1 / 400**0.5, 0.58 * 2 / 400**0.5, 400 / 400**0.5]
    np.testing.assert_allclose(stds, expected, rtol=0.05)
    assert all(float(lin.bias.abs().max()) == 0.0 for lin in net)


@pytest.mark.parametrize("solver", ["pinv", "damped", "solve"])
def test_numpy_forward_matches_torch(solver):
    model = _small_lnn(8, solver=solver, damping=0.5)
    cm = model.control_model()
    q, qd, tau = (torch.as_tensor(x) for x in _random_states(9, 5))
    ref = model.forward_dynamics(q, qd, tau).detach().numpy()
    for i in range(5):
        np.testing.assert_allclose(cm.forward(q[i].numpy(), qd[i].numpy(), tau[i].numpy()), ref[i],
                                   rtol=1e-8, atol=1e-8)


def test_training_loss_is_the_forward_loss():
    model = _small_lnn(6)
    q, qd, tau = (torch.as_tensor(x) for x in _random_states(7, 8))
    qdd = torch.zeros_like(q)
    expected = torch.mean(model.forward_dynamics(q, qd, tau) ** 2)
    torch.testing.assert_close(model.training_loss(q, qd, qdd, tau), expected)


def test_build_defaults_and_unknown_keys():
    cfg = build("two_joint", 2, {}).config()
    assert (cfg["width"], cfg["depth"], cfg["activation"], cfg["solver"]) == (128, 2, "softplus", "pinv")
    assert cfg["init"] == "lnn"
    with pytest.raises(UsageError):
        build("two_joint", 2, {"layers": 3})


def test_trained_briefly_beats_a_constant_predictor():
    def samples(seed, B):
        rng = np.random.default_rng(seed)
        q = rng.uniform(-1.5, 1.5, (B, 2))
        qd = rng.uniform(-2, 2, (B, 2))
        tau = rng.uniform(-20, 60, (B, 2))
        qdd = analytic.forward_dynamics("two_joint", q, qd, tau, with_friction=False)
        return [torch.as_tensor(x) for x in (q, qd, qdd, tau)]

    # The damped solve: with H⁺ the first forward losses explode and training stalls on this data.
    train, test = samples(0, 200), samples(1, 100)
    model = _small_lnn(0, width=64, solver="damped", damping=1e-2, init="default")
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    for _ in range(120):
        opt.zero_grad()
        model.training_loss(*train).backward()
        opt.step()
    with torch.no_grad():
        mse = torch.mean((model.forward_dynamics(test[0], test[1], test[3]) - test[2]) ** 2).item()
    const = torch.mean((train[2].mean(0) - test[2]) ** 2).item()
    assert mse < 0.3 * const, (mse, const)
