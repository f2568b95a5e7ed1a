"""Identification metrics of a learned model on a test dataset (issue 3, item 6).

Names (every per-joint value is a list, joint order):

* ``test_tau_mse`` — eq. (9) per joint, ``mean_i (tau_hat_ij - tau_ij)^2``;
* ``tau_sq_err_mean`` — ``mean_i sum_j (tau_hat_ij - tau_ij)^2``;
* ``test_tau_nmse`` — ``test_tau_mse`` over the test torques' variance per joint (``np.var``): 1 for
  the constant predictor ``mean(tau_test)``, 0 for the exact model (:func:`nmse`);
* ``bfr_q_sim``, ``bfr_qd_sim`` — BFR per joint of the learned forward model simulated from each test
  segment's first state ``(q0, qd0)`` under the logged zero-order-hold torques (RK4, ``substeps``
  per 0.01 s sample), against the logged end states ``q1``, ``qd1`` of all segments together;
  when a simulation fails (singular H, non-finite or ``|x| > bound``) every BFR of the run is 0 and
  ``sim_failed_at_s`` says when (seconds into the failing segment), else it is None;
* ``bfr_q_onestep``, ``bfr_qd_onestep`` — BFR of one-sample predictions from every true logged start
  state; ``onestep_failed`` counts the samples whose step failed, and the BFR is over the others
  (0 when all fail);
* ``H_rmse``, ``Cqd_rmse``, ``G_rmse`` and ``H_rel_err``, ``Cqd_rel_err``, ``G_rel_err`` — component
  errors against the true arm at the test states: RMS of the (Frobenius) error, and that RMS over the
  RMS of the truth. Truth: eq. (20) for two_joint (:mod:`linn_bench.analytic`), MuJoCo's mass matrix
  and bias forces for three_joint (bias with qd = 0 is G).

BFR, paper 3.1: ``100 % · max(1 − ||x − x̂|| / ||x − mean(x)||, 0)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

from linn_bench import analytic
from linn_bench.data.dataset import Dataset
from linn_bench.models.base import ControlModel, DynamicsModel, SingularModelError

DEFAULT_SUBSTEPS = 10
DEFAULT_BOUND = 1e4  # |q| or |qd| beyond this counts as a blow-up


def bfr(x: np.ndarray, x_hat: np.ndarray) -> np.ndarray:
    """Best fit ratio (%) per column of ``x`` (T, n) against ``x_hat`` (T, n); 1-D input gives a scalar."""
    x, x_hat = np.asarray(x, dtype=float), np.asarray(x_hat, dtype=float)
    num = np.linalg.norm(x - x_hat, axis=0)
    den = np.linalg.norm(x - x.mean(axis=0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(den > 0, 1.0 - num / den, np.where(num == 0, 1.0, 0.0))
    ratio = np.where(np.isfinite(ratio), ratio, 0.0)
    return 100.0 * np.maximum(ratio, 0.0)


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


def simulate(control_model: ControlModel, q0: np.ndarray, qd0: np.ndarray, taus: np.ndarray, dt: float,
             substeps: int = DEFAULT_SUBSTEPS, bound: float = DEFAULT_BOUND) -> Simulation:
    """Integrate ``qdd = control_model.forward(q, qd, tau)`` under zero-order-hold torques with RK4.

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
    h = dt / substeps
    fwd = control_model.forward
    with np.errstate(over="ignore", invalid="ignore"):
        return _rk4(fwd, q, qd, taus, h, substeps, bound, q_out, qd_out)


