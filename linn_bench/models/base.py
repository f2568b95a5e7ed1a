"""The dynamics-model interface that every learned model (LINN variants, LNN, DeLaN) implements.

Two faces:

* :class:`DynamicsModel` — a ``torch.nn.Module`` working on batches, for training and evaluation.
* :class:`ControlModel` — a NumPy object for one state at a time, the fast path of the control loop
  (small torch ops cost tens of microseconds each on a CPU).

Models whose last layers are linear in their weights also give an :class:`AdaptiveControlModel`, whose
basis functions and weights the online update laws (18)–(19) of the paper act on.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import Any

import numpy as np
import torch
from torch import nn


class SingularModelError(ArithmeticError):
    """The learned inertia matrix is singular, or a forward-dynamics result is not finite."""


@dataclasses.dataclass
class Components:
    """Terms of ``tau = H qdd + C qd + G + F`` at a batch of states, each with a leading batch axis.

    Attributes:
        H: inertia matrices, (B, n, n).
        c: Coriolis and centrifugal torques ``C(q, qd) qd``, (B, n).
        G: gravity torques, (B, n).
        F: friction torques, (B, n) (zeros for a model without friction).
        C: the matrix ``C(q, qd)`` where the model has one, (B, n, n), else None.
    """

    H: torch.Tensor
    c: torch.Tensor
    G: torch.Tensor
    F: torch.Tensor
    C: torch.Tensor | None = None


class DynamicsModel(nn.Module, abc.ABC):
    """A learned model of ``H(q) qdd + C(q, qd) qd + G(q) + F(qd) = tau``.

    Subclasses set ``method`` (the registry name) and ``n_joints``, and implement
    :meth:`components` or override :meth:`inverse_dynamics` directly.
    """

    method: str = ""
    n_joints: int = 0

    @abc.abstractmethod
    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        """H, C qd, G, F at a batch of states (each input (B, n))."""

    def inverse_dynamics(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """Predicted torque ``tau_hat`` (B, n)."""
        comp = self.components(q, qd)
        return (comp.H @ qdd.unsqueeze(-1)).squeeze(-1) + comp.c + comp.G + comp.F

    def forward_dynamics(self, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """Accelerations of eq. (10), ``H^-1 (tau - C qd - G - F)`` (B, n).

        Raises:
            SingularModelError: when some H is singular or the result is not finite.
        """
        comp = self.components(q, qd)
        rhs = (tau - comp.c - comp.G - comp.F).unsqueeze(-1)
        qdd, info = torch.linalg.solve_ex(comp.H, rhs)
        if bool((info != 0).any()) or not bool(torch.isfinite(qdd).all()):
            raise SingularModelError("learned H is singular or forward dynamics is not finite")
        return qdd.squeeze(-1)

    def prepare(self, train: Any) -> None:
        """Take statistics from the training data before the first epoch; the default does nothing.

        The trainer calls it after re-initialising the parameters and before fitting. A model that
        keeps such statistics (e.g. a loss normaliser) should hold them in buffers, so that they are
        part of the ``state_dict`` and survive a checkpoint round trip.

        Args:
            train: the training part, a :class:`linn_bench.core.dataset.Dataset` (arrays ``q``,
                ``qd``, ``qdd``, ``tau`` of shape (N, n)).
        """

    def training_loss(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """Loss minimised offline; eq. (9), the MSE on tau, unless a method says otherwise."""
        return torch.mean((self.inverse_dynamics(q, qd, qdd) - tau) ** 2)

    @abc.abstractmethod
    def config(self) -> dict[str, Any]:
        """JSON-serialisable constructor arguments, stored beside a checkpoint."""

    @abc.abstractmethod
    def control_model(self) -> "ControlModel":
        """A NumPy snapshot of this model for the control loop."""


class ControlModel(abc.ABC):
    """One-state NumPy view of a dynamics model, used at every control step."""

    n_joints: int

    @abc.abstractmethod
    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``H(q) a + C(q, qd) v + G(q) + F(qd)``: the controller's ``p_hat`` with ``a = ς1, v = ς2``.

        With ``a = qdd`` and ``v = qd`` it is the inverse dynamics.
        """

    @abc.abstractmethod
    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``H_hat`` at one state (n, n)."""

    def inverse(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Predicted torque at one state."""
        return self.torque(q, qd, qdd, qd)

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Accelerations of eq. (10) at one state.

        Raises:
            SingularModelError: when ``H_hat`` is singular or the result is not finite.
        """
        zero = np.zeros(self.n_joints)
        return solve_forward(self.mass_matrix(q, qd), tau - self.torque(q, qd, zero, qd), q)  # rest: C qd + G + F

    def forward_unchecked(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Eq. (10) at one state without the condition-number test: ``(qdd, H)``, H for a later batched test.

        The default is :meth:`forward` (checked) and returns no H. Raises as :meth:`forward` may.
        """
        return self.forward(q, qd, tau), None

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """Eq. (10) at a batch of states (B, n): ``(qdd, H)`` with H (B, n, n) for a batched singularity test.

        Rows whose forward dynamics failed are NaN. The default loops over :meth:`forward` (which tests
        each state itself) and returns no H. ``theta`` (per-row weights) is for adaptive models only.
        """
        if theta is not None:
            raise TypeError(f"{type(self).__name__} has no adaptive weights")
        out = np.full(np.shape(q), np.nan)
        for i in range(len(q)):
            try:
                out[i] = self.forward(q[i], qd[i], tau[i])
            except (SingularModelError, np.linalg.LinAlgError, FloatingPointError, ValueError):
                pass
        return out, None

