"""Lagrangian Neural Networks (Cranmer et al. 2020), as a linn-bench dynamics model.

An MLP represents a black-box Lagrangian ``L(q, qd)``. The Euler–Lagrange equations with
generalized forces tau give

    ``H(q, qd) qdd + A(q, qd) qd − ∇_q L = tau``,  ``H = ∇²_qd L``,  ``A = ∇_q ∇_qd L``
    (``A[i, j] = ∂²L / ∂qd_i ∂q_j``),

so the inverse model is ``tau = H qdd + A qd − ∇_q L`` and the forward model
``qdd = H⁺ (tau + ∇_q L − A qd)``. Nothing of DeLaN's structure is used: no factorised mass matrix,
no separate potential; L is one MLP of the whole state.

Two named configurations (``config``; the hyperparameter TOML holds both, ``--set model.config=...``
switches model *and* train tables, see ``lnn.toml``):

* ``"reference"`` — Cranmer's code (``lnn.py``, ``experiment_dblpend/train.py``) as written: softplus
  2 × 128 on ``[q mod 2π, qd]`` (``input = "wrap"``, no scaling), ``H⁺`` (``solver = "pinv"``), the
  forward loss (``loss = "acceleration"``, plain MSE on qdd), its layer-wise init; Adam lr 1e-3 → 1e-4
  → 1e-5 at a third and two thirds, batch 100.
* ``"fair"`` (the default) — what the literature does to make the same model class train:

  - ``input = "cos_sin"``: the MLP sees ``[cos q, sin q, qd / s_qd]``, continuous in q and 2π-periodic;
  - ``scale_inputs``: ``s_qd`` is the per-joint standard deviation of the training velocities, and L
    is the MLP's output times ``s_L``, the mean per-joint standard deviation of the training torques
    (both buffers, set by :meth:`LNN.prepare`), so the network works on O(1) numbers;
  - ``loss = "torque"``: the inverse-dynamics loss ``mean_b Σ_j (tau_hat − tau)² / var_j`` (var: the
    training torques' per-joint variance), as the DeLaN authors train their black-box Lagrangian;
    ``"acceleration"`` (normalised by the qdd variance when ``normalise_loss``) and ``"both"`` remain;
  - ``hessian_reg``: a penalty ``hessian_reg · mean_b Σ_i (relu(h_floor − λ_i(H)) / h_unit)²`` on the
    eigenvalues of the kinetic Hessian below ``h_floor`` (kg m²; ``h_unit = s_L / mean(s_qd²)``, the
    scaled model's unit of H), which keeps ``∇²_qd L`` positive definite on the data (a mechanical
    kinetic energy) without constraining L's form;
  - ``solver = "damped"``: Tikhonov ``(HᵀH + λ I)⁻¹ Hᵀ`` with ``λ = damping · ‖H‖²_F / n``, which is
    ``H⁻¹`` to within ``damping`` where H is well conditioned and bounded where it is not;
  - float64 (the Hessians of an MLP lose digits fast in float32);
  - init: the model's default is the reference's layer-wise init (``init = "lnn"``); ``lnn.toml``
    uses ``"default"`` (1/fan_in, the DeLaN authors'), which measured 6.4e-5 against 2.9e-4 on
    delan_character (400 epochs, seed 0).

Measured (README, "Baselines"; seed 0 unless said): delan_character ``tau_sq_err_mean`` 6.40e-5,
6.37e-5, 7.66e-5 (seeds 0–2) against 6.8–19.9 for the reference configuration; two_joint test nMSE
[0.0056, 0.0089] (DeLaN [0.022, 0.097]); three_joint (500 epochs) [2.8e-4, 9.7e-6, 5.5e-6] (DeLaN
[3.5e-3, 2.0e-4, 1.2e-4]).

The training loop skips a step whose loss or gradient is not finite (:mod:`linn_bench.training.train`).

Why the reference configuration fails on our data (measurements in ``lnn.toml`` and the README):

1. *Acceleration loss.* ``qdd = H⁺ (…)`` is invariant to scaling L, and any L whose Euler–Lagrange
   map has the right ``H⁻¹ (…)`` fits qdd while its torques ``H qdd + …`` can be off by a factor: on
   delan_character the forward loss falls while the torque error rises with training (6.8 → 19.9
   from 100 to 500 epochs); the fair configuration with the acceleration loss scores 5.8 where the
   torque loss gives 6.2e-4 (100 epochs).
2. *The mod-2π wrap* is a jump of L where q crosses 0 (q₁ does on delan_character) and a kink in
   every derivative there: the fair configuration with the wrap instead of cos/sin scores 1.7e-2.
3. *pinv of a near-singular H*: early in training ``∇²_qd L`` has near-zero singular values, ``H⁺``
   amplifies the residual by their inverse, and the forward losses reach 1e5–1e8 on our arms (the
   plateau at 1e6 on two_joint); there is no signal for the torques.
4. *Unscaled inputs and init*: on the arms ``qd`` reaches ±15 rad/s and torques ±50 N m; with the
   reference's init the softplus units saturate and the Hessian in qd vanishes.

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

Components. G is not separable from a black-box L; linn-bench takes ``G(q) = −∇_q L(q, 0)``, the
generalized force of L at rest, and ``c = A qd − ∇_q L + ∇_q L(q, 0)``, so ``c + G`` is exact.

Control. ``C(q, qd) v`` uses the Christoffel symbols of ``H(q, qd)`` in q with qd's influence frozen,
``C v = ½ (Ḣ_q v + Σ_j v_j ∂_{q_j}H qd − [vᵀ ∂_{q_i}H qd]_i)``, ``Ḣ_q = Σ_k ∂_{q_k}H qd_k``, plus the
remainder ``r = c − C(q, qd) qd`` as a v-independent term, so that ``torque(q, qd, qdd, qd)`` is the
inverse dynamics exactly. For a mechanical L (quadratic in qd) ``r = 0`` and C is the usual
Christoffel matrix. The NumPy control model differentiates the exported MLP up to third order by hand
(the input encoding through its Jacobian). Like the reference, the model has no friction term.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch
from torch.func import grad, jacfwd, jacrev, vmap

from baselines import _nets
from linn_bench.core.errors import UsageError
from linn_bench.models.base import Components, ControlModel, DynamicsModel, SingularModelError, batch_solve

#: ``lagrangian(q, qd) -> (B,)`` for a batch of states (tensors (B, n)).
Lagrangian = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

SOLVERS = ("pinv", "damped", "solve")
INPUTS = ("cos_sin", "wrap", "none")
LOSSES = ("torque", "acceleration", "both")
CONFIGS = ("fair", "reference")

DEFAULTS: dict[str, Any] = {
    "config": "fair",
    "width": 128,
    "depth": 2,
    "activation": "softplus",
    "input": "cos_sin",
    "scale_inputs": True,
    "loss": "torque",
    "normalise_loss": True,
    "hessian_reg": 1.0,
    "h_floor": 1e-3,
    "solver": "damped",
    "damping": 1e-6,
    "init": "lnn",
    "dtype": "float64",
}
#: The reference implementation's model settings (``config = "reference"``).
REFERENCE: dict[str, Any] = {**DEFAULTS, "config": "reference", "input": "wrap", "scale_inputs": False,
                             "loss": "acceleration", "normalise_loss": False, "hessian_reg": 0.0,
                             "solver": "pinv", "damping": 1e-3}
TWO_PI = 2.0 * np.pi


# ---------------------------------------------------------------------------------------------
# The Euler–Lagrange machinery, for any batched Lagrangian


def _leaves(*xs: torch.Tensor) -> list[torch.Tensor]:
    return [x.detach().requires_grad_(True) for x in xs]


def _grad(out: torch.Tensor, inputs: list[torch.Tensor], create: bool) -> list[torch.Tensor]:
    gs = torch.autograd.grad(out, inputs, create_graph=create, retain_graph=True, allow_unused=True)
    return [torch.zeros_like(x) if g is None else g for g, x in zip(gs, inputs)]


def euler_lagrange_terms(lagrangian: Lagrangian, q: torch.Tensor,
                         qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``∇_q L`` (B, n), ``A = ∇_q ∇_qd L`` (B, n, n) and ``H = ∇²_qd L`` (B, n, n) at a batch.

    Differentiable in L's parameters when autograd is on; detached results under ``no_grad``.
    """
    create = torch.is_grad_enabled()
    with torch.enable_grad():
        q_, qd_ = _leaves(q, qd)
        grad_q, grad_qd = _grad(lagrangian(q_, qd_).sum(), [q_, qd_], True)
        rows = [_grad(grad_qd[:, i].sum(), [q_, qd_], create) for i in range(q.shape[-1])]
    A = torch.stack([r[0] for r in rows], dim=1)
    H = torch.stack([r[1] for r in rows], dim=1)
    if not create:
        grad_q, A, H = grad_q.detach(), A.detach(), H.detach()
    return grad_q, A, H


