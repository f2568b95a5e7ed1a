"""External disturbance torques on the joints (``plant.disturbance*``, issue 24), applied as MuJoCo's
``qfrc_applied`` one physics step at a time (:func:`tasks.common.physics_stepper`).

Physics step ``j`` covers ``[j h, (j + 1) h)``; with the magnitude ``M`` per joint (N m) and the start
``t0``, its torque is, for ``j h ≥ t0`` (0 before):

* ``impulse``: ``M`` while ``j h < t0 + width`` (a rectangular pulse of ``disturbance_width_s``);
* ``step``: ``M``;
* ``noise``: ``M · w_j`` with ``w_j`` standard normal, drawn independently for every physics step and
  joint from the run's seed (white noise at the physics step);
* ``sinusoid``: ``M sin(2π f (j h − t0))`` with ``f = disturbance_hz``.

A time within ``1e-9 h`` of an edge counts as on it.
"""

from __future__ import annotations

import numpy as np

from tasks.plant import PlantPerturbation

#: The random stream of the disturbance noise (beside the run's seed).
DISTURBANCE_STREAM = 2


def disturbance_torques(plant: PlantPerturbation, n: int, n_physics: int, timestep: float,
                        seed: int) -> np.ndarray | None:
    """The external torque of every physics step of an episode, ``(n_physics, n)``; None without one."""
    if not plant.has_disturbance:
        return None
    magnitude = np.broadcast_to(np.asarray(plant.disturbance_nm, dtype=float), (n,))
    t = np.arange(n_physics) * float(timestep)
    tol = 1e-9 * float(timestep)
    start = float(plant.disturbance_start_s)
    on = t >= start - tol
    kind = plant.disturbance
    if kind == "impulse":
        on &= t < start + float(plant.disturbance_width_s) - tol
        shape = np.ones((n_physics, 1))
    elif kind == "step":
        shape = np.ones((n_physics, 1))
    elif kind == "noise":
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), DISTURBANCE_STREAM]))
        shape = rng.standard_normal((n_physics, n))
    else:  # sinusoid
        shape = np.sin(2 * np.pi * float(plant.disturbance_hz) * (t - start))[:, None]
    return np.where(on[:, None], shape * magnitude, 0.0)


def per_control_step(torques: np.ndarray | None, n_steps: int, n_sub: int, n: int) -> np.ndarray:
    """The mean external torque of each control step of ``n_sub`` physics steps (zeros without one)."""
    if torques is None:
        return np.zeros((n_steps, n))
    if n_sub == 1:
        return torques[:n_steps].copy()
    return torques[:n_steps * n_sub].reshape(n_steps, n_sub, n).mean(axis=1)
