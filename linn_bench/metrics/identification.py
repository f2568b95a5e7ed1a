"""Identification metrics of a learned model on a test dataset (issue 3, item 6).

Names (every per-joint value is a list, joint order):

* ``test_tau_mse`` — eq. (9) per joint, ``mean_i (tau_hat_ij - tau_ij)^2``;
* ``tau_sq_err_mean`` — ``mean_i sum_j (tau_hat_ij - tau_ij)^2``;
* ``test_tau_nmse`` — ``test_tau_mse`` over the test torques' variance per joint (``np.var``): 1 for
  the constant predictor ``mean(tau_test)``, 0 for the exact model (:func:`linn_bench.metrics.scores.nmse`);
* ``bfr_q_sim``, ``bfr_qd_sim`` — BFR per joint of the learned forward model simulated from each test
  segment's first state ``(q0, qd0)`` under the logged zero-order-hold torques (RK4, ``substeps``
  per 0.01 s sample), against the logged end states ``q1``, ``qd1`` of all segments together;
  when a simulation fails (singular H, non-finite or ``|x| > bound``) every BFR of the run is 0 and
  ``sim_failed_at_s`` says when (seconds into the failing segment), else it is None;
* ``bfr_q_onestep``, ``bfr_qd_onestep`` — BFR of one-sample predictions from every true logged start
  state; ``onestep_failed`` counts the samples whose step failed, and the BFR is over the others
  (0 when all fail); ``onestep_blowup`` is the share of the samples whose prediction failed or blew
  up (an implied acceleration beyond :data:`linn_bench.metrics.episode.BLOWUP_QDD`), and
  ``bfr_q_onestep_robust``, ``bfr_qd_onestep_robust`` the BFRs over the others (None when none is left);
* ``H_not_pd_share``, ``H_min_eig``, ``H_cond_median`` — the share of the test states at which the
  model's ``Ĥ`` is not positive definite, the smallest eigenvalue of its symmetric part there, and
  the median condition number of ``Ĥ`` (:func:`linn_bench.metrics.episode.mass_matrix_metrics`);
* ``H_rmse``, ``Cqd_rmse``, ``G_rmse`` and ``H_rel_err``, ``Cqd_rel_err``, ``G_rel_err`` — component
  errors against the true arm at the test states: RMS of the (Frobenius) error, and that RMS over the
  RMS of the truth. Truth: the arm's (:func:`true_components`): a closed form (:mod:`linn_bench.models.analytic`)
  or MuJoCo's mass matrix and bias forces (bias with qd = 0 is G).

BFR and nMSE are defined in :mod:`linn_bench.metrics.scores`, the RK4 simulation in
:mod:`linn_bench.metrics.simulation`; the metrics along a recorded episode are in
:mod:`linn_bench.metrics.episode`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

import tasks
from linn_bench.core.dataset import Dataset
from linn_bench.metrics.episode import blowup_share, blown_up, mass_matrix_metrics, robust_bfr
from linn_bench.metrics.scores import bfr, nmse
from linn_bench.metrics.simulation import DEFAULT_BOUND, DEFAULT_SUBSTEPS, simulate, simulate_batch
from linn_bench.models.base import ControlModel, DynamicsModel


def simulation_metrics(control_model: ControlModel, test: Dataset, substeps: int = DEFAULT_SUBSTEPS,
                       bound: float = DEFAULT_BOUND) -> dict[str, Any]:
    """``bfr_q_sim``, ``bfr_qd_sim``, ``sim_failed_at_s`` (and the failing segment) on ``test``.

    Every segment is simulated from its own first state, so a test part of several segments is
    integrated all at once (:func:`simulate_batch`, one batched evaluation per RK4 stage instead of
    one per segment). The segments that failed there are simulated again alone (:func:`simulate`), in
    order, and the first that fails alone is the failure reported, as when every segment is
    simulated alone in turn (which is what a single segment gets).
    """
    n, dt = test.n_joints, test.dt
    segments = test.segments()
    failure: dict[str, Any] = {"sim_failed_at_s": None, "sim_failed_segment": None, "sim_failure": None}
    if len(segments) > 1:
        q_hat, qd_hat, alone = _simulate_segments(control_model, test, segments, substeps, bound)
    else:
        q_hat, qd_hat = np.full((test.n_samples, n), np.nan), np.full((test.n_samples, n), np.nan)
        alone = list(range(len(segments)))
    for k in alone:
        rows = segments[k]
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


def _simulate_segments(control_model: ControlModel, test: Dataset, segments: list[slice], substeps: int,
                       bound: float) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """Every segment of ``test`` simulated from its first state, batched: ``q_hat``, ``qd_hat`` (N, n)
    and the indices of the segments that failed, in order.

    The batch shrinks as segments end or fail: the time axis is cut at every segment length, and each
    piece continues the segments still running from the states the previous piece ended in (RK4
    carries nothing else from one sample to the next, so the pieces give the very same trajectory).
    """
    n = test.n_joints
    starts = np.array([rows.start for rows in segments])
    lengths = np.array([rows.stop - rows.start for rows in segments])
    q_hat, qd_hat = np.full((test.n_samples, n), np.nan), np.full((test.n_samples, n), np.nan)
    q, qd = np.array(test.q0[starts], dtype=float), np.array(test.qd0[starts], dtype=float)
    running = np.ones(len(segments), bool)
    tau = np.asarray(test.tau, dtype=float)
    begin = 0
    for end in np.unique(lengths):
        active = np.flatnonzero(running & (lengths >= end))
        if not len(active):
            break
        rows = starts[active, None] + np.arange(begin, end)[None, :]  # (B, end - begin)
        qs, qds, failed = simulate_batch(control_model, q[active], qd[active], tau[rows], test.dt, substeps, bound)
        q_hat[rows], qd_hat[rows] = qs, qds
        q[active], qd[active] = qs[:, -1], qds[:, -1]
        running[active[failed >= 0]] = False
        begin = end
    return q_hat, qd_hat, np.flatnonzero(~running).tolist()


def onestep_metrics(control_model: ControlModel, test: Dataset, substeps: int = DEFAULT_SUBSTEPS,
                    bound: float = DEFAULT_BOUND, robust: bool = False) -> dict[str, Any]:
    """``bfr_q_onestep``, ``bfr_qd_onestep``: one-sample predictions from every true start state.

    All samples are stepped at once (:func:`simulate_batch`); a sample whose step fails (singular H,
    non-finite, ``|x| > bound``) counts in ``onestep_failed`` and is left out of the BFR. With
    ``robust``, also ``onestep_blowup`` (the share of samples that failed or blew up,
    :func:`linn_bench.metrics.episode.blown_up`) and the BFRs over the others,
    ``bfr_q_onestep_robust``, ``bfr_qd_onestep_robust``.
    """
    n = test.n_joints
    if not test.n_samples:
        out = {"bfr_q_onestep": [0.0] * n, "bfr_qd_onestep": [0.0] * n, "onestep_failed": 0}
        extra = {"onestep_blowup": 0.0, "bfr_q_onestep_robust": None, "bfr_qd_onestep_robust": None}
        return {**out, **extra} if robust else out
    q_hat, qd_hat, failed = simulate_batch(control_model, test.q0, test.qd0, np.asarray(test.tau)[:, None, :], test.dt,
                                           substeps, bound)
    ok = failed < 0
    if not ok.any():
        out = {"bfr_q_onestep": [0.0] * n, "bfr_qd_onestep": [0.0] * n, "onestep_failed": int((~ok).sum())}
    else:
        out = {"bfr_q_onestep": bfr(test.q1[ok], q_hat[ok, 0]).tolist(),
               "bfr_qd_onestep": bfr(test.qd1[ok], qd_hat[ok, 0]).tolist(), "onestep_failed": int((~ok).sum())}
    if robust:
        blown = blown_up(qd_hat[:, 0], test.qd0, test.dt) | ~ok
        out.update({"onestep_blowup": blowup_share(test.qd1, blown),
                    "bfr_q_onestep_robust": robust_bfr(test.q1, q_hat[:, 0], blown),
                    "bfr_qd_onestep_robust": robust_bfr(test.qd1, qd_hat[:, 0], blown)})
    return out


def true_components(task: str, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True ``H`` (B, n, n), ``C qd`` (B, n), ``G`` (B, n) at a batch of states.

    What "true" is belongs to the arm (``tasks.arm.Arm.metric_truth``): its closed form
    (:mod:`linn_bench.models.analytic`; two_joint, eq. (20)) or MuJoCo's ``mj_fullM`` and ``qfrc_bias``
    (with qd = 0 for G).
    """
    arm = tasks.get_arm(task)
    if arm.metric_truth == "closed_form":
        dyn = arm.closed_form
        return dyn.H(q), np.einsum("bij,bj->bi", dyn.C(q, qd), qd), dyn.G(q)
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


def identification_metrics(model: DynamicsModel, test: Dataset, task: str, substeps: int = DEFAULT_SUBSTEPS,
                           simulate_bfr: bool = True) -> dict[str, Any]:
    """Every metric of this module for ``model`` on the test dataset ``test``."""
    out = tau_metrics(model, test)
    control = model.control_model()
    if simulate_bfr:
        out.update(simulation_metrics(control, test, substeps))
        out.update(onestep_metrics(control, test, substeps, robust=True))
    out.update(component_metrics(model, test, task))
    out.update(mass_matrix_metrics(control, test.q, test.qd))
    return out


def _inverse_no_grad(model: DynamicsModel, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> np.ndarray:
    """Inverse dynamics as NumPy; keeps autograd on for models that differentiate inside (LNN)."""
    try:
        with torch.no_grad():
            return model.inverse_dynamics(q, qd, qdd).numpy()
    except RuntimeError:
        return model.inverse_dynamics(q, qd, qdd).detach().numpy()
