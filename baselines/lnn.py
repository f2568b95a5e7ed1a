"""Lagrangian Neural Networks (Cranmer et al. 2020), as a linn-bench dynamics model.

An MLP with softplus activations represents a black-box Lagrangian ``L(q, qd)``. The Euler–Lagrange
equations with generalized forces tau give

    ``H(q, qd) qdd + A(q, qd) qd − ∇_q L = tau``,  ``H = ∇²_qd L``,  ``A = ∇_q ∇_qd L``
    (``A[i, j] = ∂²L / ∂qd_i ∂q_j``),

so the forward model is ``qdd = H⁺ (tau + ∇_q L − A qd)`` — with the Moore–Penrose pseudoinverse,
as the reference implementation does and the LINN paper criticises (``solver = "pinv"``, default),
or a damped least-squares solve ``(HᵀH + λI)⁻¹ Hᵀ`` (``"damped"``) or a plain solve (``"solve"``).
All derivatives come from ``torch.func`` (``jacrev``/``jacfwd`` under ``vmap``). Like the reference,
the model is trained on the forward loss, the MSE on qdd (:meth:`LNN.training_loss`).
The inverse dynamics ``tau = H qdd + A qd − ∇_q L`` needs no inverse.

Components. G is not separable from a black-box L; linn-bench takes ``G(q) = −∇_q L(q, 0)``, the
generalized force of L at rest, and ``c = A qd − ∇_q L + ∇_q L(q, 0)``, so ``c + G`` is exact.

Control. ``C(q, qd) v`` uses the Christoffel symbols of ``H(q, qd)`` in q with qd's influence frozen,
``C v = ½ (Ḣ_q v + Σ_j v_j ∂_{q_j}H qd − [vᵀ ∂_{q_i}H qd]_i)``, ``Ḣ_q = Σ_k ∂_{q_k}H qd_k``, plus the
remainder ``r = c − C(q, qd) qd`` as a v-independent term, so that ``torque(q, qd, qdd, qd)`` is the
inverse dynamics exactly. For a mechanical L (quadratic in qd) ``r = 0`` and C is the usual
Christoffel matrix. The NumPy control model differentiates the exported MLP up to third order by hand.

Defaults follow the reference (``lnn.py``, ``experiment_dblpend/train.py``): two hidden layers of
128 softplus units on ``[q mod 2π, qd]`` (``wrap_angles``), ``H⁺``; the hyperparameter TOML adds
Adam lr 1e-3 with a step schedule (1e-4 after a third, 1e-5 after two thirds), batch 100, no early
stopping. The model's own default init is the reference's layer-wise ``init = "lnn"`` (see
:func:`baselines._nets.make_mlp`); the TOML uses ``"default"``, which measured better (see
``lnn.toml``). With ``H⁺`` the first forward losses reach 1e5–1e8 on data with large accelerations
(near-singular learned Hessians): the instability the LINN paper attributes to the pseudoinverse.
Like the reference, the model has no friction term: friction in the data is left unexplained.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import torch
from torch.func import grad, jacfwd, jacrev, vmap

from baselines import _nets
from linn_bench.models.base import Components, ControlModel, DynamicsModel, SingularModelError

#: ``lagrangian(q, qd) -> scalar`` for one state (1-D tensors of n).
Lagrangian = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

SOLVERS = ("pinv", "damped", "solve")

DEFAULTS: dict[str, Any] = {
    "width": 128,
    "depth": 2,
    "activation": "softplus",
    "solver": "pinv",
    "damping": 1e-3,
    "init": "lnn",
    "wrap_angles": True,
    "dtype": "float64",
}
TWO_PI = 2.0 * np.pi


def euler_lagrange_terms(lagrangian: Lagrangian, q: torch.Tensor,
                         qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``∇_q L`` (B, n), ``A = ∇_q ∇_qd L`` (B, n, n) and ``H = ∇²_qd L`` (B, n, n) at a batch."""
    grad_q = vmap(grad(lagrangian, argnums=0))(q, qd)
    A, H = vmap(jacfwd(jacrev(lagrangian, argnums=1), argnums=(0, 1)))(q, qd)
    return grad_q, A, H


def lagrangian_inverse(lagrangian: Lagrangian, q: torch.Tensor, qd: torch.Tensor,
                       qdd: torch.Tensor) -> torch.Tensor:
    """``tau = H qdd + A qd − ∇_q L`` (B, n)."""
    grad_q, A, H = euler_lagrange_terms(lagrangian, q, qd)
    return (H @ qdd.unsqueeze(-1) + A @ qd.unsqueeze(-1)).squeeze(-1) - grad_q