def _rk4(fwd: Any, q: np.ndarray, qd: np.ndarray, taus: np.ndarray, h: float, substeps: int, bound: float,
         q_out: np.ndarray, qd_out: np.ndarray) -> Simulation:
    for i in range(taus.shape[0]):
        tau = taus[i]
        try:
            for _ in range(substeps):
                a1 = fwd(q, qd, tau)
                a2 = fwd(q + 0.5 * h * qd, qd + 0.5 * h * a1, tau)
                v2 = qd + 0.5 * h * a1
                a3 = fwd(q + 0.5 * h * v2, qd + 0.5 * h * a2, tau)
                v3 = qd + 0.5 * h * a2
                a4 = fwd(q + h * v3, qd + h * a3, tau)
                v4 = qd + h * a3
                q = q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
                qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        except (SingularModelError, np.linalg.LinAlgError, FloatingPointError) as err:
            return Simulation(q_out, qd_out, failed_at=i, reason=f"forward model failed: {err}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
            return Simulation(q_out, qd_out, failed_at=i, reason="state is not finite")
        if max(np.abs(q).max(), np.abs(qd).max()) > bound:
            return Simulation(q_out, qd_out, failed_at=i, reason=f"state left |x| <= {bound:g}")
        q_out[i], qd_out[i] = q, qd
    return Simulation(q_out, qd_out)


def simulation_metrics(control_model: ControlModel, test: Dataset, substeps: int = DEFAULT_SUBSTEPS,
                       bound: float = DEFAULT_BOUND) -> dict[str, Any]:
    """``bfr_q_sim``, ``bfr_qd_sim``, ``sim_failed_at_s`` (and the failing segment) on ``test``."""
    n, dt = test.n_joints, test.dt
    q_hat, qd_hat = np.full((test.n_samples, n), np.nan), np.full((test.n_samples, n), np.nan)
    failure: dict[str, Any] = {"sim_failed_at_s": None, "sim_failed_segment": None, "sim_failure": None}
    for k, rows in enumerate(test.segments()):
        sim = simulate(control_model, test.q0[rows.start], test.qd0[rows.start], test.tau[rows], dt, substeps, bound)
        q_hat[rows], qd_hat[rows] = sim.q, sim.qd
        if not sim.ok:
            failure = {"sim_failed_at_s": round(sim.failed_at * dt, 6), "sim_failed_segment": k,
                       "sim_failure": sim.reason}
            break
    if failure["sim_failed_at_s"] is not None:
        zeros = [0.0] * n
        return {"bfr_q_sim": zeros, "bfr_qd_sim": list(zeros), **failure}
    return {"bfr_q_sim": bfr(test.q1, q_hat).tolist(), "bfr_qd_sim": bfr(test.qd1, qd_hat).tolist(), **failure}


def onestep_metrics(control_model: ControlModel, test: Dataset, substeps: int = DEFAULT_SUBSTEPS,
                    bound: float = DEFAULT_BOUND) -> dict[str, Any]:
    """``bfr_q_onestep``, ``bfr_qd_onestep``: one-sample predictions from every true start state."""
    n = test.n_joints
    q_hat, qd_hat = np.full((test.n_samples, n), np.nan), np.full((test.n_samples, n), np.nan)
    failed = 0
    for i in range(test.n_samples):
        sim = simulate(control_model, test.q0[i], test.qd0[i], test.tau[i:i + 1], test.dt, substeps, bound)
        if sim.ok:
            q_hat[i], qd_hat[i] = sim.q[0], sim.qd[0]
        else:
            failed += 1
    ok = ~np.isnan(q_hat[:, 0])
    if not ok.any():
        return {"bfr_q_onestep": [0.0] * n, "bfr_qd_onestep": [0.0] * n, "onestep_failed": failed}
    return {"bfr_q_onestep": bfr(test.q1[ok], q_hat[ok]).tolist(),
            "bfr_qd_onestep": bfr(test.qd1[ok], qd_hat[ok]).tolist(), "onestep_failed": failed}


def true_components(task: str, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True ``H`` (B, n, n), ``C qd`` (B, n), ``G`` (B, n) at a batch of states.

    two_joint: eq. (20). three_joint: MuJoCo's ``mj_fullM`` and ``qfrc_bias`` (with qd = 0 for G).
    """
    if task == "two_joint":
        C = analytic.two_joint_C(q, qd)
        return analytic.two_joint_H(q), np.einsum("bij,bj->bi", C, qd), analytic.two_joint_G(q)
    import tasks

    physics = tasks.load(task, "track").physics
    B, n = q.shape
    H, bias, G = np.empty((B, n, n)), np.empty((B, n)), np.empty((B, n))
    zero = np.zeros(n)
    for i in range(B):
        physics.set_state_qqd(q[i], qd[i])
        H[i], bias[i] = physics.mass_matrix(), physics.bias()
        physics.set_state_qqd(q[i], zero)
        G[i] = physics.bias()
    return H, bias - G, G


def component_metrics(model: DynamicsModel, test: Dataset, task: str) -> dict[str, float]:
    """Errors of ``H_hat``, ``C_hat qd``, ``G_hat`` against the true arm at the test states."""
    H, c, G = true_components(task, test.q, test.qd)
    with torch.no_grad():
        comp = model.components(torch.as_tensor(test.q, dtype=torch.float64),
                                torch.as_tensor(test.qd, dtype=torch.float64))
    out: dict[str, float] = {}
    for name, est, true in (("H", comp.H, H), ("Cqd", comp.c, c), ("G", comp.G, G)):
        est = est.detach().numpy().reshape(len(true), -1)
        true = true.reshape(len(true), -1)
        rmse = float(np.sqrt(np.mean(np.sum((est - true) ** 2, axis=1))))
        scale = float(np.sqrt(np.mean(np.sum(true**2, axis=1))))
        out[f"{name}_rmse"] = rmse
        out[f"{name}_rel_err"] = rmse / scale if scale > 0 else float("nan")
    return out


def tau_metrics(model: DynamicsModel, test: Dataset) -> dict[str, Any]:
    """``test_tau_mse`` (per joint) and ``tau_sq_err_mean``."""
    t = {k: torch.as_tensor(getattr(test, k), dtype=torch.float64) for k in ("q", "qd", "qdd")}
    tau_hat = _inverse_no_grad(model, t["q"], t["qd"], t["qdd"])
    err2 = (tau_hat - test.tau) ** 2
    return {"test_tau_mse": err2.mean(axis=0).tolist(), "test_tau_nmse": nmse(err2.mean(axis=0), test.tau).tolist(),
            "tau_sq_err_mean": float(err2.sum(axis=1).mean())}


def nmse(mse: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``mse / Var(tau)`` per joint (``np.var`` over samples, ddof 0); NaN where a joint's torque is constant."""
    var = np.var(np.asarray(tau, dtype=float), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(var > 0, np.asarray(mse, dtype=float) / var, np.nan)


def identification_metrics(model: DynamicsModel, test: Dataset, task: str, substeps: int = DEFAULT_SUBSTEPS,
                           simulate_bfr: bool = True) -> dict[str, Any]:
    """Every metric of this module for ``model`` on the test dataset ``test``."""
    out = tau_metrics(model, test)
    control = model.control_model()
    if simulate_bfr:
        out.update(simulation_metrics(control, test, substeps))
        out.update(onestep_metrics(control, test, substeps))
    out.update(component_metrics(model, test, task))
    return out


def _inverse_no_grad(model: DynamicsModel, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> np.ndarray:
    """Inverse dynamics as NumPy; keeps autograd on for models that differentiate inside (LNN)."""
    try:
        with torch.no_grad():
            return model.inverse_dynamics(q, qd, qdd).numpy()
    except RuntimeError:
        return model.inverse_dynamics(q, qd, qdd).detach().numpy()
