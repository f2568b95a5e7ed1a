"""RK4 simulation of a control model under zero-order-hold torques, one trajectory or a batch at once.

A failure (singular ``Ĥ``, a non-finite result or a state beyond ``bound``) is reported in the result,
never raised: :class:`Simulation` says where and why, :func:`simulate_batch` gives each trajectory's
failing sample, and every state from the failing sample on is NaN.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from linn_bench.models.base import AdaptiveControlModel, ControlModel, SingularModelError, singular_rows

DEFAULT_SUBSTEPS = 10
SIM_STEP = 0.001  # s, the RK4 step along a recorded episode (the physics step, whatever the sample period)
DEFAULT_BOUND = 1e4  # |q| or |qd| beyond this counts as a blow-up


@dataclasses.dataclass


class Simulation:
    """A simulated trajectory: ``q[i], qd[i]`` are the states at the end of sample ``i``.

    Attributes:
        q, qd: (T, n); rows from the failing step on are NaN.
        failed_at: index of the sample whose step failed, or None.
        reason: why it failed, or None.
    """

    q: np.ndarray
    qd: np.ndarray
    failed_at: int | None = None
    reason: str | None = None

    @property
    def ok(self) -> bool:
        """True when every step succeeded."""
        return self.failed_at is None


def sim_substeps(period: float) -> int:
    """RK4 substeps per sample of ``period`` seconds for a step of :data:`SIM_STEP` (at least one)."""
    return max(1, int(round(period / SIM_STEP)))


def simulate(control_model: ControlModel, q0: np.ndarray, qd0: np.ndarray, taus: np.ndarray, dt: float,
             substeps: int = DEFAULT_SUBSTEPS, bound: float = DEFAULT_BOUND) -> Simulation:
    """Integrate ``qdd = control_model.forward(q, qd, tau)`` under zero-order-hold torques with RK4.

    The singularity test of every evaluation (condition number of ``Ĥ`` above 1e12, or a non-finite
    result) is done once, batched, after the run; the trajectory up to the first failing evaluation is
    the same as with a test per evaluation, and so is the failure reported.

    Args:
        control_model: the model to simulate (any :class:`ControlModel`, e.g. a fine-tuned adaptive one).
        q0, qd0: start state (n,).
        taus: held torque of each sample (T, n).
        dt: sample period (s).
        substeps: RK4 steps per sample.
        bound: a state component beyond this in magnitude is a blow-up.

    Returns:
        The trajectory; a failure (singular H, non-finite result, blow-up) is reported in it, not raised.
    """
    taus = np.asarray(taus, dtype=float)
    T, n = taus.shape
    q_out, qd_out = np.full((T, n), np.nan), np.full((T, n), np.nan)
    q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
    evals: list[tuple[np.ndarray, np.ndarray | None, np.ndarray]] = []
    with np.errstate(all="ignore"):
        failed_at, reason = _rk4(_unchecked(control_model), q, qd, taus, dt / substeps, substeps, bound,
                                 q_out, qd_out, evals)
    checked = [(i, e) for i, e in enumerate(evals) if e[1] is not None]
    if checked:
        H = np.stack([e[1] for _, e in checked])
        qdd = np.stack([e[2] for _, e in checked])
        bad = singular_rows(H) | ~np.isfinite(qdd).all(axis=1)
        if bad.any():
            first = int(np.argmax(bad))
            i_eval, (q_bad, _, _) = checked[first]
            sample = i_eval // (4 * substeps)
            if failed_at is None or sample <= failed_at:
                failed_at = sample
                reason = f"forward model failed: learned H is singular at q = {np.round(q_bad, 4).tolist()}"
    if failed_at is not None:
        q_out[failed_at:], qd_out[failed_at:] = np.nan, np.nan
        return Simulation(q_out, qd_out, failed_at=failed_at, reason=reason)
    return Simulation(q_out, qd_out)


def _unchecked(model: Any):
    """``model.forward_unchecked``, or its checked ``forward`` for a model that has only that."""
    fast = getattr(model, "forward_unchecked", None)
    if fast is not None:
        return fast
    return lambda q, qd, tau: (model.forward(q, qd, tau), None)


def _forward_batch(model: Any, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, theta: Any):
    """``model.forward_batch``, or a loop over its ``forward`` (failing rows NaN) for a model without it."""
    batch = getattr(model, "forward_batch", None)
    if batch is not None:
        return batch(q, qd, tau, theta)
    return ControlModel.forward_batch(model, q, qd, tau, theta)


def _rk4(fwd: Any, q: np.ndarray, qd: np.ndarray, taus: np.ndarray, h: float, substeps: int, bound: float,
         q_out: np.ndarray, qd_out: np.ndarray, evals: list) -> tuple[int | None, str | None]:
    """RK4 from ``(q, qd)``; fills the outputs and ``evals`` (stage q, H, qdd); returns (failed_at, reason)."""
    q_arg = q

    def f(qq: np.ndarray, vv: np.ndarray, tau: np.ndarray) -> np.ndarray:
        nonlocal q_arg
        q_arg = qq
        acc, H = fwd(qq, vv, tau)
        evals.append((qq, H, acc))
        return acc

    for i in range(taus.shape[0]):
        tau = taus[i]
        try:
            for _ in range(substeps):
                a1 = f(q, qd, tau)
                a2 = f(q + 0.5 * h * qd, qd + 0.5 * h * a1, tau)
                v2 = qd + 0.5 * h * a1
                a3 = f(q + 0.5 * h * v2, qd + 0.5 * h * a2, tau)
                v3 = qd + 0.5 * h * a2
                a4 = f(q + h * v3, qd + h * a3, tau)
                v4 = qd + h * a3
                q = q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
                qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        except np.linalg.LinAlgError:
            return i, f"forward model failed: learned H is singular at q = {np.round(q_arg, 4).tolist()}"
        except (SingularModelError, FloatingPointError) as err:
            return i, f"forward model failed: {err}"
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            return i, "state is not finite"
        if max(np.abs(q).max(), np.abs(qd).max()) > bound:
            return i, f"state left |x| <= {bound:g}"
        q_out[i], qd_out[i] = q, qd
    return None, None


def simulate_batch(control_model: ControlModel, q0: np.ndarray, qd0: np.ndarray, taus: np.ndarray, dt: float,
                   substeps: int = DEFAULT_SUBSTEPS, bound: float = DEFAULT_BOUND,
                   theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`simulate` for B trajectories at once (the same RK4, batched over trajectories).

    Args:
        q0, qd0: start states (B, n).
        taus: held torques (B, T, n).
        theta: per-trajectory flat weights (B, P) of an adaptive model, or None for its current weights.

    Returns:
        ``q``, ``qd`` (B, T, n), NaN from each trajectory's failing sample on, and ``failed_at`` (B,),
        the failing sample or -1.
    """
    taus = np.asarray(taus, dtype=float)
    B, T, n = taus.shape
    q, qd = np.array(q0, dtype=float), np.array(qd0, dtype=float)
    q_out, qd_out = np.full((B, T, n), np.nan), np.full((B, T, n), np.nan)
    failed = np.full(B, -1)
    h = dt / substeps
    if theta is not None and isinstance(control_model, AdaptiveControlModel):
        theta = control_model.weight_views(np.asarray(theta))  # once, not at every evaluation
    checks: list[tuple[int, np.ndarray, np.ndarray | None]] = []  # (sample, qdd, H) of every evaluation

    def f(qq, vv, tau, i):
        acc, H = _forward_batch(control_model, qq, vv, tau, theta)
        checks.append((i, acc, H))
        return acc

    with np.errstate(all="ignore"):
        for i in range(T):
            tau = taus[:, i]
            for _ in range(substeps):
                a1 = f(q, qd, tau, i)
                a2 = f(q + 0.5 * h * qd, qd + 0.5 * h * a1, tau, i)
                v2 = qd + 0.5 * h * a1
                a3 = f(q + 0.5 * h * v2, qd + 0.5 * h * a2, tau, i)
                v3 = qd + 0.5 * h * a2
                a4 = f(q + h * v3, qd + h * a3, tau, i)
                v4 = qd + h * a3
                q = q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
                qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            out = ~(np.isfinite(q).all(axis=1) & np.isfinite(qd).all(axis=1))
            out |= np.maximum(np.abs(q).max(axis=1), np.abs(qd).max(axis=1)) > bound
            failed[out & (failed < 0)] = i
            q_out[:, i], qd_out[:, i] = q, qd
            if (failed >= 0).all():
                break
        # One batched singularity test over every evaluation; a trajectory fails at its first bad one.
        samples = np.array([c[0] for c in checks])
        bad = ~np.isfinite(np.stack([c[1] for c in checks])).all(axis=2)  # (E, B)
        if all(c[2] is not None for c in checks) and checks:
            bad |= singular_rows(np.stack([c[2] for c in checks]))
        first = np.where(bad.any(axis=0), samples[np.argmax(bad, axis=0)], T)
        failed = np.where(failed < 0, first, np.minimum(failed, first))
        failed[failed >= T] = -1
    after = np.arange(T)[None, :] >= np.where(failed < 0, T, failed)[:, None]
    q_out[after], qd_out[after] = np.nan, np.nan
    return q_out, qd_out, failed