def euler_lagrange_terms_func(lagrangian: Lagrangian, q: torch.Tensor,
                              qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`euler_lagrange_terms` by ``torch.func`` per sample (``vmap`` of ``jacfwd(jacrev)``).

    The implementation before issue 10, kept to compare speed and as an independent check.
    """
    def one(q1: torch.Tensor, qd1: torch.Tensor) -> torch.Tensor:
        return lagrangian(q1[None], qd1[None])[0]

    grad_q = vmap(grad(one, argnums=0))(q, qd)
    A, H = vmap(jacfwd(jacrev(one, argnums=1), argnums=(0, 1)))(q, qd)
    return grad_q, A, H


def lagrangian_inverse(lagrangian: Lagrangian, q: torch.Tensor, qd: torch.Tensor,
                       qdd: torch.Tensor) -> torch.Tensor:
    """``tau = H qdd + A qd − ∇_q L`` (B, n), from one Hessian–vector product (no Hessian formed)."""
    create = torch.is_grad_enabled()
    with torch.enable_grad():
        q_, qd_ = _leaves(q, qd)
        grad_q, grad_qd = _grad(lagrangian(q_, qd_).sum(), [q_, qd_], True)
        # ∇_qd (∇_q L · qd + ∇_qd L · qdd) = A qd + H qdd, the tangent held constant
        hv = _grad((grad_q * qd.detach()).sum() + (grad_qd * qdd.detach()).sum(), [qd_], create)[0]
    tau = hv - grad_q
    return tau if create else tau.detach()


def lagrangian_forward(lagrangian: Lagrangian, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor,
                       solver: str = "damped", damping: float = 1e-6) -> torch.Tensor:
    """``qdd = H⁺ (tau + ∇_q L − A qd)`` (B, n), H⁺ as ``solver`` says (see :data:`SOLVERS`)."""
    grad_q, A, H = euler_lagrange_terms(lagrangian, q, qd)
    rhs = (tau + grad_q - (A @ qd.unsqueeze(-1)).squeeze(-1)).unsqueeze(-1)
    return apply_inverse(H, rhs, solver, damping).squeeze(-1)


def apply_inverse(H: torch.Tensor, rhs: torch.Tensor, solver: str, damping: float) -> torch.Tensor:
    """``H⁺ rhs`` (pinv), ``(HᵀH + λI)⁻¹ Hᵀ rhs`` with ``λ = damping ‖H‖²_F / n`` (damped), ``H⁻¹ rhs`` (solve)."""
    if solver == "pinv":
        return torch.linalg.pinv(H) @ rhs
    if solver == "damped":
        n = H.shape[-1]
        Ht = H.transpose(-1, -2)
        lam = damping * (H * H).sum(dim=(-1, -2), keepdim=True) / n
        return torch.linalg.solve(Ht @ H + lam * torch.eye(n, dtype=H.dtype), Ht @ rhs)
    if solver == "solve":
        return torch.linalg.solve_ex(H, rhs)[0]
    raise ValueError(f"unknown LNN solver {solver!r}; choose from: {', '.join(SOLVERS)}")


def np_apply_inverse(H: np.ndarray, rhs: np.ndarray, solver: str, damping: float) -> np.ndarray:
    """:func:`apply_inverse` at one state (NumPy)."""
    n = H.shape[-1]
    if solver == "pinv":
        return np.linalg.pinv(H) @ rhs
    if solver == "damped":
        return np.linalg.solve(H.T @ H + damping * float(np.sum(H * H)) / n * np.eye(n), H.T @ rhs)
    try:
        return np.linalg.solve(H, rhs)
    except np.linalg.LinAlgError as err:
        raise SingularModelError("LNN Hessian is singular") from err


def _np_apply_inverse_batch(H: np.ndarray, rhs: np.ndarray, solver: str, damping: float) -> np.ndarray:
    """:func:`np_apply_inverse` at a batch (B, n, n), (B, n); rows it cannot solve are NaN."""
    n = H.shape[-1]
    if solver == "pinv":
        out = np.full(rhs.shape, np.nan)
        ok = np.isfinite(H).all(axis=(1, 2))
        if ok.any():
            out[ok] = np.einsum("bij,bj->bi", np.linalg.pinv(H[ok]), rhs[ok])
        return out
    if solver == "damped":
        Ht = H.transpose(0, 2, 1)
        lam = damping * np.sum(H * H, axis=(1, 2)) / n
        return batch_solve(Ht @ H + lam[:, None, None] * np.eye(n), np.einsum("bij,bj->bi", Ht, rhs))
    return batch_solve(H, rhs)


def hessian_penalty(H: torch.Tensor, h_floor: float, h_unit: float | torch.Tensor = 1.0) -> torch.Tensor:
    """``mean_b Σ_i (relu(h_floor − λ_i) / h_unit)²`` over the eigenvalues of the symmetrised H (B, n, n)."""
    lam = torch.linalg.eigvalsh(0.5 * (H + H.transpose(-1, -2)))
    return torch.mean(torch.sum((torch.relu(h_floor - lam) / h_unit) ** 2, dim=-1))


# ---------------------------------------------------------------------------------------------
# The model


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
        inv_s = 1.0 / self.qd_scale
        x_rows = torch.zeros(n, self.net[0].in_features, dtype=self.dtype)
        x_rows[:, -n:] = torch.diag(inv_s)  # ∂x/∂qd: qd / s_qd is the input's last n entries
        if self._cfg["input"] == "cos_sin":
            s, c = torch.sin(q), torch.cos(q)
            x = torch.cat([c, s, qd * inv_s], dim=-1)
            dx = torch.cat([-s * qd, c * qd, qdd * inv_s], dim=-1)
        else:
            x = self.encode(q, qd)
            dx = torch.cat([qd, qdd * inv_s], dim=-1)
        _, gx, hrr, hv = _nets.mlp_taylor2_tangent(self.net, self._cfg["activation"], x, dx, x_rows,
                                                       hessian_graph)
        grad_q = -s * gx[:, :n] + c * gx[:, n:2 * n] if self._cfg["input"] == "cos_sin" else gx[:, :n]
        return self.l_scale * (hv - grad_q), self.l_scale * hrr

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        q, qd = self._cast(q, qd)
        grad_q, A, H = euler_lagrange_terms(self.lagrangian, q, qd)
        G = -self.gravity(q)
        c = (A @ qd.unsqueeze(-1)).squeeze(-1) - grad_q - G
        return Components(H=H, c=c, G=G, F=torch.zeros_like(qd))

    def gravity(self, q: torch.Tensor) -> torch.Tensor:
        """``∇_q L(q, 0)`` (B, n), i.e. minus the model's gravity torque."""
        create = torch.is_grad_enabled()
        with torch.enable_grad():
            (q_,) = _leaves(q)
            g = _grad(self.lagrangian(q_, torch.zeros_like(q_)).sum(), [q_], create)[0]
        return g if create else g.detach()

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

        The torque loss with the penalty takes :meth:`torque_terms` (no ``A`` is formed); the penalty is
        left out of the graph when every eigenvalue of the batch's H is at or above ``h_floor``, where it
        and its gradient are exactly 0.
        """
        cfg = self._cfg
        q, qd, qdd, tau = self._cast(q, qd, qdd, tau)
        loss = q.new_zeros(())
        if cfg["loss"] == "torque":
            tau_hat, H = self.torque_terms(q, qd, qdd, hessian_graph=False)
        else:
            grad_q, A, H = self.terms(q, qd)
            tau_hat = (H @ qdd.unsqueeze(-1) + A @ qd.unsqueeze(-1)).squeeze(-1) - grad_q
        if cfg["hessian_reg"] > 0:
            with torch.no_grad():  # every eigenvalue ≥ h_floor ⇔ H − h_floor I has a Cholesky factor
                eye = torch.eye(self.n_joints, dtype=H.dtype)
                active = bool(torch.linalg.cholesky_ex(0.5 * (H + H.transpose(-1, -2)) - cfg["h_floor"] * eye).info.any())
            if active:
                if H.grad_fn is None and torch.is_grad_enabled():  # the torque path's detached H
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

    def control_model(self) -> "LNNControlModel":
        return LNNControlModel(self.n_joints, _nets.export(self.net), self._cfg["activation"],
                               self._cfg["solver"], self._cfg["damping"], self._cfg["input"],
                               self.qd_scale.detach().double().numpy().copy(), float(self.l_scale))


class LNNControlModel(ControlModel):
    """NumPy one-state LNN: the MLP's derivatives up to third order by hand."""

    def __init__(self, n_joints: int, params: list, activation: str, solver: str = "damped",
                 damping: float = 1e-6, input: str = "cos_sin", qd_scale: np.ndarray | None = None,
                 l_scale: float = 1.0):
        self.n_joints = n = n_joints
        self._input = input
        self._params, self._act = params, activation
        self._solver, self._damping = solver, damping
        self._inv_s = 1.0 / (np.ones(n) if qd_scale is None else np.asarray(qd_scale, dtype=float))
        self._l = float(l_scale)
        self._q_idx, self._qd_idx = np.arange(n), np.arange(n, 2 * n)

    def _encode(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The MLP input ``x`` and ``∂x/∂(q, qd)``."""
        n = self.n_joints
        if self._input == "cos_sin":
            s, c = np.sin(q), np.cos(q)
            jac = np.zeros((3 * n, 2 * n))
            jac[np.arange(n), np.arange(n)] = -s
            jac[n + np.arange(n), np.arange(n)] = c
            jac[2 * n + np.arange(n), n + np.arange(n)] = self._inv_s
            return np.concatenate([c, s, qd * self._inv_s]), jac
        angles = np.mod(q, TWO_PI) if self._input == "wrap" else q
        jac = np.diag(np.concatenate([np.ones(n), self._inv_s]))
        return np.concatenate([angles, qd * self._inv_s]), jac

    def _taylor(self, q: np.ndarray, qd: np.ndarray, third: bool = True):
        cols = self._q_idx if third else self._q_idx[:0]
        x, jac = self._encode(q, qd)
        v, g, hess, t3 = _nets.np_mlp_taylor3_sliced(self._params, self._act, x, self._qd_idx, cols, jac)
        return self._l * v, self._l * g, self._l * hess, self._l * t3

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """The model's gravity torque ``G = −∇_q L(q, 0)``."""
        x, jac = self._encode(q, np.zeros(self.n_joints))
        return -self._l * _nets.np_mlp_jacobian(self._params, self._act, x, jac)[1][0, :self.n_joints]

    def terms(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``H`` (n, n), ``C(q, qd)`` (n, n), ``r + G`` (n,) and ``G`` (n,) at one state."""
        n = self.n_joints
        _, g, hess, third = self._taylor(q, qd)
        H = hess[:, n:]
        A = hess[:, :n]
        dH = np.moveaxis(third, -1, 0)  # dH[k] = ∂H/∂q_k
        G = self.gravity(q)
        c = A @ qd - g[:n] - G
        P = dH @ qd  # P[k, i] = (∂_k H qd)_i
        Hdot = np.tensordot(qd, dH, axes=1)
        C = 0.5 * (Hdot + P.T - P)
        return H, C, c - C @ qd + G, G

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        H, C, rest, _ = self.terms(q, qd)
        return H @ a + C @ v + rest

    def inverse(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        n = self.n_joints
        _, g, hess, _ = self._taylor(q, qd, third=False)
        return hess[:, n:] @ qdd + hess[:, :n] @ qd - g[:n]

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The LNN's own forward model at one state, with its solver.

        Raises:
            SingularModelError: when the result is not finite.
        """
        n = self.n_joints
        _, g, hess, _ = self._taylor(q, qd, third=False)
        qdd = np_apply_inverse(hess[:, n:], tau + g[:n] - hess[:, :n] @ qd, self._solver, self._damping)
        if not np.all(np.isfinite(qdd)):
            raise SingularModelError(f"LNN forward dynamics is not finite at q = {np.round(q, 4).tolist()}")
        return qdd

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._taylor(q, qd, third=False)[2][:, self.n_joints:]

    def _encode_batch(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`_encode` at a batch (B, n): ``x`` (B, d_in) and ``∂x/∂(q, qd)`` (B, d_in, 2n)."""
        B, n = q.shape
        i = np.arange(n)
        if self._input == "cos_sin":
            s, c = np.sin(q), np.cos(q)
            jac = np.zeros((B, 3 * n, 2 * n))
            jac[:, i, i] = -s
            jac[:, n + i, i] = c
            jac[:, 2 * n + i, n + i] = self._inv_s
            return np.concatenate([c, s, qd * self._inv_s], axis=1), jac
        angles = np.mod(q, TWO_PI) if self._input == "wrap" else q
        jac = np.broadcast_to(np.diag(np.concatenate([np.ones(n), self._inv_s])), (B, 2 * n, 2 * n))
        return np.concatenate([angles, qd * self._inv_s], axis=1), jac

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, None]:
        """:meth:`forward` at a batch of states (B, n) in one pass; rows that are not finite are NaN.

        The MLP's gradient and the qd rows of its Hessian come batched
        (:func:`baselines._nets.np_mlp_taylor2_rows_batch`); the solver is :meth:`forward`'s. No H is
        returned: like :meth:`forward`, no condition test.
        """
        if theta is not None:
            raise TypeError("LNN has no adaptive weights")
        q, qd, tau = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (q, qd, tau))
        n = self.n_joints
        with np.errstate(all="ignore"):
            x, jac = self._encode_batch(q, qd)
            _, g, hr = _nets.np_mlp_taylor2_rows_batch(self._params, self._act, x, self._qd_idx, jac)
            g, hr = self._l * g, self._l * hr
            H, A = hr[:, :, n:], hr[:, :, :n]
            rhs = tau + g[:, :n] - np.einsum("bij,bj->bi", A, qd)
            qdd = _np_apply_inverse_batch(H, rhs, self._solver, self._damping)
        qdd[~np.isfinite(qdd).all(axis=1)] = np.nan
        return qdd, None


def build(task: str, n_joints: int, model_config: dict) -> LNN:
    """Registry entry: an LNN for an arm with ``n_joints`` joints (``task`` does not matter).

    Missing keys take the defaults of the named ``config`` (:data:`DEFAULTS` or :data:`REFERENCE`).
    """
    model_config = dict(model_config or {})
    name = model_config.get("config", "fair")
    if name not in CONFIGS:
        raise UsageError(f"unknown lnn model.config {name!r}; choose from: {', '.join(CONFIGS)}")
    base = REFERENCE if name == "reference" else DEFAULTS
    unknown = set(model_config) - set(DEFAULTS)
    if unknown:
        raise UsageError(f"unknown lnn model option(s) {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    return LNN(n_joints, **{**base, **model_config})  # a bad value: ValueError, named by config.check_learned
