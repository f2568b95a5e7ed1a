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
            train: the training part, a :class:`linn_bench.data.dataset.Dataset` (arrays ``q``,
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
        self.weights = {k: np.array(v, dtype=float) for k, v in weights.items()}
        self._offline = {k: v.copy() for k, v in self.weights.items()}
        self.convex = convex
        self.n_joints = int(self.weights["G"].shape[0])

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


def softmax(w: np.ndarray) -> np.ndarray:
    """The convex weights ``α = softmax(w)`` of eq. (8)."""
    z = np.exp(w - np.max(w))
    return z / z.sum()
