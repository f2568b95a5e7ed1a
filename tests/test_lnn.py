"""LNN: the Euler–Lagrange machinery against MuJoCo, the NumPy fast path, its configurations, learning."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import torch

import tasks
from baselines.euler_lagrange import (
    apply_inverse,
    euler_lagrange_terms,
    euler_lagrange_terms_func,
    hessian_penalty,
    lagrangian_forward,
    lagrangian_inverse,
)
from baselines.lnn import DEFAULTS, REFERENCE, build
from baselines.lnn_model import LNN
from linn_bench.core.errors import UsageError
from linn_bench.models import analytic
from tasks import closed_form

torch.set_num_threads(1)
F64 = torch.float64
A1, A2, A3, A4, A5 = 2.9, 0.76, 0.87, 3.04, 0.87  # eq. (20), written out independently
GRAV = 9.8


def two_joint_lagrangian(q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
    """``T − V`` of eq. (20) at a batch: ``T = ½ qdᵀ H(q) qd``, ``V = a4 g sin q1 + a5 g sin(q1 + q2)``.

    With q1 from the horizontal and positive q raising the arm, ``∂V/∂q`` is the paper's
    ``G = [a4 g cos q1 + a5 g cos(q1 + q2), a5 g cos(q1 + q2)]``.
    """
    c2 = torch.cos(q[..., 1])
    h11 = A1 + A2 + 2 * A3 * c2
    h12 = A2 + A3 * c2
    T = 0.5 * (h11 * qd[..., 0] ** 2 + 2 * h12 * qd[..., 0] * qd[..., 1] + A2 * qd[..., 1] ** 2)
    V = A4 * GRAV * torch.sin(q[..., 0]) + A5 * GRAV * torch.sin(q[..., 0] + q[..., 1])
    return T - V


def _random_states(seed: int, B: int, n: int = 2):
    rng = np.random.default_rng(seed)
    return (rng.uniform(-np.pi, np.pi, (B, n)), rng.uniform(-5, 5, (B, n)), rng.uniform(-60, 60, (B, n)))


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
                             solver=solver, damping=damping).detach().numpy()
    np.testing.assert_allclose(qdd, _mujoco_qacc(physics, q, qd, tau), rtol=0, atol=1e-8)


def test_analytic_lagrangian_inverse_matches_mujoco(physics):
    q, qd, qdd = _random_states(1, 30)
    tau = lagrangian_inverse(two_joint_lagrangian, *(torch.as_tensor(x) for x in (q, qd, qdd))).detach().numpy()
    m, d = physics.model.ptr, physics.data.ptr
    for i in range(q.shape[0]):
        d.qpos[:], d.qvel[:] = q[i], qd[i]
        mujoco.mj_forward(m, d)
        M = np.zeros((2, 2))
        mujoco.mj_fullM(m, d, M)
        np.testing.assert_allclose(tau[i], M @ qdd[i] + d.qfrc_bias, rtol=0, atol=1e-9)


def test_batched_autograd_terms_equal_the_per_sample_torch_func_ones():
    q, qd, _ = (torch.as_tensor(x) for x in _random_states(12, 7))
    for a, b in zip(euler_lagrange_terms(two_joint_lagrangian, q, qd),
                    euler_lagrange_terms_func(two_joint_lagrangian, q, qd)):
        torch.testing.assert_close(a, b, rtol=1e-12, atol=1e-12)
    model = _small_lnn(13, n=3)
    q, qd, qdd = (torch.as_tensor(x) for x in _random_states(14, 5, 3))
    g, A, H = euler_lagrange_terms_func(model.lagrangian, q, qd)
    expected = (H @ qdd[..., None] + A @ qd[..., None])[..., 0] - g
    torch.testing.assert_close(model.inverse_dynamics(q, qd, qdd), expected, rtol=1e-10, atol=1e-10)


def test_components_split_of_the_analytic_lagrangian():
    """With the exact L, H / c / G are eq. (20)'s: G = −∇_q L(q, 0) is the true gravity."""
    q, qd, _ = _random_states(2, 20)
    model = LNN(2)
    model.lagrangian = two_joint_lagrangian  # the machinery, fed the exact Lagrangian
    with torch.no_grad():  # the machinery turns autograd on inside
        comp = model.components(torch.as_tensor(q), torch.as_tensor(qd))
    C = closed_form.two_joint_C(q, qd)
    np.testing.assert_allclose(comp.H.numpy(), closed_form.two_joint_H(q), atol=1e-10)
    np.testing.assert_allclose(comp.c.numpy(), np.einsum("bij,bj->bi", C, qd), atol=1e-10)
    np.testing.assert_allclose(comp.G.numpy(), closed_form.two_joint_G(q), atol=1e-10)