def lagrangian_forward(lagrangian: Lagrangian, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor,
                       solver: str = "pinv", damping: float = 1e-3) -> torch.Tensor:
    """``qdd = H⁺ (tau + ∇_q L − A qd)`` (B, n), H⁺ as ``solver`` says (see :data:`SOLVERS`)."""
    grad_q, A, H = euler_lagrange_terms(lagrangian, q, qd)
    rhs = (tau + grad_q - (A @ qd.unsqueeze(-1)).squeeze(-1)).unsqueeze(-1)
    return apply_inverse(H, rhs, solver, damping).squeeze(-1)


def apply_inverse(H: torch.Tensor, rhs: torch.Tensor, solver: str, damping: float) -> torch.Tensor:
    """``H⁺ rhs`` (pinv), ``(HᵀH + λI)⁻¹ Hᵀ rhs`` (damped) or ``H⁻¹ rhs`` (solve)."""
    if solver == "pinv":
        return torch.linalg.pinv(H) @ rhs
    if solver == "damped":
        Ht = H.transpose(-1, -2)
        eye = torch.eye(H.shape[-1], dtype=H.dtype)
        return torch.linalg.solve(Ht @ H + damping * eye, Ht @ rhs)
    if solver == "solve":
        return torch.linalg.solve_ex(H, rhs)[0]
    raise ValueError(f"unknown LNN solver {solver!r}; choose from: {', '.join(SOLVERS)}")


