"""Physics-guided feature maps of LINN (paper 3.1, 4.1, 4.2): the inputs of the H, C, G, F sub-networks.

Three maps, each with a batched torch version (training) and a one-state NumPy version (control loop):

* ``"eq21"`` — eq. (21), for any number of joints (element-wise products):
  ``phi_H = [q, cos q, sin q]``, ``phi_C = [qd cos q, qd sin q]``,
  ``phi_G = [cos q, sin q, cos^2 q, sin^2 q]``, ``phi_F = [qd, sgn qd]``.
* ``"augmented"`` — eq. (21) plus the terms of 4.1: ``phi_C += [qd ⊗ cos q, qd ⊗ sin q]`` and
  ``phi_G += [cos q ⊗ cos q, sin q ⊗ sin q]`` (``(x ⊗ y)[i n + j] = x_i y_j``), so that a linear
  combination of the features (plus a constant) represents eq. (20) exactly.
* ``"dictionary"`` — for the yaw–pitch–pitch arm only (the arm objects say which maps they allow,
  ``tasks.arm.Arm.feature_sets``; this module checks only that the joint count fits): a dictionary in which H, C and G of the yaw–pitch–pitch arm
  (DESIGN §2) are affine. With ``s2 = sin q2``, ``c2 = cos q2``, ``s23 = sin(q2 + q3)``,
  ``c23 = cos(q2 + q3)``, ``c3 = cos q3``, ``s3 = sin q3``:

  - ``phi_H = [s2^2, s23^2, s2 s23, c3]``: H11 = const + A s2^2 + B s23^2 + D s2 s23 (the ``c^2``
    terms are ``1 - s^2``), H22 and H23 are const + E c3, H33 is const;
  - ``phi_C = qd ⊗ [s2 c2, s23 c23, c2 s23, s2 c23, s3]`` (15 terms): the Christoffel symbols
    ``(dH_ij/dq_k + dH_ik/dq_j - dH_jk/dq_i) / 2`` hold only ``dH11/dq2 = 2A s2 c2 + 2B s23 c23 +
    D (c2 s23 + s2 c23)``, ``dH11/dq3 = 2B s23 c23 + D s2 c23`` and ``dH22/dq3, dH23/dq3 ∝ s3``, and
    every entry of C is a sum of ``qd_k`` times one of them;
  - ``phi_G = [s2, s23]``: ``G = [0, -g (m2 lc2 s2 + m3 (l2 s2 + lc3 s23)), -g m3 lc3 s23]``;
  - ``phi_F = [qd, sgn qd]``.

  The constant term is the sub-network's bias (the "constant 1" of the last-layer basis).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from linn_bench.core.errors import UsageError

PARTS = ("H", "C", "G", "F")
FEATURE_SETS = ("eq21", "augmented", "dictionary")


def check(features: str, n_joints: int) -> None:
    """Raise UsageError unless ``features`` names a map that exists for ``n_joints`` joints."""
    if features not in FEATURE_SETS:
        raise UsageError(f"unknown model.features {features!r}; choose from: {', '.join(FEATURE_SETS)}")
    if features == "dictionary" and n_joints != 3:
        raise UsageError(f"model.features 'dictionary' is the three_joint dictionary; got {n_joints} joints "
                         "(use 'eq21' or 'augmented')")


def dims(features: str, n_joints: int) -> dict[str, int]:
    """Number of features per part."""
    check(features, n_joints)
    n = n_joints
    if features == "dictionary":
        return {"H": 4, "C": 15, "G": 2, "F": 6}
    extra = features == "augmented"
    return {"H": 3 * n, "C": 2 * n + (2 * n * n if extra else 0), "G": 4 * n + (2 * n * n if extra else 0),
            "F": 2 * n}


def torch_features(features: str, q: torch.Tensor, qd: torch.Tensor) -> dict[str, torch.Tensor]:
    """Features per part for a batch: ``q``, ``qd`` (B, n) -> ``{part: (B, d_part)}``."""
    check(features, q.shape[-1])
    phi_F = torch.cat([qd, torch.sign(qd)], dim=-1)
    if features == "dictionary":
        s2, c2 = torch.sin(q[:, 1]), torch.cos(q[:, 1])
        s23, c23 = torch.sin(q[:, 1] + q[:, 2]), torch.cos(q[:, 1] + q[:, 2])
        s3, c3 = torch.sin(q[:, 2]), torch.cos(q[:, 2])
        trig = torch.stack([s2 * c2, s23 * c23, c2 * s23, s2 * c23, s3], dim=-1)
        return {
            "H": torch.stack([s2 * s2, s23 * s23, s2 * s23, c3], dim=-1),
            "C": _outer_t(qd, trig),
            "G": torch.stack([s2, s23], dim=-1),
            "F": phi_F,
        }
    c, s = torch.cos(q), torch.sin(q)
    phi = {
        "H": torch.cat([q, c, s], dim=-1),
        "C": torch.cat([qd * c, qd * s], dim=-1),
        "G": torch.cat([c, s, c * c, s * s], dim=-1),
        "F": phi_F,
    }
    if features == "augmented":
        phi["C"] = torch.cat([phi["C"], _outer_t(qd, c), _outer_t(qd, s)], dim=-1)
        phi["G"] = torch.cat([phi["G"], _outer_t(c, c), _outer_t(s, s)], dim=-1)
    return phi


def numpy_features(features: str, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """Features per part at one state: ``q``, ``qd`` (n,) -> ``{part: (d_part,)}``.

    No validation here: this is the per-step path (call :func:`check` once beforehand).
    """
    phi_F = np.concatenate([qd, np.sign(qd)])
    if features == "dictionary":
        s2, c2 = np.sin(q[1]), np.cos(q[1])
        s23, c23 = np.sin(q[1] + q[2]), np.cos(q[1] + q[2])
        s3, c3 = np.sin(q[2]), np.cos(q[2])
        trig = np.array([s2 * c2, s23 * c23, c2 * s23, s2 * c23, s3])
        return {"H": np.array([s2 * s2, s23 * s23, s2 * s23, c3]), "C": np.outer(qd, trig).ravel(),
                "G": np.array([s2, s23]), "F": phi_F}
    c, s = np.cos(q), np.sin(q)
    phi = {"H": np.concatenate([q, c, s]), "C": np.concatenate([qd * c, qd * s]),
           "G": np.concatenate([c, s, c * c, s * s]), "F": phi_F}
    if features == "augmented":
        phi["C"] = np.concatenate([phi["C"], np.outer(qd, c).ravel(), np.outer(qd, s).ravel()])
        phi["G"] = np.concatenate([phi["G"], np.outer(c, c).ravel(), np.outer(s, s).ravel()])
    return phi


def _outer_t(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Row-wise ``vec(x ⊗ y)``: (B, n), (B, m) -> (B, n m) with entry ``i m + j = x_i y_j``."""
    return (x.unsqueeze(-1) * y.unsqueeze(-2)).flatten(-2)