class AdaptiveControlModel(ControlModel):
    """A control model whose last layers are linear in weights that the update laws adapt.

    Index form (DESIGN §5): with bases ``phi_P`` for the parts ``P`` in ``{"H", "C", "G", "F"}``,
    ``H_hat[a, b] = sum_k W_H[a, k, b] phi_H[k]``, ``C_hat[a, b] = sum_k W_C[a, k, b] phi_C[k]``,
    ``G_hat[a] = sum_k W_G[a, k] phi_G[k]``, ``F_hat[a] = sum_k W_F[a, k] phi_F[k]``.
    A convex model (eq. (7)) instead has ``H_hat = sum_v softmax(w_H)_v H_v(q)``, with frozen ``H_v``.

    Attributes:
        weights: the adapted arrays, by part: ``"H"`` (n, d_H, n) or, for a convex model, ``"w_H"``
            (V,); ``"C"`` (n, d_C, n); ``"G"`` (n, d_G); ``"F"`` (n, d_F). The controller updates them
            in place.
        convex: True when H is the convex combination of eq. (7).
    """

    weights: dict[str, np.ndarray]
    convex: bool = False

    @abc.abstractmethod
    def basis(self, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
        """Last-layer bases ``phi_P`` (1-D arrays) by part; a convex model gives ``"H_v"`` (V, n, n)."""

    def offline_weights(self) -> dict[str, np.ndarray]:
        """Copies of the weights as trained offline (the model was built with them)."""
        return {k: v.copy() for k, v in self._offline.items()}

    def __init__(self, weights: dict[str, np.ndarray], convex: bool = False):
        arrays = {k: np.array(v, dtype=float) for k, v in weights.items()}
        n = int(arrays["G"].shape[0])
        rows = [k for k, v in arrays.items() if k != "w_H"]  # parts with one row of weights per joint
        cols = {k: arrays[k].size // n for k in rows}
        P = sum(cols.values())
        extra = arrays["w_H"].size if "w_H" in arrays else 0
        #: Every adapted weight in one flat array: ``Theta`` (n, P) row-major, then ``w_H`` (convex).
        #: ``Theta[a]`` holds ``W_H[a].ravel(), W_C[a].ravel(), W_G[a], W_F[a]`` (the least-squares
        #: column order); ``weights[part]`` are views into it, so update them in place.
        self.theta = np.empty(n * P + extra)
        self.Theta = self.theta[:n * P].reshape(n, P)
        self.columns: dict[str, slice] = {}
        self.weights: dict[str, np.ndarray] = {}
        start = 0
        for k, v in arrays.items():
            if k == "w_H":
                view = self.theta[n * P:]
            else:
                self.columns[k] = slice(start, start + cols[k])
                view = self.Theta[:, start:start + cols[k]].reshape(v.shape)
                start += cols[k]
            view[...] = v
            self.weights[k] = view
        self._offline = {k: v.copy() for k, v in self.weights.items()}
        self.convex = convex
        self.n_joints = n

    def weight_views(self, theta: np.ndarray) -> dict[str, np.ndarray]:
        """The parts of flat weights ``theta`` (B, len(theta)) shaped like :attr:`weights` (B, ...)."""
        B, n = theta.shape[0], self.n_joints
        P = self.Theta.shape[1]
        Theta = theta[:, :n * P].reshape(B, n, P)
        out = {}
        for k, v in self.weights.items():
            if k == "w_H":
                out[k] = theta[:, n * P:]
            else:
                out[k] = Theta[:, :, self.columns[k]].reshape(B, *v.shape)
        return out

    def basis_batch(self, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`basis` at a batch of states (B, n): every basis with a leading batch axis.

        The default loops over :meth:`basis`; models with a vectorised basis override it.
        """
        rows = [self.basis(q[i], qd[i]) for i in range(len(q))]
        return {k: np.stack([r[k] for r in rows]) for k in rows[0]} if rows else {}

    def matrices(self, basis: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``H_hat, C_hat, G_hat, F_hat`` from bases and the current weights."""
        w = self.weights
        if self.convex:
            H = np.tensordot(softmax(w["w_H"]), basis["H_v"], axes=1)
        else:
            H = basis["H"] @ w["H"]  # (d,) @ (n, d, n) -> (n, n): sum_k W[a, k, b] phi[k]
        return H, basis["C"] @ w["C"], w["G"] @ basis["G"], w["F"] @ basis["F"]

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        H, C, G, F = self.matrices(self.basis(q, qd))
        return H @ a + C @ v + G + F

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return self.matrices(self.basis(q, qd))[0]

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Eq. (10) at one state, evaluating the bases once."""
        H, C, G, F = self.matrices(self.basis(q, qd))
        return solve_forward(H, tau - C @ qd - G - F, q)

    def forward_unchecked(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`forward` without the condition-number test (the same arithmetic otherwise)."""
        H, C, G, F = self.matrices(self.basis(q, qd))
        return np.linalg.solve(H, tau - C @ qd - G - F), H

    def matrices_batch(self, basis: dict[str, np.ndarray], theta: np.ndarray | dict | None = None):
        """``H, C, G, F`` at a batch of bases, with the current weights or per-row flat weights (B, P)
        (or their :meth:`weight_views`)."""
        if theta is None:
            w = self.weights
            if self.convex:
                V = basis["H_v"].shape[1]
                H = (softmax(w["w_H"]) @ basis["H_v"].reshape(-1, V, self.n_joints ** 2)).reshape(-1, self.n_joints,
                                                                                                 self.n_joints)
            else:
                H = _contract(basis["H"], w["H"])
            return H, _contract(basis["C"], w["C"]), basis["G"] @ w["G"].T, basis["F"] @ w["F"].T
        w = theta if isinstance(theta, dict) else self.weight_views(theta)
        if self.convex:
            z = np.exp(w["w_H"] - w["w_H"].max(axis=1, keepdims=True))
            alpha = z / z.sum(axis=1, keepdims=True)
            B, V, n, _ = basis["H_v"].shape
            H = np.matmul(alpha[:, None, :], basis["H_v"].reshape(B, V, n * n))[:, 0].reshape(B, n, n)
        else:
            H = np.matmul(basis["H"][:, None, None, :], w["H"])[:, :, 0, :]
        C = np.matmul(basis["C"][:, None, None, :], w["C"])[:, :, 0, :]
        return (H, C, np.matmul(w["G"], basis["G"][:, :, None])[:, :, 0], np.matmul(w["F"], basis["F"][:, :, None])[:, :, 0])

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        H, C, G, F = self.matrices_batch(self.basis_batch(q, qd), theta)
        rhs = tau - np.matmul(C, qd[:, :, None])[:, :, 0] - G - F
        return batch_solve(H, rhs), H


def _contract(phi: np.ndarray, W: np.ndarray) -> np.ndarray:
    """``out[b, a, c] = sum_k phi[b, k] W[a, k, c]`` as one matrix product."""
    n_a, d, n_c = W.shape
    return (phi @ W.transpose(1, 0, 2).reshape(d, n_a * n_c)).reshape(-1, n_a, n_c)


def solve_forward(H: np.ndarray, rhs: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``H⁻¹ rhs`` for a learned ``H`` at state ``q``.

    Raises:
        SingularModelError: when ``H`` is singular (condition number above 1e12) or the result is
            not finite.
    """
    try:
        qdd = np.linalg.solve(H, rhs)
    except np.linalg.LinAlgError as err:
        raise SingularModelError(f"learned H is singular at q = {np.round(q, 4).tolist()}") from err
    if not np.all(np.isfinite(qdd)) or np.linalg.cond(H) > 1e12:
        raise SingularModelError(f"learned H is singular at q = {np.round(q, 4).tolist()}")
    return qdd


def batch_solve(H: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``H[i]⁻¹ rhs[i]`` for a batch; rows with an exactly singular or non-finite ``H`` give NaN."""
    with np.errstate(all="ignore"):
        try:
            return np.linalg.solve(H, rhs[..., None])[..., 0]
        except np.linalg.LinAlgError:
            pass
        out = np.full(rhs.shape, np.nan)
        for i in range(len(H)):
            try:
                out[i] = np.linalg.solve(H[i], rhs[i])
            except np.linalg.LinAlgError:
                pass
        return out


def singular_rows(H: np.ndarray, limit: float = 1e12) -> np.ndarray:
    """Which of a batch of matrices (..., n, n) :func:`solve_forward` calls singular: condition number
    above ``limit`` or not finite.

    A cheap screen first: ``cond ≤ ‖H‖_F^n / |det H|`` (as ``σ_max ≤ ‖H‖_F`` and ``|det H| = Π σ_i``), so
    a matrix with ``‖H‖_F^n ≤ limit |det H|`` passes without an SVD; only the rest (rare) get one
    batched SVD, which decides exactly as ``np.linalg.cond`` does.
    """
    H = np.asarray(H)
    shape, n = H.shape[:-2], H.shape[-1]
    flat = H.reshape(-1, n, n)
    with np.errstate(all="ignore"):
        finite = np.isfinite(flat).all(axis=(1, 2))
        det = np.abs(_det_batch(flat))
        frob = np.sqrt(np.einsum("bij,bij->b", flat, flat))
        unsure = ~((frob ** n <= limit * det) & (det > 0)) & finite  # a zero matrix is not cleared by 0 <= 0
        bad = ~finite
        if unsure.any():
            sv = np.linalg.svd(flat[unsure], compute_uv=False)
            cond = sv[:, 0] / sv[:, -1]
            bad[unsure] = ~(cond <= limit)
    return bad.reshape(shape)


def _det_batch(H: np.ndarray) -> np.ndarray:
    """Determinants of a batch (B, n, n): closed form up to 3 x 3 (no LAPACK call), else LU."""
    n = H.shape[-1]
    if n == 1:
        return H[:, 0, 0]
    if n == 2:
        return H[:, 0, 0] * H[:, 1, 1] - H[:, 0, 1] * H[:, 1, 0]
    if n == 3:
        a, b, c = H[:, 0, 0], H[:, 0, 1], H[:, 0, 2]
        d, e, f = H[:, 1, 0], H[:, 1, 1], H[:, 1, 2]
        g, h, i = H[:, 2, 0], H[:, 2, 1], H[:, 2, 2]
        return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return np.linalg.det(H)


def softmax(w: np.ndarray) -> np.ndarray:
    """The convex weights ``α = softmax(w)`` of eq. (8)."""
    z = np.exp(w - np.max(w))
    return z / z.sum()