class LNN(DynamicsModel):
    """An MLP Lagrangian ``L(q, qd)`` and its Euler–Lagrange dynamics.

    Args:
        n_joints: degrees of freedom.
        width, depth, activation: hidden layers of the Lagrangian MLP (input ``[q, qd]``, output L).
        solver: how ``H⁺`` is applied in the forward model, one of :data:`SOLVERS`.
        damping: λ of the damped solve.
        init: ``"lnn"`` for the reference's layer-wise initialisation (see
            :func:`baselines._nets.make_mlp`), ``"default"`` for truncated normal, variance ``1 / fan_in``.
        wrap_angles: feed ``q mod 2π`` to the MLP, as the reference does ("assumes q is an angle");
            the derivatives with respect to q are unchanged (the wrap has slope 1).
        dtype: ``"float64"`` or ``"float32"``.
    """

    method = "lnn"

    def __init__(self, n_joints: int, width: int = 128, depth: int = 2, activation: str = "softplus",
                 solver: str = "pinv", damping: float = 1e-3, init: str = "lnn", wrap_angles: bool = True,
                 dtype: str = "float64"):
        super().__init__()
        if solver not in SOLVERS:
            raise ValueError(f"unknown LNN solver {solver!r}; choose from: {', '.join(SOLVERS)}")
        if activation not in ("tanh", "softplus"):
            raise ValueError("LNN needs a smooth activation: tanh or softplus")
        self.n_joints = int(n_joints)
        if init not in ("lnn", "default"):
            raise ValueError(f"unknown LNN init {init!r}; choose from: lnn, default")
        self._cfg = dict(width=int(width), depth=int(depth), activation=activation, solver=solver,
                         damping=float(damping), init=init, wrap_angles=bool(wrap_angles), dtype=dtype)
        self.dtype = getattr(torch, dtype)
        self.net = _nets.make_mlp(2 * self.n_joints, 1, int(width), int(depth), self.dtype,
                                  init="lnn" if init == "lnn" else "fan_in")

    def lagrangian(self, q: torch.Tensor, qd: torch.Tensor) -> torch.Tensor:
        """``L(q, qd)`` of one state (scalar); batched callers go through ``vmap``."""
        if self._cfg["wrap_angles"]:
            q = torch.remainder(q, TWO_PI)
        return _nets.mlp(self.net, self._cfg["activation"], torch.cat([q, qd], dim=-1))[..., 0]

    def _cast(self, *xs: torch.Tensor) -> list[torch.Tensor]:
        return [x.to(self.dtype) for x in xs]

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        q, qd = self._cast(q, qd)
        grad_q, A, H = euler_lagrange_terms(self.lagrangian, q, qd)
        G = -vmap(grad(self.lagrangian, argnums=0))(q, torch.zeros_like(qd))
        c = (A @ qd.unsqueeze(-1)).squeeze(-1) - grad_q - G
        return Components(H=H, c=c, G=G, F=torch.zeros_like(qd))

    def inverse_dynamics(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        return lagrangian_inverse(self.lagrangian, *self._cast(q, qd, qdd))

    def accelerations(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The forward model with the configured solver, unchecked (what training differentiates)."""
        return lagrangian_forward(self.lagrangian, *self._cast(q, qd, tau),
                                  solver=self._cfg["solver"], damping=self._cfg["damping"])

    def forward_dynamics(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The forward model with the configured solver (``H⁺`` by default, not eq. (10)'s solve).

        Raises:
            SingularModelError: when the result is not finite.
        """
        qdd = self.accelerations(q, qd, tau)
        if not bool(torch.isfinite(qdd).all()):
            raise SingularModelError("LNN forward dynamics is not finite")
        return qdd

    def training_loss(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """The reference's forward loss: MSE between predicted and observed accelerations."""
        return torch.mean((self.accelerations(q, qd, tau) - qdd.to(self.dtype)) ** 2)

    def config(self) -> dict[str, Any]:
        return dict(self._cfg)

    def control_model(self) -> "LNNControlModel":
        return LNNControlModel(self.n_joints, _nets.export(self.net), self._cfg["activation"],
                               self._cfg["solver"], self._cfg["damping"], self._cfg["wrap_angles"])


class LNNControlModel(ControlModel):
    """NumPy one-state LNN: the MLP's derivatives up to third order by hand."""

    def __init__(self, n_joints: int, params: list, activation: str, solver: str = "pinv", damping: float = 1e-3,
                 wrap_angles: bool = False):
        self.n_joints = n_joints
        self._wrap = wrap_angles
        self._params, self._act = params, activation
        self._solver, self._damping = solver, damping
        self._q_idx, self._qd_idx = np.arange(n_joints), np.arange(n_joints, 2 * n_joints)

    def terms(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``H`` (n, n), ``C(q, qd)`` (n, n), ``r + G`` (n,) and ``G`` (n,) at one state."""
        n = self.n_joints
        _, g, hess, third = self._taylor(q, qd)
        H = hess[:, n:]
        A = hess[:, :n]
        dH = np.moveaxis(third, -1, 0)  # dH[k] = ∂H/∂q_k
        G = -_nets.np_mlp_jacobian(self._params, self._act, np.concatenate([self._angles(q), np.zeros(n)]))[1][0, :n]
        c = A @ qd - g[:n] - G
        P = dH @ qd  # P[k, i] = (∂_k H qd)_i
        Hdot = np.tensordot(qd, dH, axes=1)
        C = 0.5 * (Hdot + P.T - P)
        return H, C, c - C @ qd + G, G

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        H, C, rest, _ = self.terms(q, qd)
        return H @ a + C @ v + rest

    def _angles(self, q: np.ndarray) -> np.ndarray:
        return np.mod(q, TWO_PI) if self._wrap else q

    def _taylor(self, q: np.ndarray, qd: np.ndarray, third: bool = True):
        cols = self._q_idx if third else self._q_idx[:0]
        x = np.concatenate([self._angles(q), qd])
        return _nets.np_mlp_taylor3_sliced(self._params, self._act, x, self._qd_idx, cols)

    def inverse(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        n = self.n_joints
        _, g, hess, _ = self._taylor(q, qd, third=False)
        return hess[:, n:] @ qdd + hess[:, :n] @ qd - g[:n]

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The LNN's own forward model at one state, with its solver (``H⁺`` by default).

        Raises:
            SingularModelError: when the result is not finite.
        """
        n = self.n_joints
        _, g, hess, _ = self._taylor(q, qd, third=False)
        H, rhs = hess[:, n:], tau + g[:n] - hess[:, :n] @ qd
        if self._solver == "pinv":
            qdd = np.linalg.pinv(H) @ rhs
        elif self._solver == "damped":
            qdd = np.linalg.solve(H.T @ H + self._damping * np.eye(n), H.T @ rhs)
        else:
            try:
                qdd = np.linalg.solve(H, rhs)
            except np.linalg.LinAlgError as err:
                raise SingularModelError("LNN Hessian is singular") from err
        if not np.all(np.isfinite(qdd)):
            raise SingularModelError(f"LNN forward dynamics is not finite at q = {np.round(q, 4).tolist()}")
        return qdd

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self._taylor(q, qd, third=False)[2][:, self.n_joints:]


def build(task: str, n_joints: int, model_config: dict) -> LNN:
    """Registry entry: an LNN for an arm with ``n_joints`` joints (``task`` does not matter)."""
    cfg = {**DEFAULTS, **(model_config or {})}
    unknown = set(cfg) - set(DEFAULTS)
    if unknown:
        from linn_bench.errors import UsageError

        raise UsageError(f"unknown lnn model option(s) {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    return LNN(n_joints, **cfg)
