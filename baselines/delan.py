"""Deep Lagrangian Networks (Lutter, Ritter and Peters, ICLR 2019), as a linn-bench dynamics model.

The Lagrangian is structured as ``L = ½ qdᵀ H(q) qd − V(q)``:

* a network maps the features ``z(q)`` to the entries of a lower-triangular ``L(q)`` whose diagonal
  is ``softplus(y + shift) + ε`` (so positive), and ``H = L Lᵀ`` is symmetric positive definite;
* a second network maps ``z(q)`` to the potential ``V(q)``, and ``g = ∂V/∂q``;
* ``c = Ḣ qd − ½ ∂(qdᵀ H qd)/∂q`` with ``Ḣ = Σ_k ∂H/∂q_k qd_k``.

Input transform (``input_transform``): ``"cos_sin"`` (default, the reference's) feeds both networks
``z = [cos q, sin q]`` (2n inputs), so H and V are 2π-periodic in every joint; ``"none"`` feeds q.
Both networks carry their Jacobians with respect to q through the forward pass (see
:mod:`baselines._nets`; the chain rule through the transform is ``∂z/∂q = [−diag sin q; diag cos q]``),
so ``∂H/∂q_k = ∂L/∂q_k Lᵀ + L ∂Lᵀ/∂q_k`` needs no autograd of autograd.

Loss (``normalise_loss``): as the reference's ``inverse_loss_fn``, the batch mean of
``Σ_j (tau_hat_j − tau_j)² / var_j`` with ``var`` the per-joint variance of the training torques,
set by :meth:`DeLaN.prepare` and kept in the buffer ``tau_var`` (so it is in the checkpoint);
``false`` gives the plain MSE on tau of eq. (9).

Defaults are the reference implementation's (its JAX example): two hidden layers of 64 tanh units
for each network, diagonal shift 2, ε = 0.1; training with AdamW (decoupled weight decay), lr 1e-4,
weight decay 1e-5, batch 512, no early stopping (in the hyperparameter TOML). Initialisation is
haiku's default (truncated normal, std ``1/sqrt(fan_in)``, zero biases). Vanilla DeLaN has no friction;
``friction = true`` adds a per-joint viscous + Coulomb term ``F = d ⊙ qd + f_c ⊙ sgn(qd)`` with
``d, f_c ≥ 0`` (off by default).

The control model is a NumPy snapshot that evaluates both nets and their Jacobians by hand and forms
``C(q, qd)`` from the Christoffel symbols of H, so that ``Ḣ − 2C`` is skew-symmetric:
``C(q, qd) v = ½ (Ḣ v + Σ_j v_j ∂_j H qd − [vᵀ ∂_i H qd]_i)``, which is ``c`` at ``v = qd``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from baselines import _nets
from linn_bench.core.errors import UsageError
from linn_bench.models.base import Components, ControlModel, DynamicsModel, SingularModelError, batch_solve

DEFAULTS: dict[str, Any] = {
    "width": 64,
    "depth": 2,
    "activation": "tanh",
    "diagonal_shift": 2.0,
    "diagonal_epsilon": 0.1,
    "input_transform": "cos_sin",
    "normalise_loss": True,
    "friction": False,
    "dtype": "float64",
}
INPUT_TRANSFORMS = ("cos_sin", "none")


def input_features(q: torch.Tensor, transform: str) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The networks' input ``z(q)`` (B, d) and ``∂z/∂q`` (B, d, n); None for the identity."""
    if transform == "none":
        return q, None
    s, c = torch.sin(q), torch.cos(q)
    return torch.cat([c, s], dim=-1), torch.cat([torch.diag_embed(-s), torch.diag_embed(c)], dim=-2)


