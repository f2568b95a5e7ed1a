"""The exact linear-in-parameters regressor of an arm: ``Y(q, q̇, q̇_r, q̈_r) π = H q̈_r + C q̇_r + G + F``.

``C`` is the Christoffel Coriolis matrix (the one for which ``Ḣ − 2C`` is skew), ``F`` the joint
friction of the MJCF, ``damping · q̇ + frictionloss · sgn q̇`` (the oracle's
:class:`~linn_bench.control.plant.MujocoPlantModel` has the Coulomb term only; every shipped MJCF
has ``damping = 0``). The parameters are, in this order:

* per moving body ``k`` (pinocchio's order ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz,
  I_zz]``, the inertia about the body frame's origin, in the body frame): ``10 n``;
* the armature (reflected rotor inertia) of each joint: ``n``;
* the viscous damping of each joint: ``n``;
* the Coulomb friction (``frictionloss``) of each joint: ``n``.

The rigid-body part comes from pinocchio's joint-torque regressor ``Y_ID(q, v, a)`` (``Y_ID π =
RNEA(q, v, a)``, gravity included). ``c(v) = RNEA(q, v, 0) − G(q)`` is the quadratic form of the
Christoffel symbols, so polarisation gives ``C(q, q̇) q̇_r = ¼ [c(q̇ + q̇_r) − c(q̇ − q̇_r)]`` exactly,
and with gravity counted once::

    Y = Y_ID(q, 0, q̈_r) + ¼ [Y_ID(q, q̇ + q̇_r, 0) − Y_ID(q, q̇ − q̇_r, 0)] (+ armature, friction columns)

The kinematics are read from the arm's MJCF by pinocchio's own parser; the true parameters are read
from a (possibly perturbed) MuJoCo model, so a payload or mass scale shows up in ``π`` only.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

N_BODY_PARAMS = 10


class ArmRegressor:
    """The regressor of one arm.

    Args:
        mjcf: path of the arm's MJCF (every joint a hinge at its body's origin).
        gravity: gravity vector (m/s²); the MJCF's ``<option gravity>`` when None.

    Raises:
        ValueError: for a model whose joints are not hinges at their bodies' origins.
    """

    def __init__(self, mjcf: str | Path, gravity: np.ndarray | None = None):
        self.mjcf = str(mjcf)
        mj_model = mujoco.MjModel.from_xml_path(self.mjcf)
        _check_serial_hinges(mj_model)
        self.model = pin.buildModelFromMJCF(self.mjcf)
        if self.model.nv != mj_model.nv:
            raise ValueError(f"pinocchio read {self.model.nv} joints from {mjcf}, MuJoCo {mj_model.nv}")
        self.model.gravity.linear[:] = mj_model.opt.gravity if gravity is None else gravity
        self.data = self.model.createData()
        self.n_joints = int(self.model.nv)
        self.n_params = (N_BODY_PARAMS + 3) * self.n_joints
        self._zero = np.zeros(self.n_joints)

    def rigid(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Pinocchio's joint-torque regressor ``Y_ID(q, v, a)``, (n, 10 n), a fresh array."""
        return pin.computeJointTorqueRegressor(self.model, self.data, q, v, a).copy()

    def __call__(self, q: np.ndarray, qd: np.ndarray, qd_r: np.ndarray, qdd_r: np.ndarray) -> np.ndarray:
        """``Y(q, q̇, q̇_r, q̈_r)``, shape (n, 13 n)."""
        n, zero = self.n_joints, self._zero
        Y = np.empty((n, self.n_params))
        body = self.rigid(q, zero, qdd_r)
        body += 0.25 * (self.rigid(q, qd + qd_r, zero) - self.rigid(q, qd - qd_r, zero))
        Y[:, : N_BODY_PARAMS * n] = body
        Y[:, N_BODY_PARAMS * n:] = 0.0
        idx = np.arange(n)
        k = N_BODY_PARAMS * n
        Y[idx, k + idx] = qdd_r
        Y[idx, k + n + idx] = qd
        Y[idx, k + 2 * n + idx] = np.sign(qd)
        return Y

    def mass_matrix(self, q: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """``H(q)`` of the parameters ``theta``: column ``j`` is ``Y(q, 0, 0, e_j) θ − G(q) θ``."""
        n, zero = self.n_joints, self._zero
        k = N_BODY_PARAMS * n
        rigid = theta[:k]
        gravity = self.rigid(q, zero, zero) @ rigid
        H = np.empty((n, n))
        for j in range(n):
            e = np.zeros(n)
            e[j] = 1.0
            H[:, j] = self.rigid(q, zero, e) @ rigid - gravity
        H[np.arange(n), np.arange(n)] += theta[k: k + n]
        return H


    def estimated_arm(self, theta: np.ndarray) -> tuple | None:
        """A pinocchio ``(model, data)`` of the arm whose links have ``theta``'s inertial parameters.

        None when a link's mass is not positive (pinocchio's inertia needs ``m > 0``).
        """
        k = N_BODY_PARAMS * self.n_joints
        body = np.asarray(theta[:k], dtype=float).reshape(self.n_joints, N_BODY_PARAMS)
        if not np.all(body[:, 0] > 1e-9) or not np.all(np.isfinite(theta)):
            return None
        model = pin.Model(self.model)
        model.armature[:] = 0.0  # pinocchio's CRBA adds the MJCF armature; theta carries its own
        for j in range(self.n_joints):
            model.inertias[j + 1] = pin.Inertia.FromDynamicParameters(body[j].copy())
        return model, model.createData()

    def arm_mass_matrix(self, arm: tuple, q: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """``H(q)`` of ``theta`` (the arm of :meth:`estimated_arm`): CRBA plus the armature."""
        model, data = arm
        M = np.triu(pin.crba(model, data, q))
        M = M + np.triu(M, 1).T
        k = N_BODY_PARAMS * self.n_joints
        M[np.arange(self.n_joints), np.arange(self.n_joints)] += theta[k: k + self.n_joints]
        return M

    def arm_bias(self, arm: tuple, q: np.ndarray, qd: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """``C(q, q̇) q̇ + G(q) + F(q̇)`` of ``theta``: RNEA at zero acceleration plus the friction columns."""
        model, data = arm
        n, k = self.n_joints, N_BODY_PARAMS * self.n_joints
        rest = pin.rnea(model, data, q, qd, self._zero).copy()
        return rest + theta[k + n: k + 2 * n] * qd + theta[k + 2 * n: k + 3 * n] * np.sign(qd)


def _check_serial_hinges(model: mujoco.MjModel) -> None:
    if not np.all(model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE):
        raise ValueError("the regressor handles arms of hinge joints only")
    if np.any(np.abs(model.jnt_pos) > 0):
        raise ValueError("the regressor needs every joint at its body's origin (jnt_pos = 0)")
    if len(set(model.jnt_bodyid.tolist())) != model.njnt:
        raise ValueError("the regressor needs one joint per moving body")


def true_parameters(model: mujoco.MjModel) -> np.ndarray:
    """The parameter vector ``π`` (13 n) of a MuJoCo arm model, in the regressor's order.

    Each moving body's inertia ``I_c`` about its centre of mass (``body_inertia`` in the principal
    frame ``body_iquat``) is moved to the body frame's origin, ``I_o = R I_c Rᵀ + m (|c|² 1 − c cᵀ)``;
    the first moment is ``m c`` with ``c = body_ipos``.
    """
    _check_serial_hinges(model)
    n = int(model.nv)
    theta = np.zeros((N_BODY_PARAMS + 3) * n)
    rot = np.zeros(9)
    for j in range(n):
        body = int(model.jnt_bodyid[j])
        m = float(model.body_mass[body])
        c = model.body_ipos[body].copy()
        mujoco.mju_quat2Mat(rot, model.body_iquat[body])
        R = rot.reshape(3, 3)
        I_o = R @ np.diag(model.body_inertia[body]) @ R.T + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        theta[N_BODY_PARAMS * j: N_BODY_PARAMS * (j + 1)] = [
            m, *(m * c), I_o[0, 0], I_o[0, 1], I_o[1, 1], I_o[0, 2], I_o[1, 2], I_o[2, 2]]
    dof = model.jnt_dofadr
    k = N_BODY_PARAMS * n
    theta[k: k + n] = model.dof_armature[dof]
    theta[k + n: k + 2 * n] = model.dof_damping[dof]
    theta[k + 2 * n:] = model.dof_frictionloss[dof]
    return theta