def numpy_features_batch(features: str, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
    """:func:`numpy_features` at a batch of states: ``q``, ``qd`` (B, n) -> ``{part: (B, d_part)}``.

    Element for element the same arithmetic as the one-state version.
    """
    phi_F = np.concatenate([qd, np.sign(qd)], axis=-1)
    if features == "dictionary":
        s2, c2 = np.sin(q[:, 1]), np.cos(q[:, 1])
        s23, c23 = np.sin(q[:, 1] + q[:, 2]), np.cos(q[:, 1] + q[:, 2])
        s3, c3 = np.sin(q[:, 2]), np.cos(q[:, 2])
        trig = np.stack([s2 * c2, s23 * c23, c2 * s23, s2 * c23, s3], axis=-1)
        return {"H": np.stack([s2 * s2, s23 * s23, s2 * s23, c3], axis=-1), "C": _outer_np(qd, trig),
                "G": np.stack([s2, s23], axis=-1), "F": phi_F}
    c, s = np.cos(q), np.sin(q)
    phi = {"H": np.concatenate([q, c, s], axis=-1), "C": np.concatenate([qd * c, qd * s], axis=-1),
           "G": np.concatenate([c, s, c * c, s * s], axis=-1), "F": phi_F}
    if features == "augmented":
        phi["C"] = np.concatenate([phi["C"], _outer_np(qd, c), _outer_np(qd, s)], axis=-1)
        phi["G"] = np.concatenate([phi["G"], _outer_np(c, c), _outer_np(s, s)], axis=-1)
    return phi


def _outer_np(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Row-wise ``vec(x ⊗ y)``: (B, n), (B, m) -> (B, n m)."""
    return (x[:, :, None] * y[:, None, :]).reshape(len(x), -1)


def numpy_features_into(features: str, q: np.ndarray, qd: np.ndarray, out: dict[str, np.ndarray]) -> None:
    """:func:`numpy_features` written into preallocated buffers (``out[part][:d_part]``), no allocation.

    The per-step path of the fused controller; element for element the same arithmetic.
    """
    H, C, G, F = out["H"], out["C"], out["G"], out["F"]
    n = q.shape[0]
    F[:n] = qd
    np.sign(qd, out=F[n:2 * n])
    if features == "dictionary":  # plain floats: libm's sin and cos, as NumPy's (checked in the tests)
        _, q1, q2 = q.tolist()
        try:
            s2, c2 = math.sin(q1), math.cos(q1)
            s23, c23 = math.sin(q1 + q2), math.cos(q1 + q2)
            s3, c3 = math.sin(q2), math.cos(q2)
        except ValueError:  # an infinite angle (a blown-up simulation): NumPy's NaN, as before
            s2, c2 = np.sin(q1), np.cos(q1)
            s23, c23 = np.sin(q1 + q2), np.cos(q1 + q2)
            s3, c3 = np.sin(q2), np.cos(q2)
        H[:4] = s2 * s2, s23 * s23, s2 * s23, c3
        trig = out["_trig"] if "_trig" in out else np.empty(5)
        trig[:] = s2 * c2, s23 * c23, c2 * s23, s2 * c23, s3
        np.multiply(qd[:, None], trig, out=C[:15].reshape(3, 5))
        G[:2] = s2, s23
        return
    H[:n] = q
    c, s = H[n:2 * n], H[2 * n:3 * n]
    np.cos(q, out=c)
    np.sin(q, out=s)
    cs = H[n:3 * n].reshape(2, n)  # [cos q; sin q]
    np.multiply(qd, cs, out=C[:2 * n].reshape(2, n))  # [qd cos q, qd sin q]
    G[:2 * n] = H[n:3 * n]
    np.multiply(cs, cs, out=G[2 * n:4 * n].reshape(2, n))  # [cos² q, sin² q]
    if features == "augmented":
        m = n * n
        np.multiply(qd[:, None], c, out=C[2 * n:2 * n + m].reshape(n, n))
        np.multiply(qd[:, None], s, out=C[2 * n + m:2 * n + 2 * m].reshape(n, n))
        np.multiply(c[:, None], c, out=G[4 * n:4 * n + m].reshape(n, n))
        np.multiply(s[:, None], s, out=G[4 * n + m:4 * n + 2 * m].reshape(n, n))
