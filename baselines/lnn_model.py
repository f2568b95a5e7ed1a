"""The LNN dynamics model (torch): an MLP Lagrangian ``L(q, qd)``, its derivatives and its training loss.

The configurations, their defaults and why they are what they are: :mod:`baselines.lnn`.

Derivatives. Training (the torque loss and the Hessian penalty, :meth:`LNN.training_loss`) carries
the derivatives forward through the MLP's layers by hand (:meth:`LNN.torque_terms`,
:func:`baselines._nets.mlp_taylor2_tangent`): each pre-activation is linear in the layer below, so
``∂²L/∂qd ∂(q, qd) = Σ_l J_l[qd]ᵀ diag(σ''(z_l) ⊙ δ_l) J_l`` with the qd rows ``J_l[qd]`` of the
pre-activations' Jacobian and the tangent ``J_l (qd, qdd)`` carried forward and the adjoint ``δ_l``
backward; ``A qd + H qdd`` and ``H`` come out of that without ``A`` ever being formed, and autograd
differentiates the loss in the weights with one reverse pass. H is formed outside the graph to test
the penalty, whose graph is built only on a step where some eigenvalue is below ``h_floor`` (else the
penalty and its gradient are exactly 0). The result equals the batched double backward of
:func:`euler_lagrange_terms` to round-off (``tests/test_lnn.py``). Loss and gradient at batch 128,
2 × 64, penalty inactive, same process: 2.1× (2 joints) and 2.5× (3 joints) less CPU time than the
double backward with the penalty in the graph; per epoch (optimizer and batching included) 1.6–1.8×
on two_joint and 1.6–2.2× on three_joint. Evaluation (:meth:`LNN.components`, the forward model, :meth:`LNN.inverse_dynamics`)
stays on the generic autograd path for any batched Lagrangian: the gradient and one Hessian–vector
product, ``(A qd + H qdd) = ∇_qd (∇L · [qd, qdd])`` (symmetry of the Hessian), and H and A at one
more reverse pass per joint. :func:`euler_lagrange_terms_func` is the ``vmap(jacfwd(jacrev))``
version, kept as an independent check. (A forward propagation of the full Hessian rows, (B, n, 2n,
width) per layer, measured no faster than the double backward.)

From :data:`HVP_MIN_JOINTS` joints (the Menagerie arms) the torque loss takes
:meth:`LNN.torque_terms_hvp` instead: ``A qd + H qdd`` is the derivative of ``∇_qd L`` along the
tangent ``(qd, qdd)``, computed forward-over-reverse by hand
(:func:`baselines._nets.mlp_grad_tangent`) at a few (B, width) products per layer whatever n, where
the rows path carries (B, n, width) per layer; H, which only the penalty needs, is formed from the
pass's stored activations under ``no_grad`` for the penalty's test and with a graph only on a step
where the penalty is active (no second forward pass). Same numbers to round-off
(``tests/test_training_cost.py``); per step at batch 128 on panda's data 1.45x less CPU with the
penalty active, a whole 30-epoch fit 1.23x (issue 26). The paper arms keep the rows path, so their
models train bit for bit as committed.

Components. G is not separable from a black-box L; linn-bench takes ``G(q) = −∇_q L(q, 0)``, the
generalized force of L at rest, and ``c = A qd − ∇_q L + ∇_q L(q, 0)``, so ``c + G`` is exact.

The NumPy control model (:meth:`LNN.control_model`) is :class:`baselines.lnn_control.LNNControlModel`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from baselines import _nets
from baselines.euler_lagrange import (
    SOLVERS,
    apply_inverse,
    euler_lagrange_terms,
    hessian_penalty,
    lagrangian_forward,
    lagrangian_inverse,
    lagrangian_rest_force,
)
from baselines.lnn_control import TWO_PI, LNNControlModel
from linn_bench.models.base import Components, DynamicsModel, SingularModelError

INPUTS = ("cos_sin", "wrap", "none")
LOSSES = ("torque", "acceleration", "both")
CONFIGS = ("fair", "reference")
#: From this many joints the torque loss takes :meth:`LNN.torque_terms_hvp` (cost flat in the joint
#: count); below it :meth:`LNN.torque_terms`, whose arithmetic the paper arms' models were trained
#: with (kept bit for bit; the two agree to round-off, ``tests/test_training_cost.py``).
HVP_MIN_JOINTS = 4


class LNN(DynamicsModel):
    """An MLP Lagrangian ``L(q, qd)`` and its Euler–Lagrange dynamics.

    Args:
        n_joints: degrees of freedom.
        config: the name of the configuration these settings came from (recorded; see module doc).
        width, depth, activation: hidden layers of the Lagrangian MLP.
        input: ``"cos_sin"`` (``[cos q, sin q, qd]``), ``"wrap"`` (``[q mod 2π, qd]``, the reference's)
            or ``"none"`` (``[q, qd]``).
        scale_inputs: divide qd by the training velocities' std and scale L by the training torques'
            (buffers set in :meth:`prepare`); off: both scales are 1.
        loss: ``"torque"``, ``"acceleration"`` or ``"both"`` (see module doc).
        normalise_loss: divide each joint's squared error by the training variance of its target.
        hessian_reg, h_floor: weight and floor (kg m²) of the kinetic-Hessian penalty; 0 turns it off.
        solver, damping: how ``H⁺`` is applied in the forward model (:func:`apply_inverse`).
        init: ``"lnn"`` (the reference's layer-wise init) or ``"default"`` (truncated normal, 1/fan_in).
        dtype: ``"float64"`` or ``"float32"``.
    """

    method = "lnn"

    def __init__(self, n_joints: int, config: str = "fair", width: int = 128, depth: int = 2,
                 activation: str = "softplus", input: str = "cos_sin", scale_inputs: bool = True,
                 loss: str = "torque", normalise_loss: bool = True, hessian_reg: float = 1.0,
                 h_floor: float = 1e-3, solver: str = "damped", damping: float = 1e-6, init: str = "lnn",
                 dtype: str = "float64"):
        super().__init__()
        for name, value, allowed in (("solver", solver, SOLVERS), ("input", input, INPUTS), ("loss", loss, LOSSES),
                                     ("init", init, ("lnn", "default")), ("config", config, CONFIGS),
                                     ("activation", activation, ("tanh", "softplus"))):
            if value not in allowed:
                raise ValueError(f"unknown LNN {name} {value!r}; choose from: {', '.join(allowed)}")
        if not h_floor > 0 or hessian_reg < 0 or damping < 0:
            raise ValueError("LNN needs h_floor > 0, hessian_reg >= 0 and damping >= 0")
        self.n_joints = n = int(n_joints)
        self._cfg = dict(config=config, width=int(width), depth=int(depth), activation=activation, input=input,
                         scale_inputs=bool(scale_inputs), loss=loss, normalise_loss=bool(normalise_loss),
                         hessian_reg=float(hessian_reg), h_floor=float(h_floor), solver=solver,
                         damping=float(damping), init=init, dtype=dtype)
        self.dtype = getattr(torch, dtype)
        d_in = 3 * n if input == "cos_sin" else 2 * n
        self.net = _nets.make_mlp(d_in, 1, int(width), int(depth), self.dtype,
                                  init="lnn" if init == "lnn" else "fan_in")
        for name in ("qd_scale", "tau_var", "qdd_var"):
            self.register_buffer(name, torch.ones(n, dtype=self.dtype))
        self.register_buffer("l_scale", torch.ones((), dtype=self.dtype))

    def encode(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """The MLP's input for a batch of states, (B, d_in)."""
        qd = qd / self.qd_scale
        if self._cfg["input"] == "cos_sin":
            return torch.cat([torch.cos(q), torch.sin(q), qd], dim=-1)
        if self._cfg["input"] == "wrap":
            q = torch.remainder(q, TWO_PI)
        return torch.cat([q, qd], dim=-1)

    def lagrangian(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """``L(q, qd)`` at a batch of states, (B,)."""
        return self.l_scale * _nets.mlp(self.net, self._cfg["activation"], self.encode(q, qd))[..., 0]

    def prepare(self, train: Any) -> None:
        """Velocity and torque scales (when ``scale_inputs``) and the loss normalisers from the training part."""
        def stat(x: Any, f: Callable) -> torch.Tensor:
            return torch.as_tensor(f(np.asarray(x, dtype=float), axis=0), dtype=self.dtype)

        tau_var, qdd_var = stat(train.tau, np.var), stat(train.qdd, np.var)
        if not (bool((tau_var > 0).all()) and bool((qdd_var > 0).all())):
            raise ValueError("LNN needs training torques and accelerations with a positive variance per joint")
        self.tau_var.copy_(tau_var)
        self.qdd_var.copy_(qdd_var)
        if self._cfg["scale_inputs"]:
            qd_std = stat(train.qd, np.std)
            self.qd_scale.copy_(torch.where(qd_std > 0, qd_std, torch.ones_like(qd_std)))
            self.l_scale.fill_(float(torch.sqrt(tau_var).mean()))

    def _cast(self, *xs: torch.Tensor) -> list[torch.Tensor]:
        return [x.to(self.dtype) for x in xs]

    def terms(self, q: torch.Tensor, qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``∇_q L`` (B, n), ``A = ∇_q ∇_qd L`` (B, n, n) and ``H = ∇²_qd L`` (B, n, n) at a batch.

        :func:`euler_lagrange_terms` of :meth:`lagrangian` (the same numbers to round-off), carried
        forward through the MLP's layers (:func:`baselines._nets.mlp_taylor2_rows`: the value, the
        gradient in ``(q, qd)`` and the qd rows of the Hessian) instead of ``1 + n`` reverse passes with
        ``create_graph``, so that training differentiates the loss with one reverse pass. The input
        encoding enters through the first layer's Jacobian ``W₀ ∂x/∂(q, qd)``; qd enters it linearly,
        as the qd rows need.
        """
        q, qd = self._cast(q, qd)
        n = self.n_joints
        lin = self.net[0]
        W = lin.weight  # (width, d_in)
        Wqd = (W[:, -n:] / self.qd_scale).T.expand(q.shape[0], -1, -1)  # ∂z₀/∂qd, (B, n, width)
        if self._cfg["input"] == "cos_sin":
            Wq = -torch.sin(q).unsqueeze(-1) * W[:, :n].T + torch.cos(q).unsqueeze(-1) * W[:, n:2 * n].T
        else:  # [q or q mod 2π, qd / s]: the wrap's derivative is 1 where it is defined
            Wq = W[:, :n].T.expand(q.shape[0], -1, -1)
        _, g, hr = _nets.mlp_taylor2_rows(self.net, self._cfg["activation"], self.encode(q, qd),
                                          torch.cat([Wq, Wqd], dim=1), slice(n, 2 * n))
        return self.l_scale * g[:, :n], self.l_scale * hr[:, :, :n], self.l_scale * hr[:, :, n:]

    def _tangent_inputs(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor):
        """The network input ``x``, its derivative ``dx`` along the tangent ``(qd, qdd)``, the rows
        ``∂x/∂qd`` (n, d_in), and ``sin q``, ``cos q`` (None unless the input is ``cos_sin``)."""
        n = self.n_joints
        inv_s = 1.0 / self.qd_scale
        x_rows = torch.zeros(n, self.net[0].in_features, dtype=self.dtype)
        x_rows[:, -n:] = torch.diag(inv_s)  # ∂x/∂qd: qd / s_qd is the input's last n entries
        if self._cfg["input"] == "cos_sin":
            s, c = torch.sin(q), torch.cos(q)
            x = torch.cat([c, s, qd * inv_s], dim=-1)
            dx = torch.cat([-s * qd, c * qd, qdd * inv_s], dim=-1)
            return x, dx, x_rows, s, c
        x = self.encode(q, qd)
        return x, torch.cat([qd, qdd * inv_s], dim=-1), x_rows, None, None

    def torque_terms(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor,
                     hessian_graph: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
        """The inverse dynamics ``tau = H qdd + A qd − ∇_q L`` (B, n) and ``H = ∇²_qd L`` (B, n, n).

        What the torque loss and the Hessian penalty need, by forward propagation through the MLP
        (:func:`baselines._nets.mlp_taylor2_tangent`, the tangent ``v = (qd, qdd)``): equal to
        :func:`lagrangian_inverse` and :func:`euler_lagrange_terms` to round-off, with one reverse pass
        for the weight gradient and no ``A`` formed. ``hessian_graph = False``: H comes detached.
        """
        q, qd, qdd = self._cast(q, qd, qdd)
        n = self.n_joints
        x, dx, x_rows, s, c = self._tangent_inputs(q, qd, qdd)
        _, gx, hrr, hv = _nets.mlp_taylor2_tangent(self.net, self._cfg["activation"], x, dx, x_rows,
                                                       hessian_graph)
        grad_q = -s * gx[:, :n] + c * gx[:, n:2 * n] if self._cfg["input"] == "cos_sin" else gx[:, :n]
        return self.l_scale * (hv - grad_q), self.l_scale * hrr

    def torque_terms_hvp(self, q: torch.Tensor, qd: torch.Tensor,
                         qdd: torch.Tensor) -> tuple[torch.Tensor, Callable[[], torch.Tensor]]:
        """The inverse dynamics ``tau = H qdd + A qd − ∇_q L`` (B, n) and a function that forms
        ``H = ∇²_qd L`` (B, n, n) when called, with or without autograd.

        :meth:`torque_terms`'s numbers (to round-off) by forward-over-reverse through the MLP
        (:func:`baselines._nets.mlp_grad_tangent`): ``A qd + H qdd`` is the derivative of ``∇_qd L``
        along the tangent ``(qd, qdd)``, at a few (B, width) products per layer whatever the number of
        joints, where :meth:`torque_terms` carries the n rows of the Jacobian, (B, n, width) per layer.
        H alone needs the rows; it is formed only when asked (the penalty's test under ``no_grad``,
        its graph only on a step where the penalty is active), from the pass's stored activations.
        """
        q, qd, qdd = self._cast(q, qd, qdd)
        n = self.n_joints
        x, dx, x_rows, s, c = self._tangent_inputs(q, qd, qdd)
        _, gx, gdot, hessian = _nets.mlp_grad_tangent(self.net, self._cfg["activation"], x, dx, x_rows)
        grad_q = -s * gx[:, :n] + c * gx[:, n:2 * n] if self._cfg["input"] == "cos_sin" else gx[:, :n]
        hv = gdot[:, -n:] * (1.0 / self.qd_scale)  # gdot @ x_rowsᵀ
        return self.l_scale * (hv - grad_q), hessian

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        q, qd = self._cast(q, qd)
        grad_q, A, H = euler_lagrange_terms(self.lagrangian, q, qd)
        G = -self.gravity(q)
        c = (A @ qd.unsqueeze(-1)).squeeze(-1) - grad_q - G
        return Components(H=H, c=c, G=G, F=torch.zeros_like(qd))

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """``∇_q L(q, 0)`` (B, n), i.e. minus the model's gravity torque."""
        return lagrangian_rest_force(self.lagrangian, q)

    def inverse_dynamics(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        return lagrangian_inverse(self.lagrangian, *self._cast(q, qd, qdd))

    def accelerations(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The forward model with the configured solver, unchecked (what training differentiates)."""
        return lagrangian_forward(self.lagrangian, *self._cast(q, qd, tau),
                                  solver=self._cfg["solver"], damping=self._cfg["damping"])

    def forward_dynamics(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The forward model with the configured solver (not eq. (10)'s plain solve).

        Raises:
            SingularModelError: when the result is not finite.
        """
        qdd = self.accelerations(q, qd, tau)
        if not bool(torch.isfinite(qdd).all()):
            raise SingularModelError("LNN forward dynamics is not finite")
        return qdd

    def training_loss(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The configured loss (torque, acceleration or both) plus the kinetic-Hessian penalty.

        The torque loss with the penalty takes :meth:`torque_terms` (no ``A`` is formed), or from
        :data:`HVP_MIN_JOINTS` joints on :meth:`torque_terms_hvp` (no rows carried for the torque); the
        penalty is left out of the graph when every eigenvalue of the batch's H is at or above
        ``h_floor``, where it and its gradient are exactly 0.
        """
        cfg = self._cfg
        q, qd, qdd, tau = self._cast(q, qd, qdd, tau)
        loss = q.new_zeros(())
        hessian = None  # the hvp path's H, formed on demand
        if cfg["loss"] == "torque" and self.n_joints >= HVP_MIN_JOINTS:
            tau_hat, hessian = self.torque_terms_hvp(q, qd, qdd)
            H = None
        elif cfg["loss"] == "torque":
            tau_hat, H = self.torque_terms(q, qd, qdd, hessian_graph=False)
        else:
            grad_q, A, H = self.terms(q, qd)
            tau_hat = (H @ qdd.unsqueeze(-1) + A @ qd.unsqueeze(-1)).squeeze(-1) - grad_q
        if cfg["hessian_reg"] > 0:
            with torch.no_grad():  # every eigenvalue ≥ h_floor ⇔ H − h_floor I has a Cholesky factor
                H_now = self.l_scale * hessian() if hessian is not None else H
                eye = torch.eye(self.n_joints, dtype=H_now.dtype)
                active = bool(torch.linalg.cholesky_ex(0.5 * (H_now + H_now.transpose(-1, -2))
                                                       - cfg["h_floor"] * eye).info.any())
            if active:
                if hessian is not None:
                    H = self.l_scale * hessian() if torch.is_grad_enabled() else H_now
                elif H.grad_fn is None and torch.is_grad_enabled():  # the torque path's detached H
                    H = self.torque_terms(q, qd, qdd)[1]
                h_unit = self.l_scale / torch.mean(self.qd_scale**2)  # the scaled model's unit of H
                loss = loss + cfg["hessian_reg"] * hessian_penalty(H, cfg["h_floor"], h_unit)
        if cfg["loss"] in ("torque", "both"):
            loss = loss + self._error(tau_hat, tau, self.tau_var)
        if cfg["loss"] in ("acceleration", "both"):
            rhs = (tau + grad_q - (A @ qd.unsqueeze(-1)).squeeze(-1)).unsqueeze(-1)
            qdd_hat = apply_inverse(H, rhs, cfg["solver"], cfg["damping"]).squeeze(-1)
            loss = loss + self._error(qdd_hat, qdd, self.qdd_var)
        return loss

    def _error(self, pred: torch.Tensor, target: torch.Tensor, var: torch.Tensor) -> torch.Tensor:
        err2 = (pred - target) ** 2
        if self._cfg["normalise_loss"]:
            return torch.mean(torch.sum(err2 / var, dim=-1))
        return torch.mean(err2)

    def config(self) -> dict[str, Any]:
        return dict(self._cfg)

    def control_model(self) -> LNNControlModel:
        return LNNControlModel(self.n_joints, _nets.export(self.net), self._cfg["activation"],
                               self._cfg["solver"], self._cfg["damping"], self._cfg["input"],
                               self.qd_scale.detach().double().numpy().copy(), float(self.l_scale))
