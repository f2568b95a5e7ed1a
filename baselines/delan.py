"""Deep Lagrangian Networks (Lutter, Ritter and Peters, ICLR 2019), as a linn-bench dynamics model.

The Lagrangian is structured as ``L = ½ qdᵀ H(q) qd − V(q)``:

* a network maps q to the entries of a lower-triangular ``L(q)`` whose diagonal is
  ``softplus(y + shift) + ε`` (so positive), and ``H = L Lᵀ`` is symmetric positive definite;
* a second network maps q to the potential ``V(q)``, and ``g = ∂V/∂q``;
* ``c = Ḣ qd − ½ ∂(qdᵀ H qd)/∂q`` with ``Ḣ = Σ_k ∂H/∂q_k qd_k``.

Both networks carry their input Jacobians through the forward pass (see :mod:`baselines._nets`),
so ``∂H/∂q_k = ∂L/∂q_k Lᵀ + L ∂Lᵀ/∂q_k`` needs no autograd of autograd. The loss is the inverse
model's MSE on tau (the default :meth:`~linn_bench.models.base.DynamicsModel.training_loss`).

Defaults are the reference implementation's (its JAX example): two hidden layers of 64 tanh units
for each network, diagonal shift 2, ε = 0.1; training with Adam, lr 1e-4, weight decay 1e-5, batch
512 (in the hyperparameter TOML). Vanilla DeLaN has no friction; ``friction = true`` adds a per-joint
viscous + Coulomb term ``F = d ⊙ qd + f_c ⊙ sgn(qd)`` with ``d, f_c ≥ 0`` (off by default).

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
from linn_bench.models.base import Components, ControlModel, DynamicsModel, SingularModelError

DEFAULTS: dict[str, Any] = {
    "width": 64,
    "depth": 2,
    "activation": "tanh",
    "diagonal_shift": 2.0,
    "diagonal_epsilon": 0.1,
    "friction": False,
    "dtype": "float64",
}


class DeLaN(DynamicsModel):
    """DeLaN with the structured Lagrangian ``½ qdᵀ L(q) L(q)ᵀ qd − V(q)``.

    Args:
        n_joints: degrees of freedom.
        width, depth, activation: hidden layers of both networks.
        diagonal_shift, diagonal_epsilon: the diagonal of L is ``softplus(y + shift) + ε``.
        friction: add the optional (non-reference) viscous + Coulomb friction term.
        dtype: ``"float64"`` or ``"float32"``.
    """

    method = "delan"

    def __init__(self, n_joints: int, width: int = 64, depth: int = 2, activation: str = "tanh",
                 diagonal_shift: float = 2.0, diagonal_epsilon: float = 0.1, friction: bool = False,
                 dtype: str = "float64"):
        super().__init__()
        if activation not in _nets.ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; choose from: {', '.join(_nets.ACTIVATIONS)}")
        self.n_joints = n = int(n_joints)
        self._cfg = dict(width=int(width), depth=int(depth), activation=activation,
                         diagonal_shift=float(diagonal_shift), diagonal_epsilon=float(diagonal_epsilon),
                         friction=bool(friction), dtype=dtype)
        self.dtype = getattr(torch, dtype)
        self.mass_net = _nets.make_mlp(n, n * (n + 1) // 2, width, depth, self.dtype)
        self.potential_net = _nets.make_mlp(n, 1, width, depth, self.dtype)
        if friction:
            self.friction_raw = nn.Parameter(torch.full((2, n), -3.0, dtype=self.dtype))
        rows, cols = np.tril_indices(n, -1)
        self._off = (torch.as_tensor(rows), torch.as_tensor(cols))
        self._diag = torch.arange(n)

    # -- the structured pieces --------------------------------------------------------------------
    def lower(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``L(q)`` (B, n, n) and ``dL[b, k] = ∂L/∂q_k`` (B, n, n, n)."""
        n, B = self.n_joints, q.shape[0]
        y, Jy = _nets.mlp_with_jacobian(self.mass_net, self._cfg["activation"], q)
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
        V, J = _nets.mlp_with_jacobian(self.potential_net, self._cfg["activation"], q)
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

    def config(self) -> dict[str, Any]:
        return {"n_joints": self.n_joints, **self._cfg}

    def control_model(self) -> "DeLaNControlModel":
        friction = None
        if self._cfg["friction"]:
            friction = nn.functional.softplus(self.friction_raw).detach().double().numpy().copy()
        return DeLaNControlModel(self.n_joints, _nets.export(self.mass_net), _nets.export(self.potential_net),
                                 self._cfg["activation"], self._cfg["diagonal_shift"],
                                 self._cfg["diagonal_epsilon"], friction)


class DeLaNControlModel(ControlModel):
    """NumPy one-state DeLaN: both nets and their input Jacobians by hand, C in Christoffel form."""

    def __init__(self, n_joints: int, mass_params: list, potential_params: list, activation: str,
                 shift: float, epsilon: float, friction: np.ndarray | None):
        self.n_joints = n_joints
        self._mass, self._pot, self._act = mass_params, potential_params, activation
        self._shift, self._eps, self._friction = shift, epsilon, friction
        self._diag = np.arange(n_joints)
        self._off = np.tril_indices(n_joints, -1)

    def mass_and_derivatives(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H`` (n, n) and ``dH[k] = ∂H/∂q_k`` (n, n, n) at one configuration."""
        n = self.n_joints
        y, Jy = _nets.np_mlp_jacobian(self._mass, self._act, q)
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
        return _nets.np_mlp_jacobian(self._pot, self._act, q)[1][0]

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

        Raises:
            SingularModelError: when the result is not finite.
        """
        H, dH = self.mass_and_derivatives(q)
        P = dH @ qd
        rest = np.tensordot(qd, dH, axes=1) @ qd - 0.5 * (P @ qd) + self.gravity(q)
        if self._friction is not None:
            rest = rest + self._friction[0] * qd + self._friction[1] * np.sign(qd)
        qdd = np.linalg.solve(H, tau - rest)
        if not np.all(np.isfinite(qdd)):
            raise SingularModelError(f"DeLaN forward dynamics is not finite at q = {np.round(q, 4).tolist()}")
        return qdd

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.mass_and_derivatives(q)[0]


def build(task: str, n_joints: int, model_config: dict) -> DeLaN:
    """Registry entry: a DeLaN for an arm with ``n_joints`` joints (``task`` does not matter)."""
    cfg = {**DEFAULTS, **(model_config or {})}
    unknown = set(cfg) - set(DEFAULTS)
    if unknown:
        from linn_bench.errors import UsageError

        raise UsageError(f"unknown delan model option(s) {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    return DeLaN(n_joints, **cfg)
