"""The LNN's control model: the exported MLP Lagrangian in NumPy, one state (or a batch) at a time.

``C(q, qd) v`` uses the Christoffel symbols of ``H(q, qd)`` in q with qd's influence frozen,
``C v = ½ (Ḣ_q v + Σ_j v_j ∂_{q_j}H qd − [vᵀ ∂_{q_i}H qd]_i)``, ``Ḣ_q = Σ_k ∂_{q_k}H qd_k``, plus the
remainder ``r = c − C(q, qd) qd`` as a v-independent term, so that ``torque(q, qd, qdd, qd)`` is the
inverse dynamics exactly. For a mechanical L (quadratic in qd) ``r = 0`` and C is the usual
Christoffel matrix. The control model differentiates the exported MLP up to third order by hand
(:mod:`baselines._nets`; the input encoding through its Jacobian). Like the reference, the model has
no friction term. The torch model it is exported from is :class:`baselines.lnn_model.LNN`.
"""

from __future__ import annotations

import numpy as np

from baselines import _nets
from baselines.euler_lagrange import np_apply_inverse, np_apply_inverse_batch
from linn_bench.models.base import ControlModel, SingularModelError

#: The period of the ``"wrap"`` input encoding, ``q mod 2π``.
TWO_PI = 2.0 * np.pi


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
            qdd = np_apply_inverse_batch(H, rhs, self._solver, self._damping)
        qdd[~np.isfinite(qdd).all(axis=1)] = np.nan
        return qdd, None
