"""Closed-form rigid-body models of the two paper arms: the references that tests and metrics compare with.

* ``two_joint``: eq. (20) of the paper, ``a = [2.9, 0.76, 0.87, 3.04, 0.87]``, ``g = 9.8``, Coulomb
  friction ``0.02 sgn(qd)``.
* ``three_joint``: the yaw-pitch-pitch arm with the parameters that ``assets/mjcf/three_joint.xml``
  holds (slender-rod transverse inertia ``m l^2 / 12``, axial ``m r^2 / 2`` with ``r = 0.02 m``),
  ``g = 9.81``, friction ``0.02 sgn(qd)``.

C comes from the Christoffel symbols of H, with the partial derivatives ``dH[..., i, j, k] =
dH_ij / dq_k`` in closed form. Every function is vectorised over leading batch axes: ``q`` and ``qd``
are ``(..., n)``, matrices ``(..., n, n)``. Sign convention: ``tau = H qdd + C qd + G + F(qd)`` is the
torque the motors apply (the paper's ``tau_u``), with ``F = 0.02 sgn(qd)``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

TWO_JOINT_A = (2.9, 0.76, 0.87, 3.04, 0.87)
TWO_JOINT_G = 9.8
FRICTION = 0.02  # N m, Coulomb friction of every joint of both arms

THREE_JOINT_PARAMS = {
    "I1": 0.30, "m2": 15.46, "l2": 0.432, "lc2": 0.216, "m3": 9.55, "l3": 0.434, "lc3": 0.164,
    "r": 0.02, "g": 9.81,
}


@dataclasses.dataclass(frozen=True)
class ClosedForm:
    """Closed-form dynamics of one arm, vectorised over leading batch axes.

    Attributes:
        H: ``q -> H(q)``, (..., n, n).
        dH: ``q -> dH[..., i, j, k] = dH_ij / dq_k``, (..., n, n, n).
        G: ``q -> G(q)``, (..., n).
        C_matrix: ``(q, qd) -> C(q, qd)``, (..., n, n), when the arm prints its own; None: the
            Christoffel form of ``dH``.
        friction_coulomb: Coulomb friction of every joint (N m).
    """

    H: Callable[[np.ndarray], np.ndarray]
    dH: Callable[[np.ndarray], np.ndarray]
    G: Callable[[np.ndarray], np.ndarray]
    C_matrix: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    friction_coulomb: float = FRICTION

    def C(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Coriolis matrix, (..., n, n)."""
        return self.C_matrix(q, qd) if self.C_matrix is not None else christoffel_C(self.dH(q), qd)

    def friction(self, qd: np.ndarray) -> np.ndarray:
        """Coulomb friction torque the motors must overcome, (..., n)."""
        return self.friction_coulomb * np.sign(qd)


