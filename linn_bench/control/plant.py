"""The true plant's terms, read from MuJoCo, for the oracle controller and the mismatch metric."""

from __future__ import annotations

import mujoco
import numpy as np

from linn_bench.models.base import ControlModel, batch_solve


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
        self._out = np.zeros(self.n_joints)
        self._qpos, self._qvel = self.data.qpos, self.data.qvel

    # Only the MuJoCo passes these terms need: a position pass of kinematics, the com-based frames and
    # the mass matrix (no collision, constraints or actuation), and per velocity the com velocities
    # and the recursive Newton-Euler bias. The same values as mj_fwdPosition / mj_fwdVelocity give.

    def _position(self, q: np.ndarray) -> None:
        model, data = self.model, self.data
        self._qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_makeM(model, data)

    def _bias_into(self, qd: np.ndarray, out: np.ndarray) -> None:
        self._qvel[:] = qd
        mujoco.mj_comVel(self.model, self.data)
        mujoco.mj_rne(self.model, self.data, 0, out)

    def _bias(self, qd: np.ndarray) -> np.ndarray:
        self._bias_into(qd, self._out)
        return self._out.copy()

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

    def _mass_and_biases(self, q: np.ndarray, velocities: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H`` (B, n, n) and the bias ``C(q, x) x + G(q)`` at each velocity ``velocities[j]`` (k, B, n).

        Per state only the MuJoCo calls: one position pass, ``H``, and one com-velocity and RNE pass
        per velocity.
        """
        B, n = np.shape(q)
        H = np.empty((B, n, n))
        bias = np.empty(np.shape(velocities))
        model, data, qpos, qvel = self.model, self.data, self._qpos, self._qvel
        kinematics, com_pos, make_m, full_m = mujoco.mj_kinematics, mujoco.mj_comPos, mujoco.mj_makeM, mujoco.mj_fullM
        com_vel, rne = mujoco.mj_comVel, mujoco.mj_rne
        for i in range(B):
            qpos[:] = q[i]
            kinematics(model, data)
            com_pos(model, data)
            make_m(model, data)
            full_m(model, data, H[i])
            for j in range(len(velocities)):
                qvel[:] = velocities[j, i]
                com_vel(model, data)
                rne(model, data, 0, bias[j, i])
        return H, bias

    def torque_batch(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`torque` and ``H`` at a batch of states (B, n): ``(p (B, n), H (B, n, n))``.

        Per state only the MuJoCo calls (one position pass, ``H``, three bias evaluations); the sums
        of :meth:`torque` are then done for all rows at once.
        """
        H, bias = self._mass_and_biases(q, np.stack([np.zeros(np.shape(q)), qd + v, qd - v]))  # gravity, qd ± v
        friction = self.model.dof_frictionloss * np.sign(qd)
        p = np.matmul(H, a[:, :, None])[:, :, 0] + 0.25 * (bias[1] - bias[2]) + bias[0] + friction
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
        coriolis = 0.25 * (self._bias(qd + qd) - gravity)
        rest = M @ zero + coriolis + gravity + self.model.dof_frictionloss * np.sign(qd)
        return np.linalg.solve(M, tau - rest), M

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`forward_unchecked` at a batch of states (B, n): ``(qdd, H)``, rows that fail NaN.

        Per state only the MuJoCo calls (one position pass, ``H``, the bias at ``0`` and at ``2 qd``);
        the sums and the solves are done for all rows at once (the same arithmetic, so the same numbers).
        """
        if theta is not None:
            raise TypeError("the true plant has no adaptive weights")
        q, qd, tau = (np.asarray(x, dtype=float) for x in (q, qd, tau))
        H, (gravity, fast) = self._mass_and_biases(q, np.stack([np.zeros(q.shape), qd + qd]))
        rest = 0.25 * (fast - gravity) + gravity + self.model.dof_frictionloss * np.sign(qd)
        return batch_solve(H, tau - rest), H
