"""LINN variants: NumPy control model == torch model, forward inverts inverse, convex H is SPD,
linn-aug recovers eq. (20), singular H fails clearly."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from linn_variants import SMALL, VARIANTS, ids

from linn_bench.core.errors import UsageError
from linn_bench.methods.registry import get_method
from linn_bench.models import analytic
from linn_bench.models.base import AdaptiveControlModel, SingularModelError
from linn_bench.models.linn import build
from tasks import closed_form

IDS = ids(VARIANTS)


def _model(task: str, cfg: dict, seed: int = 0, small: bool = False):
    torch.manual_seed(seed)
    n = analytic.n_joints(task)
    model = build(task, n, {**cfg, **(SMALL if small else {})})
    if cfg["variant"] != "convex":  # random linear / mlp heads give arbitrary H: make it well conditioned
        with torch.no_grad():
            model.nets["H"].out.bias.add_(3.0 * torch.eye(n).flatten())
    return model


def _states(n: int, m: int, seed: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(-2, 2, (m, n)), rng.uniform(-2, 2, (m, n)), rng.uniform(-3, 3, (m, n))


@pytest.mark.parametrize("task,cfg", VARIANTS, ids=IDS)
def test_control_model_equals_torch_model(task: str, cfg: dict) -> None:
    model = _model(task, cfg)
    n = model.n_joints
    q, qd, qdd = _states(n, 10, seed=1)
    with torch.no_grad():
        tau = model.inverse_dynamics(torch.as_tensor(q), torch.as_tensor(qd), torch.as_tensor(qdd)).numpy()
        H = model.components(torch.as_tensor(q), torch.as_tensor(qd)).H.numpy()
    cm = model.control_model()
    assert isinstance(cm, AdaptiveControlModel)
    for i in range(10):
        np.testing.assert_allclose(cm.inverse(q[i], qd[i], qdd[i]), tau[i], rtol=0, atol=1e-10)
        np.testing.assert_allclose(cm.mass_matrix(q[i], qd[i]), H[i], rtol=0, atol=1e-10)


@pytest.mark.parametrize("task,cfg", VARIANTS, ids=IDS)
def test_basis_and_weights_shapes(task: str, cfg: dict) -> None:
    model = _model(task, cfg, small=True)
    n = model.n_joints
    cm = model.control_model()
    basis = cm.basis(np.zeros(n) + 0.1, np.zeros(n) + 0.2)
    for part in ("C", "G", "F"):
        assert basis[part][-1] == 1.0  # the constant of the last-layer basis
        d = basis[part].shape[0]
        assert cm.weights[part].shape == ((n, d, n) if part == "C" else (n, d))
    if cfg["variant"] == "convex":
        assert cm.convex and basis["H_v"].shape == (4, n, n) and cm.weights["w_H"].shape == (4,)
    else:
        assert cm.weights["H"].shape == (n, basis["H"].shape[0], n)
    if cfg["variant"] == "mlp":
        assert basis["G"].shape == (17,)  # last hidden layer (16) + 1


def test_weights_drive_torque() -> None:
    """Changing a weight in place changes the torque by exactly the basis term (index form of base.py)."""
    model = _model("two_joint", {"variant": "linear", "features": "eq21"})
    cm = model.control_model()
    q, qd, a, v = np.array([0.2, -0.4]), np.array([0.5, 1.0]), np.array([1.0, 2.0]), np.array([-1.0, 0.5])
    before = cm.torque(q, qd, a, v)
    phi = cm.basis(q, qd)
    cm.weights["H"][1, 2, 0] += 0.5
    cm.weights["G"][0, 3] += 2.0
    expected = before + np.array([2.0 * phi["G"][3], 0.5 * phi["H"][2] * a[0]])
    np.testing.assert_allclose(cm.torque(q, qd, a, v), expected, atol=1e-12)
    np.testing.assert_allclose(cm.offline_weights()["G"], model.control_model().weights["G"])


@pytest.mark.parametrize("task,cfg", VARIANTS, ids=IDS)
def test_forward_inverts_inverse(task: str, cfg: dict) -> None:
    model = _model(task, cfg, small=True)
    n = model.n_joints
    q, qd, qdd = _states(n, 8, seed=2)
    tq, tqd, tqdd = (torch.as_tensor(x) for x in (q, qd, qdd))
    with torch.no_grad():
        tau = model.inverse_dynamics(tq, tqd, tqdd)
        np.testing.assert_allclose(model.forward_dynamics(tq, tqd, tau).numpy(), qdd, atol=1e-8)
    cm = model.control_model()
    for i in range(8):
        np.testing.assert_allclose(cm.forward(q[i], qd[i], cm.inverse(q[i], qd[i], qdd[i])), qdd[i], atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), scale=st.floats(0.1, 20.0),
       q=st.lists(st.floats(-10, 10), min_size=2, max_size=2), w=st.lists(st.floats(-5, 5), min_size=4, max_size=4))
def test_convex_H_is_spd(seed: int, scale: float, q: list[float], w: list[float]) -> None:
    torch.manual_seed(seed)
    model = build("two_joint", 2, {"variant": "convex", "features": "eq21", **SMALL})
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(scale)
        model.w_H.copy_(torch.tensor(w, dtype=torch.float64))
    qt = torch.tensor([q], dtype=torch.float64)
    H = model.components(qt, torch.zeros_like(qt)).H[0].detach().numpy()
    np.testing.assert_allclose(H, H.T, atol=1e-12 * max(1.0, np.abs(H).max()))
    assert np.linalg.eigvalsh(H).min() > 0
    Hn = model.control_model().mass_matrix(np.array(q), np.zeros(2))
    assert np.linalg.eigvalsh(0.5 * (Hn + Hn.T)).min() > 0


def test_linn_aug_recovers_eq20() -> None:
    """Least squares on clean eq. (20) samples gives H, C qd and G within 1e-3 relative on held-out states."""
    data = analytic.random_dataset("two_joint", 1200, seed=3)
    model = build("two_joint", 2, {"variant": "linear", "features": "augmented"})
    train = data.part("train")
    t = {k: torch.as_tensor(getattr(train, k)) for k in ("q", "qd", "qdd", "tau")}
    assert model.fit_least_squares(t["q"], t["qd"], t["qdd"], t["tau"]) < 1e-16
    test = analytic.random_dataset("two_joint", 300, seed=4)  # other states entirely
    with torch.no_grad():
        comp = model.components(torch.as_tensor(test.q), torch.as_tensor(test.qd))
    H_true = closed_form.two_joint_H(test.q)
    Cqd_true = np.einsum("bij,bj->bi", closed_form.two_joint_C(test.q, test.qd), test.qd)
    G_true = closed_form.two_joint_G(test.q)
    for est, true in ((comp.H, H_true), (comp.c, Cqd_true), (comp.G, G_true)):
        rel = np.linalg.norm(est.numpy() - true) / np.linalg.norm(true)
        assert rel < 1e-3
    F_true = analytic.friction("two_joint", test.qd)
    np.testing.assert_allclose(comp.F.numpy(), F_true, atol=1e-6)


def test_linn_eq21_cannot_represent_eq20() -> None:
    """The contrast the paper draws: eq. (21) lacks cos(q1 + q2), so even clean data leaves an error."""
    data = analytic.random_dataset("two_joint", 1200, seed=3)
    model = build("two_joint", 2, {"variant": "linear", "features": "eq21"})
    t = {k: torch.as_tensor(getattr(data, k)) for k in ("q", "qd", "qdd", "tau")}
    assert model.fit_least_squares(t["q"], t["qd"], t["qdd"], t["tau"]) > 1.0


@pytest.mark.parametrize("variant", ["linear", "mlp"])
def test_singular_H_raises(variant: str) -> None:
    model = build("two_joint", 2, {"variant": variant, "features": "eq21", **SMALL})
    with torch.no_grad():
        model.nets["H"].out.weight.zero_()
        model.nets["H"].out.bias.copy_(torch.tensor([1.0, 1.0, 1.0, 1.0], dtype=torch.float64))  # rank 1
    q = torch.tensor([[0.1, 0.2]], dtype=torch.float64)
    with pytest.raises(SingularModelError):
        model.forward_dynamics(q, q, q)
    with pytest.raises(SingularModelError):
        model.control_model().forward(np.array([0.1, 0.2]), np.zeros(2), np.ones(2))


def test_registry_builds_each_method() -> None:
    for method, variant in (("linn", "linear"), ("linn-mlp", "mlp"), ("linn-aug", "linear"), ("linn-convex", "convex")):
        model = get_method(method).build_model("two_joint", 2, {"variant": variant})
        assert model.config()["variant"] == variant


@pytest.mark.parametrize("cfg,match", [({"variant": "deep"}, "variant"), ({"hidden_size": 3}, "hidden_size"),
                                       ({"features": "dictionary"}, "three_joint"), ({"hidden": [0]}, "hidden")])
def test_bad_config(cfg: dict, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        build("two_joint", 2, cfg)