def christoffel_C(dH: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``C_ij = sum_k c_ijk qd_k`` with ``c_ijk = (dH_ij/dq_k + dH_ik/dq_j - dH_jk/dq_i) / 2``."""
    c = 0.5 * (dH + np.swapaxes(dH, -1, -2) - np.moveaxis(dH, -1, -3))
    return np.einsum("...ijk,...k->...ij", c, qd)



# ---------------------------------------------------------------------------------------------
# two_joint, eq. (20)


def two_joint_H(q: np.ndarray) -> np.ndarray:
    """Inertia matrix of eq. (20), (..., 2, 2)."""
    a1, a2, a3, _, _ = TWO_JOINT_A
    c2 = np.cos(q[..., 1])
    H = np.empty(q.shape[:-1] + (2, 2))
    H[..., 0, 0] = a1 + a2 + 2 * a3 * c2
    H[..., 0, 1] = H[..., 1, 0] = a2 + a3 * c2
    H[..., 1, 1] = a2
    return H


def two_joint_dH(q: np.ndarray) -> np.ndarray:
    """Partial derivatives ``dH[..., i, j, k] = dH_ij / dq_k`` of eq. (20), (..., 2, 2, 2)."""
    a3 = TWO_JOINT_A[2]
    s2 = np.sin(q[..., 1])
    dH = np.zeros(q.shape[:-1] + (2, 2, 2))
    dH[..., 0, 0, 1] = -2 * a3 * s2
    dH[..., 0, 1, 1] = dH[..., 1, 0, 1] = -a3 * s2
    return dH


def two_joint_C(q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Coriolis matrix of eq. (20), (..., 2, 2), as printed in the paper."""
    a3 = TWO_JOINT_A[2]
    s2 = np.sin(q[..., 1])
    C = np.zeros(q.shape[:-1] + (2, 2))
    C[..., 0, 0] = -a3 * qd[..., 1] * s2
    C[..., 0, 1] = -a3 * (qd[..., 0] + qd[..., 1]) * s2
    C[..., 1, 0] = a3 * qd[..., 0] * s2
    return C


def two_joint_G(q: np.ndarray) -> np.ndarray:
    """Gravity torques of eq. (20), (..., 2)."""
    _, _, _, a4, a5 = TWO_JOINT_A
    g = TWO_JOINT_G
    c12 = np.cos(q[..., 0] + q[..., 1])
    return np.stack([a4 * g * np.cos(q[..., 0]) + a5 * g * c12, a5 * g * c12], axis=-1)


# ---------------------------------------------------------------------------------------------
# three_joint, DESIGN §2


def _three_joint_inertias() -> dict[str, float]:
    p = THREE_JOINT_PARAMS
    # Rounded to 8 decimals, as the MJCF writes them (forearm: 0.14989998 for 0.1498999833...).
    return {
        "Ix2": round(p["m2"] * p["l2"] ** 2 / 12, 8), "Iz2": round(p["m2"] * p["r"] ** 2 / 2, 8),
        "Ix3": round(p["m3"] * p["l3"] ** 2 / 12, 8), "Iz3": round(p["m3"] * p["r"] ** 2 / 2, 8),
    }


def three_joint_H(q: np.ndarray) -> np.ndarray:
    """Inertia matrix of the yaw–pitch–pitch arm, (..., 3, 3)."""
    p, i = THREE_JOINT_PARAMS, _three_joint_inertias()
    q2, q3 = q[..., 1], q[..., 2]
    s2, c2, s23, c23, c3 = np.sin(q2), np.cos(q2), np.sin(q2 + q3), np.cos(q2 + q3), np.cos(q3)
    m2, m3, l2, lc2, lc3 = p["m2"], p["m3"], p["l2"], p["lc2"], p["lc3"]
    H = np.zeros(q.shape[:-1] + (3, 3))
    H[..., 0, 0] = (p["I1"] + i["Ix2"] * s2**2 + i["Iz2"] * c2**2 + i["Ix3"] * s23**2 + i["Iz3"] * c23**2
                    + m2 * lc2**2 * s2**2 + m3 * (l2 * s2 + lc3 * s23) ** 2)
    H[..., 1, 1] = i["Ix2"] + i["Ix3"] + m2 * lc2**2 + m3 * (l2**2 + lc3**2 + 2 * l2 * lc3 * c3)
    H[..., 1, 2] = H[..., 2, 1] = i["Ix3"] + m3 * lc3 * (lc3 + l2 * c3)
    H[..., 2, 2] = i["Ix3"] + m3 * lc3**2
    return H


def three_joint_dH(q: np.ndarray) -> np.ndarray:
    """Partial derivatives ``dH[..., i, j, k] = dH_ij / dq_k`` of :func:`three_joint_H`."""
    p, i = THREE_JOINT_PARAMS, _three_joint_inertias()
    q2, q3 = q[..., 1], q[..., 2]
    s2, c2, s23, c23, s3 = np.sin(q2), np.cos(q2), np.sin(q2 + q3), np.cos(q2 + q3), np.sin(q3)
    m2, m3, l2, lc2, lc3 = p["m2"], p["m3"], p["l2"], p["lc2"], p["lc3"]
    reach = l2 * s2 + lc3 * s23
    d23 = 2 * (i["Ix3"] - i["Iz3"]) * s23 * c23
    dH = np.zeros(q.shape[:-1] + (3, 3, 3))
    dH[..., 0, 0, 1] = (2 * (i["Ix2"] - i["Iz2"] + m2 * lc2**2) * s2 * c2 + d23
                        + 2 * m3 * reach * (l2 * c2 + lc3 * c23))
    dH[..., 0, 0, 2] = d23 + 2 * m3 * reach * lc3 * c23
    dH[..., 1, 1, 2] = -2 * m3 * l2 * lc3 * s3
    dH[..., 1, 2, 2] = dH[..., 2, 1, 2] = -m3 * l2 * lc3 * s3
    return dH


def three_joint_G(q: np.ndarray) -> np.ndarray:
    """Gravity torques of the yaw–pitch–pitch arm, (..., 3)."""
    p = THREE_JOINT_PARAMS
    s2, s23 = np.sin(q[..., 1]), np.sin(q[..., 1] + q[..., 2])
    g, m2, m3, l2, lc2, lc3 = p["g"], p["m2"], p["m3"], p["l2"], p["lc2"], p["lc3"]
    zero = np.zeros_like(s2)
    return np.stack([zero, -g * (m2 * lc2 * s2 + m3 * (l2 * s2 + lc3 * s23)), -g * m3 * lc3 * s23], axis=-1)


#: The closed forms the arm objects ``tasks.two_joint.ARM`` / ``tasks.three_joint.ARM`` carry.
TWO_JOINT = ClosedForm(H=two_joint_H, dH=two_joint_dH, G=two_joint_G, C_matrix=two_joint_C)
THREE_JOINT = ClosedForm(H=three_joint_H, dH=three_joint_dH, G=three_joint_G)
