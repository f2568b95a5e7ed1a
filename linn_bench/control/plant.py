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
