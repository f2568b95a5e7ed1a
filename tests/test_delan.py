"""DeLaN: its structure against autograd of its own Lagrangian, SPD H, the NumPy fast path, learning."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch.func import grad, jacfwd, vmap

from baselines.delan import DeLaN, build
from linn_bench.core.errors import UsageError
from linn_bench.models import analytic
from linn_bench.training import checkpoint
from tasks import closed_form

torch.set_num_threads(1)
F64 = torch.float64


def _model(seed: int, n: int = 2, scale: float = 1.0, **kw) -> DeLaN:
    torch.manual_seed(seed)
    m = DeLaN(n, **kw)
    if scale != 1.0:
        with torch.no_grad():
            for p in m.parameters():
                p.mul_(scale)
    return m


def _states(seed: int, B: int, n: int = 2) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return tuple(torch.randn(B, n, generator=g, dtype=F64) * s for s in (2.0, 3.0, 5.0))


def _autograd_terms(m: DeLaN, q: torch.Tensor, qd: torch.Tensor):
    """Euler–Lagrange of ``L = ½ qdᵀ H qd − V`` by autograd; only the nets' forward values are used."""
    def H_of(q1):
        L, _ = m.lower(q1[None])
        return (L @ L.transpose(-1, -2))[0]

    def lagrangian(q1, qd1):
        V, _ = m.potential(q1[None])
        return 0.5 * qd1 @ H_of(q1) @ qd1 - V[0]

    dL_dq = vmap(grad(lagrangian, 0))(q, qd)
    A = vmap(jacfwd(grad(lagrangian, 1), 0))(q, qd)  # A[i, j] = ∂²L / ∂qd_i ∂q_j
    dH = vmap(jacfwd(H_of))(q)  # dH[..., i, j, k] = ∂H_ij / ∂q_k
    V_grad = vmap(grad(lambda q1: m.potential(q1[None])[0][0]))(q)
    return dL_dq, A, dH, V_grad


@pytest.mark.parametrize("transform", ["cos_sin", "none"])
@pytest.mark.parametrize("n", [2, 3])
def test_c_and_g_equal_euler_lagrange_of_its_lagrangian(n, transform):
    m = _model(0, n, scale=1.5, input_transform=transform)
    q, qd, _ = _states(1, 16, n)
    comp = m.components(q, qd)
    dL_dq, A, dH, V_grad = _autograd_terms(m, q, qd)
    V_only = -V_grad  # ∂L/∂q at qd = 0
    coriolis = (A @ qd.unsqueeze(-1)).squeeze(-1) - (dL_dq - V_only)
    torch.testing.assert_close(comp.c, coriolis, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(comp.G, V_grad, rtol=1e-10, atol=1e-10)
    C_ref = closed_form.christoffel_C(dH.detach().numpy(), qd.numpy())
    np.testing.assert_allclose(comp.C.detach().numpy(), C_ref, rtol=1e-10, atol=1e-10)


def test_Hdot_minus_2C_is_skew():
    m = _model(2, 3)
    q, qd, _ = _states(3, 8, 3)
    comp = m.components(q, qd)
    _, _, dH, _ = _autograd_terms(m, q, qd)
    Hdot = torch.einsum("bijk,bk->bij", dH, qd)
    N = Hdot - 2 * comp.C
    torch.testing.assert_close(N, -N.transpose(-1, -2), rtol=0, atol=1e-10)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.floats(0.1, 5.0), n=st.integers(1, 4))
def test_H_is_symmetric_positive_definite(seed, scale, n):
    m = _model(seed, n, scale=scale)
    q, _, _ = _states(seed + 1, 32, n)
    q = q * scale
    H = m.components(q, torch.zeros_like(q)).H.detach()
    torch.testing.assert_close(H, H.transpose(-1, -2), rtol=0, atol=0)
    eig = torch.linalg.eigvalsh(H)
    # diag(L) >= epsilon, so det H >= epsilon^(2n) and H is positive definite.
    assert bool((eig > 0).all())
    assert bool((torch.linalg.det(H) >= 0.1 ** (2 * n) * (1 - 1e-9)).all())


