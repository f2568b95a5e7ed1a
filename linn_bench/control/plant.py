"""The true plant's terms, read from MuJoCo, for the oracle controller and the mismatch metric."""

from __future__ import annotations

import mujoco
import numpy as np

from linn_bench.models.base import ControlModel


class MujocoPlantModel(ControlModel):
    """``p = H(q) a + C(q, qd) v + G(q) + F(qd)`` of the simulated plant itself.

    MuJoCo gives ``H`` (``mj_fullM``) and the bias ``C(q, qd) qd + G``, not ``C(q, qd) v``. The bias
    minus gravity is the quadratic form ``Γ(qd, qd)`` of the Christoffel symbols, symmetric in its two
    arguments, so polarisation gives the Christoffel ``C`` exactly:
    ``C(q, qd) v = [c(qd + v) − c(qd − v)] / 4`` with ``c(x) = bias(q, x) − G(q)``.
    Friction is Coulomb: ``F = frictionloss · sgn(qd)``. Works on a private copy of the state.
    """

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.data = mujoco.MjData(model)
        self.n_joints = int(model.nv)
        self._M = np.zeros((self.n_joints, self.n_joints))

    def _bias(self, qd: np.ndarray) -> np.ndarray:
        self.data.qvel[:] = qd
        mujoco.mj_fwdVelocity(self.model, self.data)
        mujoco.mj_rne(self.model, self.data, 0, self._out)
        return self._out.copy()

    def _position(self, q: np.ndarray) -> None:
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        mujoco.mj_fwdPosition(self.model, self.data)
        self._out = np.zeros(self.n_joints)

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        self._position(q)
        mujoco.mj_fullM(self.model, self.data, self._M)
        gravity = self._bias(np.zeros(self.n_joints))
        coriolis = 0.25 * (self._bias(qd + v) - self._bias(qd - v))
        friction = self.model.dof_frictionloss * np.sign(qd)
        return self._M @ a + coriolis + gravity + friction

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        self._position(q)
        mujoco.mj_fullM(self.model, self.data, self._M)
        return self._M.copy()

    def torque_batch(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`torque` and ``H`` at a batch of states (B, n): ``(p (B, n), H (B, n, n))``.

        The same MuJoCo calls and arithmetic per state as :meth:`torque` (the position pass is shared
        with ``H``); one loop over the rows, after the episode.
        """
        B, n = np.shape(q)
        p, H = np.empty((B, n)), np.empty((B, n, n))
        zero = np.zeros(n)
        friction = self.model.dof_frictionloss * np.sign(qd)
        plus, minus = qd + v, qd - v
        for i in range(B):
            self._position(q[i])
            mujoco.mj_fullM(self.model, self.data, H[i])
            gravity = self._bias(zero)
            coriolis = 0.25 * (self._bias(plus[i]) - self._bias(minus[i]))
            p[i] = H[i] @ a[i] + coriolis + gravity + friction[i]
        return p, H

    def forward_unchecked(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (10) of the true plant, ``H⁻¹ (tau − C qd − G − F)``, without the condition test.

        The arithmetic of :meth:`ControlModel.forward` (``C qd`` by polarisation) with one position pass.
        """
        n = self.n_joints
        zero = np.zeros(n)
        self._position(q)
        M = np.empty((n, n))
        mujoco.mj_fullM(self.model, self.data, M)
        gravity = self._bias(zero)
        coriolis = 0.25 * (self._bias(qd + qd) - self._bias(zero))
        rest = M @ zero + coriolis + gravity + self.model.dof_frictionloss * np.sign(qd)
        return np.linalg.solve(M, tau - rest), M

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        if theta is not None:
            raise TypeError("the true plant has no adaptive weights")
        B, n = np.shape(q)
        qdd, H = np.full((B, n), np.nan), np.empty((B, n, n))
        for i in range(B):
            try:
                qdd[i], H[i] = self.forward_unchecked(q[i], qd[i], tau[i])
            except np.linalg.LinAlgError:
                H[i] = np.nan
        return qdd, H
