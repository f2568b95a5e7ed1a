"""The true dynamics of every arm, by name: the references that tests and metrics compare with.

The arm-level functions (``H(task, q)``, ``C``, ``G``, ``friction``, ``inverse_dynamics``, ...) ask the
arm object (``tasks.get_arm(task).reference_dynamics()``): the closed forms of
:mod:`tasks.closed_form` for the two paper arms, MuJoCo's dynamics for an arm without one
(:class:`tasks.arm.MujocoDynamics`). Every function is vectorised over leading batch axes.

Sign convention: ``tau = H qdd + C qd + G + F(qd)`` is the torque the motors apply (the paper's
``tau_u``).
"""

from __future__ import annotations

import numpy as np

import tasks
from linn_bench.core.dataset import Dataset
from linn_bench.models.base import ControlModel, SingularModelError


def _arm(task: str):
    return tasks.get_arm(task)


def _dynamics(task: str):
    """The reference dynamics of an arm (closed form where it has one, MuJoCo otherwise)."""
    return _arm(task).reference_dynamics()


def n_joints(task: str) -> int:
    """Number of joints of an arm."""
    return _arm(task).n_joints


# ---------------------------------------------------------------------------------------------
# Generic pieces


def H(task: str, q: np.ndarray) -> np.ndarray:
    """True inertia matrix of an arm, (..., n, n)."""
    return _dynamics(task).H(q)


def dH(task: str, q: np.ndarray) -> np.ndarray:
    """Partial derivatives ``dH_ij / dq_k`` of the true inertia matrix, (..., n, n, n)."""
    return _dynamics(task).dH(q)


def C(task: str, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """True Coriolis matrix (Christoffel form), (..., n, n)."""
    return _dynamics(task).C(q, qd)


def G(task: str, q: np.ndarray) -> np.ndarray:
    """True gravity torques, (..., n)."""
    return _dynamics(task).G(q)


def friction(task: str, qd: np.ndarray) -> np.ndarray:
    """Coulomb friction torque the motors must overcome, ``0.02 sgn(qd)``, (..., n)."""
    return _dynamics(task).friction(qd)


def inverse_dynamics(task: str, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                     with_friction: bool = True) -> np.ndarray:
    """Motor torques ``H qdd + C qd + G (+ F)`` that produce ``qdd``, (..., n)."""
    tau = (np.einsum("...ij,...j->...i", H(task, q), qdd)
           + np.einsum("...ij,...j->...i", C(task, q, qd), qd) + G(task, q))
    return tau + friction(task, qd) if with_friction else tau


def forward_dynamics(task: str, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                     with_friction: bool = True) -> np.ndarray:
    """Accelerations ``H^-1 (tau - C qd - G (- F))``, (..., n).

    The friction here is the smooth-sided ``sgn`` of eq. (20), not MuJoCo's stiction constraint.
    """
    rest = np.einsum("...ij,...j->...i", C(task, q, qd), qd) + G(task, q)
    if with_friction:
        rest = rest + friction(task, qd)
    return np.linalg.solve(H(task, q), (tau - rest)[..., None])[..., 0]


class AnalyticControlModel(ControlModel):
    """The true model of an arm as a :class:`ControlModel` (one state at a time).

    Used as the "perfect model" in tests and as a reference for the identification metrics.
    """

    def __init__(self, task: str, with_friction: bool = True):
        self.n_joints = n_joints(task)
        self.task = task
        self.with_friction = with_friction

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        out = H(self.task, q) @ a + C(self.task, q, qd) @ v + G(self.task, q)
        return out + friction(self.task, qd) if self.with_friction else out

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        return H(self.task, q)

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        try:
            return forward_dynamics(self.task, q, qd, tau, self.with_friction)
        except np.linalg.LinAlgError as err:  # cannot happen for the true arms; kept for the interface
            raise SingularModelError(str(err)) from err


def random_dataset(task: str, n_samples: int, seed: int, q_range: float = np.pi, qd_range: float = 5.0,
                   qdd_range: float = 10.0, train_fraction: float = 0.8, with_friction: bool = True):
    """A clean dataset of independent random states, torques from the true inverse dynamics.

    For tests and sanity checks of identification: ``q``, ``qd``, ``qdd`` uniform in the given ranges,
    ``tau`` exact (with the ``sgn`` friction). The interval fields ``q0``/``q1`` repeat ``q`` (every sample
    is its own segment), so it is not meant for the simulation metrics.
    """
    n = n_joints(task)
    rng = np.random.default_rng(seed)
    q = rng.uniform(-q_range, q_range, (n_samples, n))
    qd = rng.uniform(-qd_range, qd_range, (n_samples, n))
    qdd = rng.uniform(-qdd_range, qdd_range, (n_samples, n))
    tau = inverse_dynamics(task, q, qd, qdd, with_friction)
    n_train = int(round(train_fraction * n_samples))
    return Dataset(t=np.zeros(n_samples), q=q, qd=qd, qdd=qdd, tau=tau, q0=q.copy(), qd0=qd.copy(), q1=q.copy(),
                   qd1=qd.copy(), segment=np.arange(n_samples), split={"train": [0, n_train], "test": [n_train, n_samples]},
                   meta={"task": task, "dt": 0.01, "source": "analytic.random_dataset", "seed": seed})