def np_input_features(q: np.ndarray, transform: str) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`input_features` at one configuration: ``z`` (d,) and ``∂z/∂q`` (d, n) or None."""
    if transform == "none":
        return q, None
    s, c = np.sin(q), np.cos(q)
    return np.concatenate([c, s]), np.concatenate([np.diag(-s), np.diag(c)])


class DeLaN(DynamicsModel):
    """DeLaN with the structured Lagrangian ``½ qdᵀ L(q) L(q)ᵀ qd − V(q)``.

    Args:
        n_joints: degrees of freedom.
        width, depth, activation: hidden layers of both networks.
        diagonal_shift, diagonal_epsilon: the diagonal of L is ``softplus(y + shift) + ε``.
        input_transform: ``"cos_sin"`` (the networks see ``[cos q, sin q]``) or ``"none"`` (q).
        normalise_loss: divide each joint's squared torque error by the training torques' variance.
        friction: add the optional (non-reference) viscous + Coulomb friction term.
        dtype: ``"float64"`` or ``"float32"``.
    """

    method = "delan"

    def __init__(self, n_joints: int, width: int = 64, depth: int = 2, activation: str = "tanh",
                 diagonal_shift: float = 2.0, diagonal_epsilon: float = 0.1, input_transform: str = "cos_sin",
                 normalise_loss: bool = True, friction: bool = False, dtype: str = "float64"):
        super().__init__()
        if activation not in _nets.ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; choose from: {', '.join(_nets.ACTIVATIONS)}")
        if input_transform not in INPUT_TRANSFORMS:
            raise ValueError(f"unknown input_transform {input_transform!r}; choose from: {', '.join(INPUT_TRANSFORMS)}")
        self.n_joints = n = int(n_joints)
        self._cfg = dict(width=int(width), depth=int(depth), activation=activation,
                         diagonal_shift=float(diagonal_shift), diagonal_epsilon=float(diagonal_epsilon),
                         input_transform=input_transform, normalise_loss=bool(normalise_loss),
                         friction=bool(friction), dtype=dtype)
        self.dtype = getattr(torch, dtype)
        d_in = 2 * n if input_transform == "cos_sin" else n
        self.mass_net = _nets.make_mlp(d_in, n * (n + 1) // 2, width, depth, self.dtype)
        self.potential_net = _nets.make_mlp(d_in, 1, width, depth, self.dtype)
        self.register_buffer("tau_var", torch.ones(n, dtype=self.dtype))
        if friction:
            self.friction_raw = nn.Parameter(torch.full((2, n), -3.0, dtype=self.dtype))
        rows, cols = np.tril_indices(n, -1)
        self._off = (torch.as_tensor(rows), torch.as_tensor(cols))
        self._diag = torch.arange(n)
        # L's entries in the order of the mass net's outputs: the diagonal, then the strict lower part.
        self._entries = (torch.cat([self._diag, self._off[0]]), torch.cat([self._diag, self._off[1]]))

    # -- the structured pieces --------------------------------------------------------------------
    def lower(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``L(q)`` (B, n, n) and ``dL[b, k] = ∂L/∂q_k`` (B, n, n, n)."""
        n, B = self.n_joints, q.shape[0]
        y, Jy = _nets.mlp_with_jacobian(self.mass_net, self._cfg["activation"],
                                        *input_features(q, self._cfg["input_transform"]))
        yd = y[:, :n] + self._cfg["diagonal_shift"]
        ld = nn.functional.softplus(yd) + self._cfg["diagonal_epsilon"]
        dld = torch.sigmoid(yd).unsqueeze(-1) * Jy[:, :n]  # (B, n, k)
        L = q.new_zeros(B, n, n)
        dL = q.new_zeros(B, n, n, n)
        L[:, self._diag, self._diag] = ld
        dL[:, :, self._diag, self._diag] = dld.transpose(1, 2)
        if n > 1:
            L[:, self._off[0], self._off[1]] = y[:, n:]
            dL[:, :, self._off[0], self._off[1]] = Jy[:, n:].transpose(1, 2)
        return L, dL

    def mass_and_derivatives(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``H = L Lᵀ`` (B, n, n) and ``dH[b, k] = ∂H/∂q_k`` (B, n, n, n)."""
        L, dL = self.lower(q)
        H = L @ L.transpose(-1, -2)
        dLLt = dL @ L.unsqueeze(1).transpose(-1, -2)
        return H, dLLt + dLLt.transpose(-1, -2)

    def potential(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``V(q)`` (B,) and ``g = ∂V/∂q`` (B, n)."""
        V, J = _nets.mlp_with_jacobian(self.potential_net, self._cfg["activation"],
                                       *input_features(q, self._cfg["input_transform"]))
        return V[:, 0], J[:, 0]

    def friction(self, qd: torch.Tensor) -> torch.Tensor:
        """The optional friction torque (zeros when the model has none), (B, n)."""
        if not self._cfg["friction"]:
            return torch.zeros_like(qd)
        d, fc = nn.functional.softplus(self.friction_raw)
        return d * qd + fc * torch.sign(qd)

    # -- DynamicsModel ----------------------------------------------------------------------------
    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        q, qd = q.to(self.dtype), qd.to(self.dtype)
        H, dH = self.mass_and_derivatives(q)
        Hdot = torch.einsum("bkij,bk->bij", dH, qd)
        P = (dH @ qd[:, None, :, None]).squeeze(-1)  # P[b, k, i] = (∂_k H qd)_i
        c = (Hdot @ qd.unsqueeze(-1)).squeeze(-1) - 0.5 * (P @ qd.unsqueeze(-1)).squeeze(-1)
        C = 0.5 * (Hdot + P.transpose(-1, -2) - P)
        return Components(H=H, c=c, G=self.potential(q)[1], F=self.friction(qd), C=C)

    def inverse_dynamics(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """``tau_hat = H qdd + c + g + F`` (B, n): the training path, one forward tangent and one backward
        sweep through the nets instead of their full q-Jacobians.

        With ``u = Lᵀ qd`` and ``L̇ = Σ_k ∂L/∂q_k qd_k`` (as :meth:`inverse_dynamics_jacobians`):
        ``tau = L (Lᵀ qdd + L̇ᵀ qd) + L̇ u + ∇_q Φ + F`` with ``Φ(q) = V(q) − Σ_e w_e l_e(q)``, ``l`` the
        entries of L and ``w_e = qd_i u_j`` for entry ``(i, j)`` held fixed, since
        ``½ ∂(qdᵀ H qd)/∂q_k = qdᵀ ∂L/∂q_k u``. So ``L̇`` is the mass net's directional derivative along
        ``qd`` (one tangent (B, width) carried through the forward pass, not n), and ``g − ½ ∂(qdᵀ H qd)/∂q``
        is one hand-written backward sweep through both nets (they share the input, so their input
        gradients add). L and L̇ are assembled from their entries by a product with a constant 0/1
        matrix (exact). The same function as :meth:`components` and :meth:`inverse_dynamics_jacobians`
        up to round-off in values and parameter gradients (tested), at 0.73x (2 joints), 0.61x (3) and
        0.35x (7) the CPU time per training step (issue 12). Depth-0 nets (no hidden layer) use
        :meth:`inverse_dynamics_jacobians`.
        """
        if self._cfg["depth"] < 1:
            return self.inverse_dynamics_jacobians(q, qd, qdd)
        q, qd, qdd = q.to(self.dtype), qd.to(self.dtype), qdd.to(self.dtype)
        n, B, act = self.n_joints, q.shape[0], self._cfg["activation"]
        M, P = self.mass_net, self.potential_net
        if self._cfg["input_transform"] == "cos_sin":
            s, c = torch.sin(q), torch.cos(q)
            z, t = torch.cat([c, s], dim=-1), torch.cat([-s * qd, c * qd], dim=-1)  # t = ∂z/∂q qd
        else:
            z, t = q, qd
        hm, d = _nets.torch_act(act, M[0](z))
        tm = d * (t @ M[0].weight.T)  # the mass net's tangent along qd
        hp, dp1 = _nets.torch_act(act, P[0](z))
        dm, dp = [d], [dp1]
        for lm, lp in zip(M[1:-1], P[1:-1]):
            hm, d = _nets.torch_act(act, lm(hm))
            tm = d * (tm @ lm.weight.T)
            dm.append(d)
            hp, d = _nets.torch_act(act, lp(hp))
            dp.append(d)
        y, ydot = M[-1](hm), tm @ M[-1].weight.T  # the entries' values and derivatives along qd
        yd = y[:, :n] + self._cfg["diagonal_shift"]
        sig = torch.sigmoid(yd)
        l_ = torch.cat([nn.functional.softplus(yd) + self._cfg["diagonal_epsilon"], y[:, n:]], dim=-1)
        ldot = torch.cat([sig * ydot[:, :n], ydot[:, n:]], dim=-1)
        S = self._scatter(q)
        L, Ldot = (l_ @ S).view(B, n, n), (ldot @ S).view(B, n, n)
        Lt = L.transpose(-1, -2)
        u = (Lt @ qd.unsqueeze(-1)).squeeze(-1)
        inner = (Lt @ qdd.unsqueeze(-1) + Ldot.transpose(-1, -2) @ qd.unsqueeze(-1))
        tau = (L @ inner + Ldot @ u.unsqueeze(-1)).squeeze(-1)
        # Backward sweep of Φ: cotangent −w on the entries, 1 on V.
        we = (qd.unsqueeze(-1) * u.unsqueeze(-2)).reshape(B, n * n) @ S.T  # w_e = qd_i u_j
        gm = -torch.cat([we[:, :n] * sig, we[:, n:]], dim=-1) @ M[-1].weight  # (B, width)
        gp = P[-1].weight[0]
        for lm, lp, d_m, d_p in zip(reversed(M[:-1]), reversed(P[:-1]), reversed(dm), reversed(dp)):
            gm, gp = (gm * d_m) @ lm.weight, (gp * d_p) @ lp.weight
        gz = gm + gp
        if self._cfg["input_transform"] == "cos_sin":
            tau = tau + (c * gz[:, n:] - s * gz[:, :n])  # through z = [cos q, sin q]
        else:
            tau = tau + gz
        return tau + self.friction(qd) if self._cfg["friction"] else tau

    def _scatter(self, like: torch.Tensor) -> torch.Tensor:
        """The 0/1 matrix S (entries, n²) with ``(l @ S).view(n, n) = L`` for L's entries ``l``."""
        S = getattr(self, "_S", None)
        if S is None or S.dtype != like.dtype:
            n = self.n_joints
            rows, cols = self._entries
            S = torch.zeros(len(rows), n * n, dtype=like.dtype)
            S[torch.arange(len(rows)), rows * n + cols] = 1.0
            self._S = S
        return S

    def inverse_dynamics_jacobians(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """``tau_hat = H qdd + c + g + F`` (B, n) without forming ``∂H/∂q``, from the nets' full q-Jacobians
        (the training path before :meth:`inverse_dynamics`; kept for depth-0 nets and as its reference).

        With ``H = L Lᵀ``, ``u = Lᵀ qd`` and ``L̇ = Σ_k ∂L/∂q_k qd_k``: ``H qdd = L (Lᵀ qdd)``,
        ``Ḣ qd = L̇ u + L (L̇ᵀ qd)`` and ``½ ∂(qdᵀ H qd)/∂q_k = qdᵀ ∂L/∂q_k u``, so only the entries of L
        and their q-gradients are needed (vectors, no (B, n, n, n) tensors). Equal to
        :meth:`components` up to round-off (tested).
        """
        q, qd, qdd = q.to(self.dtype), qd.to(self.dtype), qdd.to(self.dtype)
        n, B = self.n_joints, q.shape[0]
        z, dz = input_features(q, self._cfg["input_transform"])
        act = self._cfg["activation"]
        y, Jy = _nets.mlp_with_jacobian_t(self.mass_net, act, z, dz)  # Jy[b, k, o] = ∂y_o/∂q_k
        yd = y[:, :n] + self._cfg["diagonal_shift"]
        l_ = torch.cat([nn.functional.softplus(yd) + self._cfg["diagonal_epsilon"], y[:, n:]], dim=-1)
        Jl = torch.cat([torch.sigmoid(yd).unsqueeze(1) * Jy[:, :, :n], Jy[:, :, n:]], dim=-1)
        rows, cols = self._entries
        L = q.new_zeros(B, n, n)
        L[:, rows, cols] = l_
        Ldot = q.new_zeros(B, n, n)
        Ldot[:, rows, cols] = (qd.unsqueeze(1) @ Jl).squeeze(1)
        Lt = L.transpose(-1, -2)

        def mv(M: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
            return (M @ v.unsqueeze(-1)).squeeze(-1)

        u = mv(Lt, qd)
        dT = (Jl @ (qd[:, rows] * u[:, cols]).unsqueeze(-1)).squeeze(-1)  # ½ ∂(qdᵀ H qd)/∂q
        g = _nets.mlp_with_jacobian_t(self.potential_net, act, z, dz)[1][:, :, 0]
        tau = mv(L, mv(Lt, qdd) + mv(Ldot.transpose(-1, -2), qd)) + mv(Ldot, u) - dT + g
        return tau + self.friction(qd) if self._cfg["friction"] else tau

    def prepare(self, train: Any) -> None:
        """Store the per-joint variance of the training torques (``np.var``, ddof 0) in ``tau_var``."""
        var = torch.as_tensor(np.var(np.asarray(train.tau, dtype=float), axis=0), dtype=self.dtype)
        if var.shape != self.tau_var.shape or not bool((var > 0).all()):
            raise ValueError(f"training torques need a positive variance per joint, got {var.tolist()}")
        self.tau_var.copy_(var)

    def training_loss(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The reference's inverse loss ``mean_b Σ_j (tau_hat − tau)² / var_j``, or the MSE on tau."""
        err2 = (self.inverse_dynamics(q, qd, qdd) - tau.to(self.dtype)) ** 2
        if not self._cfg["normalise_loss"]:
            return torch.mean(err2)
        return torch.mean(torch.sum(err2 / self.tau_var, dim=-1))

    def config(self) -> dict[str, Any]:
        return dict(self._cfg)

    def control_model(self) -> "DeLaNControlModel":
        friction = None
        if self._cfg["friction"]:
            friction = nn.functional.softplus(self.friction_raw).detach().double().numpy().copy()
        return DeLaNControlModel(self.n_joints, _nets.export(self.mass_net), _nets.export(self.potential_net),
                                 self._cfg["activation"], self._cfg["diagonal_shift"],
                                 self._cfg["diagonal_epsilon"], friction, self._cfg["input_transform"])


class DeLaNControlModel(ControlModel):
    """NumPy one-state DeLaN: both nets and their input Jacobians by hand, C in Christoffel form."""

    def __init__(self, n_joints: int, mass_params: list, potential_params: list, activation: str,
                 shift: float, epsilon: float, friction: np.ndarray | None, input_transform: str = "none"):
        self.n_joints = n_joints
        self._mass, self._pot, self._act = mass_params, potential_params, activation
        self._transform = input_transform
        self._shift, self._eps, self._friction = shift, epsilon, friction
        self._diag = np.arange(n_joints)
        self._off = np.tril_indices(n_joints, -1)
        self._rows = np.concatenate([self._diag, self._off[0]])  # L's entries in the mass net's output order
        self._cols = np.concatenate([self._diag, self._off[1]])

    def mass_and_derivatives(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H`` (n, n) and ``dH[k] = ∂H/∂q_k`` (n, n, n) at one configuration."""
        n = self.n_joints
        y, Jy = _nets.np_mlp_jacobian(self._mass, self._act, *np_input_features(q, self._transform))
        yd = y[:n] + self._shift
        sig = 0.5 * (1.0 + np.tanh(0.5 * yd))
        L = np.zeros((n, n))
        dL = np.zeros((n, n, n))
        L[self._diag, self._diag] = np.logaddexp(0.0, yd) + self._eps
        dL[:, self._diag, self._diag] = (sig[:, None] * Jy[:n]).T
        L[self._off] = y[n:]
        dL[:, self._off[0], self._off[1]] = Jy[n:].T
        dLLt = dL @ L.T
        return L @ L.T, dLLt + dLLt.transpose(0, 2, 1)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """``g = ∂V/∂q`` at one configuration."""
        return _nets.np_mlp_jacobian(self._pot, self._act, *np_input_features(q, self._transform))[1][0]

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        H, dH = self.mass_and_derivatives(q)
        P = dH @ qd  # P[k, i] = (∂_k H qd)_i
        Hdot = np.tensordot(qd, dH, axes=1)
        tau = H @ a + 0.5 * (Hdot @ v + P.T @ v - P @ v) + self.gravity(q)
        if self._friction is not None:
            tau = tau + self._friction[0] * qd + self._friction[1] * np.sign(qd)
        return tau

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Accelerations ``H⁻¹ (tau − c − g − F)`` from one evaluation of the nets (H is SPD).

        ``c`` in the form of :meth:`forward_batch` (no ∂H/∂q tensor), the features computed once.

        Raises:
            SingularModelError: when the result is not finite.
        """
        n = self.n_joints
        z, dz = np_input_features(q, self._transform)
        y, Jy = _nets.np_mlp_jacobian(self._mass, self._act, z, dz)  # Jy (entries, n)
        yd = y[:n] + self._shift
        Jl = Jy.copy()
        Jl[:n] *= (0.5 * (1.0 + np.tanh(0.5 * yd)))[:, None]
        L = np.zeros((n, n))
        L[self._rows, self._cols] = np.concatenate([np.logaddexp(0.0, yd) + self._eps, y[n:]])
        Ldot = np.zeros((n, n))
        Ldot[self._rows, self._cols] = Jl @ qd
        u = qd @ L
        rest = (Ldot @ u + L @ (qd @ Ldot) - (qd[self._rows] * u[self._cols]) @ Jl
                + _nets.np_mlp_jacobian(self._pot, self._act, z, dz)[1][0])
        if self._friction is not None:
            rest = rest + self._friction[0] * qd + self._friction[1] * np.sign(qd)
        qdd = np.linalg.solve(L @ L.T, tau - rest)
        if not np.all(np.isfinite(qdd)):
            raise SingularModelError(f"DeLaN forward dynamics is not finite at q = {np.round(q, 4).tolist()}")
        return qdd

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.mass_and_derivatives(q)[0]

    def _batch_features(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The nets' inputs (B, d) and their transposed q-Jacobian (B, n, d) at a batch of states."""
        B, n = q.shape
        if self._transform == "none":
            return q, np.broadcast_to(np.eye(n), (B, n, n))
        s, c = np.sin(q), np.cos(q)
        dz = np.zeros((B, n, 2 * n))
        dz[:, self._diag, self._diag] = -s
        dz[:, self._diag, n + self._diag] = c
        return np.concatenate([c, s], axis=1), dz

    def _batch_mlp(self, params: list, z: np.ndarray, dz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outputs (B, o) and their transposed q-Jacobian (B, n, o) of an exported net at a batch."""
        h, J = z, dz
        for W, b in params[:-1]:
            h, d = _nets.np_act(self._act, h @ W.T + b, 1)
            J = d[:, None, :] * (J @ W.T)
        W, b = params[-1]
        return h @ W.T + b, J @ W.T

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, None]:
        """:meth:`forward` at a batch of states (B, n) in one pass; rows that are not finite are NaN.

        With ``u = Lᵀ qd`` and ``L̇ = Σ_k ∂L/∂q_k qd_k``: ``c = L̇ u + L (L̇ᵀ qd) − [qdᵀ ∂L/∂q_k u]_k``
        (the torch training path's form). No H is returned: like :meth:`forward`, no condition test.
        """
        if theta is not None:
            raise TypeError("DeLaN has no adaptive weights")
        q, qd, tau = (np.asarray(x, dtype=float) for x in (q, qd, tau))
        B, n = q.shape
        with np.errstate(all="ignore"):
            z, dz = self._batch_features(q)
            y, Jy = self._batch_mlp(self._mass, z, dz)
            yd = y[:, :n] + self._shift
            rows, cols = self._rows, self._cols
            sig = 0.5 * (1.0 + np.tanh(0.5 * yd))
            l_ = np.concatenate([np.logaddexp(0.0, yd) + self._eps, y[:, n:]], axis=1)
            Jl = np.concatenate([sig[:, None, :] * Jy[:, :, :n], Jy[:, :, n:]], axis=2)  # (B, k, entry)
            L = np.zeros((B, n, n))
            L[:, rows, cols] = l_
            Ldot = np.zeros((B, n, n))
            Ldot[:, rows, cols] = np.einsum("bk,bke->be", qd, Jl)
            u = np.einsum("bji,bj->bi", L, qd)  # Lᵀ qd
            w = np.einsum("bji,bj->bi", Ldot, qd)  # L̇ᵀ qd
            dT = np.einsum("bke,be->bk", Jl, qd[:, rows] * u[:, cols])
            g = self._batch_mlp(self._pot, z, dz)[1][:, :, 0]
            rest = np.einsum("bij,bj->bi", Ldot, u) + np.einsum("bij,bj->bi", L, w) - dT + g
            if self._friction is not None:
                rest = rest + self._friction[0] * qd + self._friction[1] * np.sign(qd)
            H = L @ L.transpose(0, 2, 1)
            qdd = batch_solve(H, tau - rest)
        qdd[~np.isfinite(qdd).all(axis=1)] = np.nan
        return qdd, None


def build(task: str, n_joints: int, model_config: dict) -> DeLaN:
    """Registry entry: a DeLaN for an arm with ``n_joints`` joints (``task`` does not matter)."""
    cfg = {**DEFAULTS, **(model_config or {})}
    unknown = set(cfg) - set(DEFAULTS)
    if unknown:
        raise UsageError(f"unknown delan model option(s) {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    return DeLaN(n_joints, **cfg)