def test_pinv_and_damped_solve():
    H = torch.tensor([[[2.0, 0.0], [0.0, 0.0]]], dtype=F64)  # singular: pinv gives the min-norm answer
    rhs = torch.tensor([[[4.0], [3.0]]], dtype=F64)
    np.testing.assert_allclose(apply_inverse(H, rhs, "pinv", 0.0).numpy().ravel(), [2.0, 0.0])
    np.testing.assert_allclose(apply_inverse(H, rhs, "damped", 1e-3).numpy().ravel(), [2.0 * 4 / (4 + 2e-3), 0.0])
    H = torch.tensor([[[2.0, 0.5], [0.5, 1.0]]], dtype=F64)
    expected = np.linalg.solve(H[0].numpy(), rhs[0].numpy())
    np.testing.assert_allclose(apply_inverse(H, rhs, "damped", 1e-12).numpy()[0], expected, atol=1e-9)
    # Tikhonov on the spectrum, λ = damping ‖H‖²_F / n: each singular value s becomes s / (s² + λ).
    d = 0.3
    Hd = torch.diag(torch.tensor([2.0, 0.5], dtype=F64))[None]
    lam = d * (4 + 0.25) / 2
    np.testing.assert_allclose(apply_inverse(Hd, rhs, "damped", d).numpy().ravel(),
                               [4.0 * 2 / (4 + lam), 3.0 * 0.5 / (0.25 + lam)])
    with pytest.raises(ValueError):
        LNN(2, solver="inverse")


def test_hessian_penalty_is_zero_above_the_floor_and_counts_the_shortfall():
    H = torch.tensor([[[2.0, 0.0], [0.0, 0.5]], [[1.0, 0.0], [0.0, -0.2]]], dtype=F64)
    assert float(hessian_penalty(H[:1], 0.1)) == 0.0
    np.testing.assert_allclose(float(hessian_penalty(H, 0.1, 2.0)), 0.5 * (0.3 / 2.0) ** 2)


def _small_lnn(seed: int, n: int = 2, **kw) -> LNN:
    torch.manual_seed(seed)
    model = LNN(n, **{"width": 32, **kw})
    model.qd_scale.copy_(torch.linspace(0.5, 3.0, n, dtype=F64))  # scaled inputs, as after prepare()
    model.l_scale.fill_(1.7)
    return model


