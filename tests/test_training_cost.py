"""The cheaper training paths (issue 26) against independent computations, to round-off.

* The trainer's Adam / AdamW (``linn_bench/training/adam.py``) against ``torch.optim`` bit for bit,
  and a fit that does not import ``torch._dynamo``.
* LNN: :meth:`LNN.torque_terms_hvp` (forward-over-reverse through the MLP, the torque loss from
  :data:`baselines.lnn_model.HVP_MIN_JOINTS` joints) against per-sample ``torch.func``
  (``vmap(jacfwd(jacrev))``) and the batched double backward, and the training loss on that path
  and its weight gradient against the double-backward loss, with the penalty active and inactive.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch

from baselines import lnn_model
from baselines.euler_lagrange import euler_lagrange_terms, euler_lagrange_terms_func, hessian_penalty
from baselines.lnn_model import LNN
from linn_bench.training.adam import Adam

torch.set_num_threads(1)
F64 = torch.float64


def _states(seed: int, B: int, n: int):
    rng = np.random.default_rng(seed)
    return tuple(torch.as_tensor(rng.uniform(-lim, lim, (B, n))) for lim in (np.pi, 5.0, 60.0))


def _lnn(seed: int, n: int, **kw) -> LNN:
    torch.manual_seed(seed)
    model = LNN(n, **{"width": 24, **kw})
    model.qd_scale.copy_(torch.linspace(0.5, 3.0, n, dtype=F64))  # scaled inputs, as after prepare()
    model.l_scale.fill_(1.7)
    return model


@pytest.mark.parametrize("n,encoding,activation,depth", [(7, "cos_sin", "softplus", 2), (7, "cos_sin", "tanh", 3),
                                                          (5, "wrap", "softplus", 1), (2, "none", "tanh", 2)])
def test_hvp_torque_terms_equal_the_autograd_ones(n, encoding, activation, depth):
    model = _lnn(31, n, depth=depth, input=encoding, activation=activation)
    q, qd, qdd = _states(32, 9, n)
    g, A, H = (t.detach() for t in euler_lagrange_terms_func(model.lagrangian, q, qd))
    tau, hessian = model.torque_terms_hvp(q, qd, qdd)
    want = (H @ qdd[..., None] + A @ qd[..., None])[..., 0] - g
    torch.testing.assert_close(tau.detach(), want, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close((model.l_scale * hessian()).detach(), H, rtol=1e-10, atol=1e-10)
    with torch.no_grad():
        assert hessian().grad_fn is None
    old_tau, old_H = model.torque_terms(q, qd, qdd)  # the rows path: the same numbers
    torch.testing.assert_close(tau, old_tau, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(model.l_scale * hessian(), old_H, rtol=1e-12, atol=1e-12)


def _double_backward_loss(model: LNN, q, qd, qdd, tau) -> torch.Tensor:
    g, A, H = euler_lagrange_terms(model.lagrangian, q, qd)
    unit = model.l_scale / torch.mean(model.qd_scale**2)
    tau_hat = (H @ qdd[..., None] + A @ qd[..., None])[..., 0] - g
    err = torch.mean(torch.sum((tau_hat - tau) ** 2 / model.tau_var, dim=-1))
    return model.config()["hessian_reg"] * hessian_penalty(H, model.config()["h_floor"], unit) + err


@pytest.mark.parametrize("active", [True, False])
def test_hvp_training_loss_and_gradient_equal_the_double_backward_ones(active):
    n = 7
    assert n >= lnn_model.HVP_MIN_JOINTS  # the loss below takes the hvp path
    q, qd, qdd = _states(34, 16, n)
    tau = _states(35, 16, n)[2]
    model = _lnn(33, n, hessian_reg=2.0, h_floor=10.0)
    if not active:  # softplus'' > 0 and nonnegative weights after the first layer: H is positive definite
        with torch.no_grad():
            for lin in model.net[1:]:
                lin.weight.abs_()
        lam = torch.linalg.eigvalsh(euler_lagrange_terms(model.lagrangian, q, qd)[2].detach())
        assert float(lam.min()) > 0
        model = _lnn(33, n, hessian_reg=2.0, h_floor=0.5 * float(lam.min()))
        with torch.no_grad():
            for lin in model.net[1:]:
                lin.weight.abs_()
    model.tau_var.copy_(torch.linspace(0.25, 9.0, n, dtype=F64))
    params = list(model.parameters())
    got = model.training_loss(q, qd, qdd, tau)
    want = _double_backward_loss(model, q, qd, qdd, tau)
    torch.testing.assert_close(got, want, rtol=1e-12, atol=0.0)
    for a, b in zip(torch.autograd.grad(got, params, allow_unused=True),
                    torch.autograd.grad(want, params, allow_unused=True)):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-12)
    H = euler_lagrange_terms(model.lagrangian, q, qd)[2].detach()
    unit = model.l_scale / torch.mean(model.qd_scale**2)
    assert (float(hessian_penalty(H, model.config()["h_floor"], unit)) > 0) == active
    with torch.no_grad():  # without autograd the loss is the same number
        torch.testing.assert_close(model.training_loss(q, qd, qdd, tau), want.detach(), rtol=1e-12, atol=0.0)


def test_small_arms_keep_the_rows_path():
    """Below HVP_MIN_JOINTS (the paper arms) the loss is computed as their models were trained."""
    assert lnn_model.HVP_MIN_JOINTS > 3
    q, qd, qdd = _states(36, 8, 3)
    tau = _states(37, 8, 3)[2]
    model = _lnn(38, 3, hessian_reg=1.0, h_floor=10.0)
    tau_hat, H = model.torque_terms(q, qd, qdd)
    unit = model.l_scale / torch.mean(model.qd_scale**2)
    want = hessian_penalty(H, 10.0, unit) + torch.mean(torch.sum((tau_hat - tau) ** 2 / model.tau_var, dim=-1))
    assert model.training_loss(q, qd, qdd, tau).item() == want.item()  # bit for bit


@pytest.mark.parametrize("decoupled,fused,weight_decay", [(False, False, 0.0), (True, False, 1e-5), (False, False, 1e-3),
                                                          (True, True, 1e-5), (False, True, 0.0), (False, True, 1e-3)])
def test_the_trainers_adam_is_torch_optims_bit_for_bit(decoupled, fused, weight_decay):
    """training/adam.py against torch.optim.Adam / AdamW over 60 steps with a step schedule, one
    parameter without a gradient: the very same weights."""
    def net() -> torch.nn.Module:
        torch.manual_seed(41)
        return torch.nn.Sequential(torch.nn.Linear(5, 16, dtype=F64), torch.nn.Tanh(), torch.nn.Linear(16, 3, dtype=F64),
                                   torch.nn.Linear(3, 1, dtype=F64))

    ours, ref = net(), net()
    for m in (ours, ref):
        m[3].bias.requires_grad_(False)  # a frozen parameter
        m[2].bias.register_hook(lambda g: g)  # no effect: the same gradients
    rng = np.random.default_rng(42)
    x, y = torch.as_tensor(rng.normal(size=(60, 32, 5))), torch.as_tensor(rng.normal(size=(60, 32, 1)))
    a = Adam(list(ours.parameters()), lr=3e-3, weight_decay=weight_decay, decoupled=decoupled, fused=fused)
    cls = torch.optim.AdamW if decoupled else torch.optim.Adam
    b = cls(ref.parameters(), lr=3e-3, weight_decay=weight_decay, fused=fused or None)
    for k in range(60):
        lr = 3e-3 * (0.1 if k >= 40 else 1.0)
        a.lr = lr
        for group in b.param_groups:
            group["lr"] = lr
        for model, opt in ((ours, a), (ref, b)):
            opt.zero_grad()
            torch.mean((model(x[k]) - y[k]) ** 2).backward()
            if k % 7 == 3:
                model[0].bias.grad = None  # a step where one parameter has no gradient
            opt.step()
    for p, q in zip(ours.parameters(), ref.parameters()):
        assert torch.equal(p, q)


def test_training_does_not_import_torch_dynamo():
    """The trainer's Adam spares the ~800-module torch._dynamo import that torch.optim makes (a fresh
    interpreter: an Adam fit of a small LINN, then the module table)."""
    code = ("import sys\nfrom linn_bench.models import analytic\nfrom linn_bench.models.linn import build\n"
            "from linn_bench.training import train\n"
            "data = analytic.random_dataset('two_joint', 200, seed=0)\n"
            "model = build('two_joint', 2, {'variant': 'mlp', 'features': 'eq21', 'hidden': [8]})\n"
            "for fused in (False, True):\n"
            "    train.fit(model, data, {'epochs': 2, 'fused': fused, 'optimizer': 'adamw'}, seed=0, progress=False)\n"
            "print('torch._dynamo' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "False"