@pytest.mark.parametrize("friction,transform", [(False, "cos_sin"), (True, "cos_sin"), (False, "none")])
def test_numpy_fast_path_matches_torch(friction, transform):
    m = _model(4, 2, scale=1.3, friction=friction, input_transform=transform)
    cm = m.control_model()
    q, qd, a = _states(5, 10)
    _, v, _ = _states(6, 10)
    comp = m.components(q, qd)
    tau = ((comp.H @ a.unsqueeze(-1)) + comp.C @ v.unsqueeze(-1)).squeeze(-1) + comp.G + comp.F
    for i in range(10):
        x = [t[i].numpy() for t in (q, qd, a, v)]
        np.testing.assert_allclose(cm.torque(*x), tau[i].detach().numpy(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(cm.mass_matrix(x[0], x[1]), comp.H[i].detach().numpy(), rtol=1e-12, atol=1e-12)
    ref = m.inverse_dynamics(q, qd, a).detach().numpy()
    np.testing.assert_allclose(cm.inverse(q[0].numpy(), qd[0].numpy(), a[0].numpy()), ref[0], rtol=1e-12, atol=1e-12)


def test_numpy_forward_matches_torch():
    m = _model(7, 2, scale=1.2)
    cm = m.control_model()
    q, qd, tau = _states(8, 6)
    ref = m.forward_dynamics(q, qd, tau).detach().numpy()
    for i in range(6):
        np.testing.assert_allclose(cm.forward(q[i].numpy(), qd[i].numpy(), tau[i].numpy()), ref[i],
                                   rtol=1e-10, atol=1e-10)


def test_input_transform_feeds_cos_sin_and_differentiates_through_it():
    """Both nets see [cos q, sin q]: H and V are 2π-periodic, and the hand Jacobian is autograd's."""
    m = _model(9, 2, scale=1.4)
    assert m.mass_net[0].in_features == 4 and m.potential_net[0].in_features == 4
    q, _, _ = _states(10, 8)
    shift = 2 * np.pi * torch.tensor([1.0, -3.0], dtype=F64)
    H0, dH0 = m.mass_and_derivatives(q)
    H1, dH1 = m.mass_and_derivatives(q + shift)
    torch.testing.assert_close(H1, H0, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(dH1, dH0, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(m.potential(q + shift)[1], m.potential(q)[1], rtol=1e-10, atol=1e-10)
    jac_L = vmap(jacfwd(lambda q1: m.lower(q1[None])[0][0]))(q)  # (B, n, n, k)
    torch.testing.assert_close(m.lower(q)[1], jac_L.permute(0, 3, 1, 2), rtol=1e-10, atol=1e-10)
    plain = _model(9, 2, input_transform="none")
    assert plain.mass_net[0].in_features == 2
    with pytest.raises(ValueError, match="input_transform"):
        DeLaN(2, input_transform="fourier")


def _dataset(B: int, seed: int) -> SimpleNamespace:
    q, qd, qdd, tau = (t.numpy() for t in _two_joint_samples(seed, B))
    return SimpleNamespace(q=q, qd=qd, qdd=qdd, tau=tau)


def test_loss_is_normalised_by_the_training_torque_variance_and_survives_a_checkpoint(tmp_path):
    m = build("two_joint", 2, {})
    train = _dataset(64, 11)
    m.prepare(train)
    var = np.var(train.tau, axis=0)
    np.testing.assert_allclose(m.tau_var.numpy(), var, rtol=1e-15)
    q, qd, qdd, tau = (torch.as_tensor(getattr(train, k)) for k in ("q", "qd", "qdd", "tau"))
    err2 = ((m.inverse_dynamics(q, qd, qdd) - tau) ** 2).detach().numpy()
    assert float(m.training_loss(q, qd, qdd, tau)) == pytest.approx(np.mean(np.sum(err2 / var, axis=1)), rel=1e-12)
    plain = build("two_joint", 2, {"normalise_loss": False})
    plain.load_state_dict(m.state_dict())
    assert float(plain.training_loss(q, qd, qdd, tau)) == pytest.approx(np.mean(err2), rel=1e-12)
    checkpoint.save(m, tmp_path, method="delan", task="two_joint")
    again = checkpoint.load(tmp_path, method="delan", task="two_joint")
    torch.testing.assert_close(again.tau_var, m.tau_var, rtol=0, atol=0)
    assert float(again.training_loss(q, qd, qdd, tau)) == pytest.approx(float(m.training_loss(q, qd, qdd, tau)))


def test_build_defaults_are_the_reference_and_reject_unknown_keys():
    m = build("two_joint", 2, {})
    cfg = m.config()
    assert (cfg["width"], cfg["depth"], cfg["activation"], cfg["friction"]) == (64, 2, "tanh", False)
    assert (cfg["input_transform"], cfg["normalise_loss"]) == ("cos_sin", True)
    assert len(m.mass_net) == 3 and m.mass_net[0].out_features == 64
    with pytest.raises(UsageError):
        build("two_joint", 2, {"widht": 3})


def _two_joint_samples(seed: int, B: int):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-np.pi, np.pi, (B, 2))
    qd = rng.uniform(-3, 3, (B, 2))
    qdd = rng.uniform(-10, 10, (B, 2))
    tau = analytic.inverse_dynamics("two_joint", q, qd, qdd, with_friction=False)
    return [torch.as_tensor(x) for x in (q, qd, qdd, tau)]


def test_trained_briefly_beats_a_constant_predictor():
    train, test = _two_joint_samples(0, 300), _two_joint_samples(1, 100)
    torch.manual_seed(0)
    m = DeLaN(2)
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    for _ in range(250):
        opt.zero_grad()
        loss = m.training_loss(*train)
        loss.backward()
        opt.step()
    with torch.no_grad():
        mse = torch.mean((m.inverse_dynamics(*test[:3]) - test[3]) ** 2).item()
    const = torch.mean((train[3].mean(0) - test[3]) ** 2).item()
    assert mse < 0.2 * const, (mse, const)


@pytest.mark.parametrize("transform", ["cos_sin", "none"])
@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_training_path_equals_the_components_path_values_and_gradients(n, friction, transform):
    """The inverse dynamics that trains (no ∂H/∂q tensors) is H qdd + c + g + F of :meth:`components`."""
    from linn_bench.models.base import DynamicsModel

    m = _model(12 + n, n, scale=1.5, friction=friction, input_transform=transform)
    q, qd, qdd = _states(13, 32, n)
    fast = m.inverse_dynamics(q, qd, qdd)
    slow = DynamicsModel.inverse_dynamics(m, q, qd, qdd)
    torch.testing.assert_close(fast, slow, rtol=1e-12, atol=1e-12)
    w = torch.randn(32, n, generator=torch.Generator().manual_seed(14), dtype=F64)
    params = list(m.parameters())  # V's output bias does not enter g = ∂V/∂q: no gradient in either
    g_fast = torch.autograd.grad((fast * w).sum(), params, allow_unused=True)
    g_slow = torch.autograd.grad((slow * w).sum(), params, allow_unused=True)
    assert sum(g is None for g in g_fast) == sum(g is None for g in g_slow) == 1
    for a, b in zip(g_fast, g_slow):
        if a is not None or b is not None:
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)


def test_float32_model_gives_the_float64_torques_to_single_precision():
    m64 = _model(15, 3, scale=1.2)
    m32 = DeLaN(3, dtype="float32")
    m32.load_state_dict({k: v.float() for k, v in m64.state_dict().items()})
    q, qd, qdd = _states(16, 64, 3)
    tau64 = m64.inverse_dynamics(q, qd, qdd).detach()
    tau32 = m32.inverse_dynamics(q, qd, qdd).detach()
    assert tau32.dtype == torch.float32
    err = float((tau32.double() - tau64).abs().max() / tau64.abs().max())
    assert 0 < err < 1e-5
    cm = m32.control_model()  # the control model is float64 NumPy from the float32 weights
    np.testing.assert_allclose(cm.inverse(q[0].numpy(), qd[0].numpy(), qdd[0].numpy()), tau64[0].numpy(),
                               rtol=1e-5, atol=1e-5 * float(tau64.abs().max()))


@pytest.mark.parametrize("transform", ["cos_sin", "none"])
@pytest.mark.parametrize("friction", [False, True])
@pytest.mark.parametrize("n", [1, 2, 3])
def test_batched_numpy_forward_equals_the_one_state_forward(n, friction, transform):
    """The metrics' batched forward dynamics (windowed and one-step BFR) is :meth:`forward` row by row."""
    cm = _model(17 + n, n, scale=1.3, friction=friction, input_transform=transform).control_model()
    q, qd, tau = (t.numpy() for t in _states(18, 40, n))
    qdd, H = cm.forward_batch(q, qd, tau)
    assert H is None and qdd.shape == (40, n)
    ref = np.stack([cm.forward(q[i], qd[i], tau[i]) for i in range(40)])
    np.testing.assert_allclose(qdd, ref, rtol=1e-10, atol=1e-10)
    q[3, 0] = np.nan  # a state that is not finite gives a NaN row, the others are unchanged
    again, _ = cm.forward_batch(q, qd, tau)
    assert np.isnan(again[3]).all()
    np.testing.assert_allclose(np.delete(again, 3, 0), np.delete(ref, 3, 0), rtol=1e-10, atol=1e-10)
    with pytest.raises(TypeError):
        cm.forward_batch(q, qd, tau, theta=np.zeros((40, 1)))


@pytest.mark.parametrize("activation", ["tanh", "softplus", "relu"])
@pytest.mark.parametrize("depth", [1, 2, 3])
@pytest.mark.parametrize("n,transform,friction", [(1, "cos_sin", False), (2, "none", True), (3, "cos_sin", True),
                                                  (7, "cos_sin", False), (7, "none", False)])
def test_tangent_path_equals_the_jacobian_path_values_and_gradients(n, transform, friction, depth, activation):
    """The training path (one tangent along qd, one backward sweep through both nets) is the Jacobian
    path it replaced, and :meth:`components`' H qdd + c + g + F, to round-off, in value and in every
    parameter gradient (also for 7 joints, as the Menagerie arms)."""
    from linn_bench.models.base import DynamicsModel

    m = _model(20 + n + depth, n, scale=1.5, friction=friction, input_transform=transform, depth=depth,
               activation=activation, width=16)
    q, qd, qdd = _states(21, 24, n)
    fast = m.inverse_dynamics(q, qd, qdd)
    ref = m.inverse_dynamics_jacobians(q, qd, qdd)
    scale = float(ref.abs().max())
    torch.testing.assert_close(fast, ref, rtol=1e-12, atol=1e-12 * scale)
    torch.testing.assert_close(fast, DynamicsModel.inverse_dynamics(m, q, qd, qdd), rtol=1e-12, atol=1e-12 * scale)
    w = torch.randn(24, n, generator=torch.Generator().manual_seed(22), dtype=F64)
    params = list(m.parameters())
    g_fast = torch.autograd.grad((fast * w).sum(), params, allow_unused=True)
    g_ref = torch.autograd.grad((ref * w).sum(), params, allow_unused=True)
    assert [g is None for g in g_fast] == [g is None for g in g_ref]
    for a, b in zip(g_fast, g_ref):
        if b is not None:
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10 * float(b.abs().max()))


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_training_on_the_closed_form_plant_follows_the_jacobian_path(task):
    """Twenty AdamW steps on the closed-form plant's torques: the two training paths give the same losses
    and weights to round-off (the loss falls, so the steps are not trivial)."""
    n = analytic.n_joints(task)
    data = analytic.random_dataset(task, 256, 23)
    tensors = [torch.as_tensor(np.asarray(getattr(data, k), dtype=float)) for k in ("q", "qd", "qdd", "tau")]
    models, losses = [], []
    for path in ("inverse_dynamics", "inverse_dynamics_jacobians"):
        m = _model(24, n)
        m.prepare(data)
        f = getattr(m, path)
        opt = torch.optim.AdamW(m.parameters(), lr=1e-3, weight_decay=1e-5)
        trace = []
        for _ in range(20):
            opt.zero_grad()
            loss = torch.mean(torch.sum((f(*tensors[:3]) - tensors[3]) ** 2 / m.tau_var, dim=-1))
            loss.backward()
            opt.step()
            trace.append(float(loss))
        models.append(m)
        losses.append(trace)
    np.testing.assert_allclose(losses[0], losses[1], rtol=1e-9)
    assert losses[0][-1] < 0.9 * losses[0][0]
    for a, b in zip(models[0].parameters(), models[1].parameters()):
        torch.testing.assert_close(a, b, rtol=1e-8, atol=1e-10)