@pytest.mark.parametrize("encoding", ["cos_sin", "wrap", "none"])
def test_numpy_fast_path_matches_torch(encoding):
    model = _small_lnn(3, depth=3, input=encoding)
    cm = model.control_model()
    q, qd, a = (torch.as_tensor(x) for x in _random_states(4, 6))
    v = torch.as_tensor(_random_states(5, 6)[1])
    comp = model.components(q, qd)
    dH = torch.func.vmap(torch.func.jacfwd(
        lambda q1, qd1: torch.func.hessian(lambda x, y: model.lagrangian(x[None], y[None])[0], 1)(q1, qd1), 0))(q, qd)
    C = closed_form.christoffel_C(dH.detach().numpy(), qd.numpy())  # Christoffel symbols of H(·, qd)
    r = comp.c.detach().numpy() - np.einsum("bij,bj->bi", C, qd.numpy())
    tau_ref = (np.einsum("bij,bj->bi", comp.H.detach().numpy(), a.numpy())
               + np.einsum("bij,bj->bi", C, v.numpy()) + r + comp.G.detach().numpy())
    inv_ref = model.inverse_dynamics(q, qd, a).detach().numpy()
    for i in range(6):
        x = [t[i].numpy() for t in (q, qd, a, v)]
        np.testing.assert_allclose(cm.torque(*x), tau_ref[i], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(cm.inverse(*x[:3]), inv_ref[i], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(cm.torque(x[0], x[1], x[2], x[1]), inv_ref[i], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(cm.mass_matrix(x[0], x[1]), comp.H[i].detach().numpy(), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(cm.gravity(x[0]), comp.G[i].detach().numpy(), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("encoding", ["cos_sin", "wrap"])
def test_angle_encodings_make_the_lagrangian_periodic_in_q(encoding):
    model = _small_lnn(10, input=encoding)
    q, qd, qdd = (torch.as_tensor(x) for x in _random_states(11, 6))
    shift = 2 * np.pi * torch.tensor([1.0, -2.0], dtype=F64)
    torch.testing.assert_close(model.inverse_dynamics(q + shift, qd, qdd), model.inverse_dynamics(q, qd, qdd),
                               rtol=1e-9, atol=1e-9)


def test_the_wrap_is_discontinuous_at_zero_and_cos_sin_is_not():
    """The reference's ``q mod 2π``: L jumps where q₁ crosses 0 (delan_character's q₁ does)."""
    qd = torch.tensor([[0.3, -0.2]] * 2, dtype=F64)
    q = torch.tensor([[-1e-9, 1.0], [1e-9, 1.0]], dtype=F64)
    wrap, smooth = _small_lnn(15, input="wrap"), _small_lnn(15, input="cos_sin")
    with torch.no_grad():
        jump_wrap = float((wrap.lagrangian(q, qd)[1] - wrap.lagrangian(q, qd)[0]).abs())
        jump_smooth = float((smooth.lagrangian(q, qd)[1] - smooth.lagrangian(q, qd)[0]).abs())
    assert jump_wrap > 1e-3 and jump_smooth < 1e-7


def test_prepare_sets_the_scales_and_normalisers():
    data = analytic.random_dataset("two_joint", 200, 0)
    model = LNN(2)
    model.prepare(data)
    np.testing.assert_allclose(model.qd_scale.numpy(), data.qd.std(0))
    np.testing.assert_allclose(model.tau_var.numpy(), data.tau.var(0))
    np.testing.assert_allclose(float(model.l_scale), np.mean(data.tau.std(0)))
    plain = LNN(2, scale_inputs=False)
    plain.prepare(data)
    assert float(plain.l_scale) == 1.0 and plain.qd_scale.tolist() == [1.0, 1.0]


def test_reference_initialisation():
    net = LNN(2, width=400, depth=3, input="wrap").net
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


@pytest.mark.parametrize("solver", ["pinv", "damped", "solve"])
@pytest.mark.parametrize("encoding", ["cos_sin", "wrap", "none"])
def test_batched_numpy_forward_matches_torch_and_the_one_state_path(solver, encoding):
    model = _small_lnn(3, depth=3, input=encoding, solver=solver, damping=0.5)
    cm = model.control_model()
    q, qd, tau = _random_states(11, 7)
    ref = model.forward_dynamics(*(torch.as_tensor(x) for x in (q, qd, tau))).detach().numpy()
    got, H = cm.forward_batch(q, qd, tau)
    assert H is None and got.shape == ref.shape
    np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-8)
    for i in range(len(q)):
        np.testing.assert_allclose(got[i], cm.forward(q[i], qd[i], tau[i]), rtol=1e-10, atol=1e-12)


def test_batched_numpy_forward_marks_rows_that_are_not_finite():
    cm = _small_lnn(3).control_model()
    q, qd, tau = _random_states(12, 4)
    tau[2] = np.nan
    got, _ = cm.forward_batch(q, qd, tau)
    assert np.isnan(got[2]).all() and np.isfinite(np.delete(got, 2, axis=0)).all()


def test_training_losses():
    q, qd, qdd, = (torch.as_tensor(x) for x in _random_states(7, 8))
    tau = torch.as_tensor(_random_states(17, 8)[2])
    ref = _small_lnn(6, **{**REFERENCE, "width": 32})
    torch.testing.assert_close(ref.training_loss(q, qd, qdd, tau), torch.mean((ref.forward_dynamics(q, qd, tau) - qdd) ** 2))
    fair = _small_lnn(6, hessian_reg=0.0)
    fair.tau_var.copy_(torch.tensor([4.0, 0.25], dtype=F64))
    err2 = (fair.inverse_dynamics(q, qd, qdd) - tau) ** 2
    torch.testing.assert_close(fair.training_loss(q, qd, qdd, tau), torch.mean(err2[:, 0] / 4 + err2[:, 1] / 0.25))
    reg = _small_lnn(6, hessian_reg=2.0, h_floor=0.1)
    reg.tau_var.copy_(fair.tau_var)
    H = reg.components(q, qd).H
    unit = reg.l_scale / torch.mean(reg.qd_scale**2)
    torch.testing.assert_close(reg.training_loss(q, qd, qdd, tau),
                               fair.training_loss(q, qd, qdd, tau) + 2.0 * hessian_penalty(H, 0.1, unit))


@pytest.mark.parametrize("encoding,activation,depth", [("cos_sin", "softplus", 2), ("cos_sin", "tanh", 3),
                                                      ("wrap", "softplus", 3), ("none", "tanh", 1)])
def test_forward_propagated_terms_equal_the_autograd_ones(encoding, activation, depth):
    """``LNN.terms`` / ``LNN.torque_terms`` (carried forward through the layers) against per-sample
    ``torch.func`` (``vmap(jacfwd(jacrev))``), batched double backward and the NumPy control model."""
    model = _small_lnn(21, n=3, depth=depth, input=encoding, activation=activation)
    q, qd, qdd = (torch.as_tensor(x) for x in _random_states(22, 9, 3))
    g, A, H = (t.detach() for t in euler_lagrange_terms_func(model.lagrangian, q, qd))
    for got, want in zip(model.terms(q, qd), (g, A, H)):
        torch.testing.assert_close(got.detach(), want, rtol=1e-10, atol=1e-10)
    tau, H2 = model.torque_terms(q, qd, qdd)
    torch.testing.assert_close(tau.detach(), (H @ qdd[..., None] + A @ qd[..., None])[..., 0] - g, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(tau.detach(), lagrangian_inverse(model.lagrangian, q, qd, qdd).detach(),
                               rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(H2.detach(), H, rtol=1e-10, atol=1e-10)
    assert model.torque_terms(q, qd, qdd, hessian_graph=False)[1].grad_fn is None
    cm = model.control_model()
    for i in range(q.shape[0]):
        np.testing.assert_allclose(cm.mass_matrix(q[i].numpy(), qd[i].numpy()), H[i].numpy(), rtol=1e-9, atol=1e-10)
        np.testing.assert_allclose(cm.inverse(q[i].numpy(), qd[i].numpy(), qdd[i].numpy()), tau[i].detach().numpy(),
                                   rtol=1e-9, atol=1e-9)


def _double_backward_loss(model: LNN, q, qd, qdd, tau) -> torch.Tensor:
    """The fair configuration's loss as written before the forward propagation: double backward for
    ``∇_q L, A, H``, the penalty always in the graph."""
    g, A, H = euler_lagrange_terms(model.lagrangian, q, qd)
    unit = model.l_scale / torch.mean(model.qd_scale**2)
    tau_hat = (H @ qdd[..., None] + A @ qd[..., None])[..., 0] - g
    err = torch.mean(torch.sum((tau_hat - tau) ** 2 / model.tau_var, dim=-1))
    return model.config()["hessian_reg"] * hessian_penalty(H, model.config()["h_floor"], unit) + err


@pytest.mark.parametrize("active", [True, False])
def test_training_loss_and_its_gradient_equal_the_double_backward_ones(active):
    """With the penalty active (a high floor) and inactive (a floor below every eigenvalue, where the
    penalty is left out of the graph), the loss and every weight gradient equal the double-backward ones."""
    q, qd, qdd = (torch.as_tensor(x) for x in _random_states(24, 16, 3))
    tau = torch.as_tensor(_random_states(25, 16, 3)[2])
    model = _small_lnn(23, n=3, hessian_reg=2.0, h_floor=10.0)
    if not active:  # softplus'' > 0 and nonnegative weights after the first layer: H is positive definite
        with torch.no_grad():
            for lin in model.net[1:]:
                lin.weight.abs_()
        lam = torch.linalg.eigvalsh(euler_lagrange_terms(model.lagrangian, q, qd)[2].detach())
        assert float(lam.min()) > 0
        model = _small_lnn(23, n=3, hessian_reg=2.0, h_floor=0.5 * float(lam.min()))
        with torch.no_grad():
            for lin in model.net[1:]:
                lin.weight.abs_()
    floor = model.config()["h_floor"]
    model.tau_var.copy_(torch.tensor([4.0, 0.25, 9.0], dtype=F64))
    batch = [q, qd, qdd, tau]
    params = list(model.parameters())
    got = model.training_loss(*batch)
    want = _double_backward_loss(model, *batch)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=0.0)
    for a, b in zip(torch.autograd.grad(got, params, allow_unused=True),
                    torch.autograd.grad(want, params, allow_unused=True)):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    H = euler_lagrange_terms(model.lagrangian, *batch[:2])[2].detach()
    unit = model.l_scale / torch.mean(model.qd_scale**2)
    assert (float(hessian_penalty(H, floor, unit)) > 0) == active


def test_build_configs_and_unknown_keys():
    cfg = build("two_joint", 2, {}).config()
    assert (cfg["config"], cfg["input"], cfg["loss"], cfg["solver"]) == ("fair", "cos_sin", "torque", "damped")
    ref = build("two_joint", 2, {"config": "reference"}).config()
    assert (ref["input"], ref["loss"], ref["solver"], ref["init"]) == ("wrap", "acceleration", "pinv", "lnn")
    assert set(DEFAULTS) == set(REFERENCE)
    with pytest.raises(UsageError):
        build("two_joint", 2, {"layers": 3})
    with pytest.raises(UsageError):
        build("two_joint", 2, {"config": "best"})
    with pytest.raises(ValueError, match="loss"):
        build("two_joint", 2, {"loss": "energy"})
    from linn_bench.experiment import config

    with pytest.raises(UsageError, match="model.loss"):
        config.check_learned("two_joint", "lnn", {"loss": "energy"}, {}, 2)


def test_named_reference_configuration_resolves_for_runs_and_identify():
    from linn_bench.experiment import config, identify

    fair = config.resolve("two_joint", "lnn")
    ref = config.resolve("two_joint", "lnn", {"model.config": "reference", "train.epochs": 3})
    assert fair["model"]["config"] == "fair" and fair["model"]["loss"] == "torque"
    assert (ref["model"]["config"], ref["model"]["solver"], ref["train"]["batch_size"], ref["train"]["epochs"]) == (
        "reference", "pinv", 100, 3)
    char = identify.resolve_identify_config("delan_character", "lnn", {"model.config": "reference"})
    assert char["model"]["input"] == "wrap" and char["train"]["epochs"] == 500
    with pytest.raises(UsageError, match="reference"):
        config.resolve("two_joint", "lnn", {"model.config": "nope"})


@pytest.mark.slow
def test_short_training_on_delan_character_beats_a_constant_predictor_by_100x(tmp_path):
    """The fair configuration, 40 epochs of the `identify` protocol (the full run has 400)."""
    from linn_bench.data.external import load_delan_character
    from linn_bench.experiment import identify

    data = load_delan_character()
    train, test = data.part("train"), data.part("test")
    constant = float(np.mean(np.sum((train.tau.mean(axis=0) - test.tau) ** 2, axis=1)))  # ≈ 1.25
    result = identify.identify("delan_character", "lnn", 0, tmp_path, {"train.epochs": 40}, progress=False)
    score = result["metrics"]["tau_sq_err_mean"]
    assert score * 100 < constant, (score, constant)
    assert result["config"]["model"]["config"] == "fair" and result["training"]["skipped_steps"] == 0
    assert len(result["metrics"]["test_tau_nmse"]) == 2
