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
  RMS of the truth. Truth: the arm's (:func:`true_components`): a closed form (:mod:`linn_bench.models.analytic`)
  or MuJoCo's mass matrix and bias forces (bias with qd = 0 is G).

BFR, paper 3.1: ``100 % · max(1 − ||x − x̂|| / ||x − mean(x)||, 0)``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import torch

import tasks
from linn_bench.core.dataset import Dataset
from linn_bench.core.failures import FAILURES_KEY, first_failure
from linn_bench.models.base import AdaptiveControlModel, ControlModel, DynamicsModel, SingularModelError, singular_rows

DEFAULT_SUBSTEPS = 10
SIM_STEP = 0.001  # s, the RK4 step of a tracking episode's open-loop simulations (10 substeps at 10 ms)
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
                    bound: float = DEFAULT_BOUND) -> dict[str, Any]:
    """``bfr_q_onestep``, ``bfr_qd_onestep``: one-sample predictions from every true start state.

    All samples are stepped at once (:func:`simulate_batch`); a sample whose step fails (singular H,
    non-finite, ``|x| > bound``) counts in ``onestep_failed`` and is left out of the BFR.
    """
    n = test.n_joints
    if not test.n_samples:
        return {"bfr_q_onestep": [0.0] * n, "bfr_qd_onestep": [0.0] * n, "onestep_failed": 0}
    q_hat, qd_hat, failed = simulate_batch(control_model, test.q0, test.qd0, np.asarray(test.tau)[:, None, :], test.dt,
                                           substeps, bound)
    ok = failed < 0
    if not ok.any():
        return {"bfr_q_onestep": [0.0] * n, "bfr_qd_onestep": [0.0] * n, "onestep_failed": int((~ok).sum())}
    return {"bfr_q_onestep": bfr(test.q1[ok], q_hat[ok, 0]).tolist(),
            "bfr_qd_onestep": bfr(test.qd1[ok], qd_hat[ok, 0]).tolist(), "onestep_failed": int((~ok).sum())}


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


# --- tracking-episode metrics ------------------------------------------------------------------------


def _period(log: Any) -> float:
    """A tracking log's control period (a stand-in without one: the default 10 ms)."""
    return float(getattr(log, "period", 0.01))


def simulate_final(control_model: ControlModel | None, q0: np.ndarray, qd0: np.ndarray, log: Any) -> Simulation | None:
    """The final (fine-tuned) model simulated open loop from ``(q0, qd0)`` under the episode's torques."""
    if control_model is None:
        return None
    return simulate(control_model, np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float), log.tau, _period(log),
                    sim_substeps(_period(log)))


def windowed_simulation(control_model: ControlModel, log: Any, window_s: float,
                        reasons: list[str] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The model simulated under the episode's torques, restarted from the plant's state every window.

    An open-loop simulation of an unstable plant (the three_joint arm balances its links above the
    shoulder) drifts away for any model, even the true one; re-initialising every ``window_s``
    seconds gives a multi-step prediction score that still separates good models from bad ones. All
    windows are integrated at once (:func:`simulate_batch`). The reason of each window that failed
    is appended to ``reasons`` when it is given (the failing window re-run alone says why).
    """
    dt = _period(log)
    T, n = log.tau.shape
    step = max(1, int(round(window_s / dt)))
    starts = np.arange(0, T, step)
    taus = np.zeros((len(starts), step, n))
    lengths = np.minimum(step, T - starts)
    for w, (a, length) in enumerate(zip(starts, lengths)):
        taus[w, :length] = log.tau[a:a + length]
    q, qd, failed = simulate_batch(control_model, log.q[starts], log.qd[starts], taus, dt, sim_substeps(dt))
    if reasons is not None:
        for w in np.flatnonzero((failed >= 0) & (failed < lengths)):
            a, length = starts[w], lengths[w]
            one = simulate(control_model, log.q[a], log.qd[a], log.tau[a:a + length], dt, sim_substeps(dt))
            reasons.append(one.reason or "windowed simulation failed")
    keep = np.arange(step)[None, :] < lengths[:, None]
    return q[keep].reshape(T, n), qd[keep].reshape(T, n)


def episode_metrics(log: Any, sim: Simulation | None, control_model: ControlModel | None,
                    window_s: float, windows: bool = True) -> dict[str, Any]:
    """The per-joint metrics of ``result.json`` for a tracking episode (:class:`linn_bench.sim.runner.TrackingLog`).

    ``windows=False`` leaves out the windowed simulation (``bfr_*_window``), for a caller that scores
    the windows itself (a run's headline BFRs, :func:`headline_bfr`).
    """
    has_model = control_model is not None
    e, tau = log.e, log.tau
    half = len(e) // 2
    valid = np.all(np.isfinite(log.q_next), axis=1)

    def per_joint(x: np.ndarray) -> list[float]:
        return [float(v) for v in x]

    out: dict[str, Any] = {
        "tracking_rmse": per_joint(np.sqrt(np.mean(e ** 2, axis=0))),
        "tracking_rmse_final": per_joint(np.sqrt(np.mean(e[half:] ** 2, axis=0))),
        "max_abs_error": per_joint(np.max(np.abs(e), axis=0)),
        "tau_rms": per_joint(np.sqrt(np.mean(tau ** 2, axis=0))),
        "chattering": per_joint(np.mean(np.abs(np.diff(tau, axis=0)), axis=0)) if len(tau) > 1 else [0.0] * e.shape[1],
        "eps_max": per_joint(np.max(np.abs(log.p - log.p_hat), axis=0)),
    }
    keys = ("bfr_q_onestep", "bfr_qd_onestep", "bfr_q_sim", "bfr_qd_sim", "bfr_q_window", "bfr_qd_window")
    if has_model:
        pairs = [(log.q_next, log.q_pred), (log.qd_next, log.qd_pred), (log.q_next, sim.q), (log.qd_next, sim.qd)]
        why = ["one-step prediction failed"] * 2 + [sim.reason or "simulation failed"] * 2
        if windows:
            window_reasons: list[str] = []
            q_win, qd_win = windowed_simulation(control_model, log, window_s, window_reasons)
            pairs += [(log.q_next, q_win), (log.qd_next, qd_win)]
            why += [window_reasons[0] if window_reasons else "windowed simulation failed"] * 2
        failures: dict[str, Any] = {}
        for key, (x, x_hat), reason in zip(keys, pairs, why):
            failure = first_failure(log.t[valid], x_hat[valid], reason)
            if failure is not None:  # a metric that could not be computed has no value, not a 0
                out[key] = None
                failures[key] = failure.as_json()
            else:
                out[key] = per_joint(bfr(x[valid], x_hat[valid])) if valid.any() else [0.0] * e.shape[1]
        out["sim_window_s"] = window_s
        out[FAILURES_KEY] = failures
    else:
        for key in keys:
            out[key] = None
    return out


# ---------------------------------------------------------------------------------------------
# The headline identification metrics (issue 9): the final (fine-tuned) model along a recorded
# closed-loop trajectory. The true model scores >= 99 % on every one of them on both arms.

#: RK4 step used by the headline metrics (s): the physics step, whatever the sample period.
HEADLINE_RK4_STEP = 0.001


def _rk4_substeps(dt: float) -> int:
    return max(1, int(round(dt / HEADLINE_RK4_STEP)))


def onestep_predictions(control_model: ControlModel, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                        dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sample predictions ``(q̂[k+1], q̂d[k+1])`` from every true state ``(q[k], qd[k])``, batched.

    Rows whose step failed (singular H, non-finite, blow-up) are NaN.
    """
    tau = np.asarray(tau, dtype=float)
    if not len(tau):
        return np.zeros_like(tau), np.zeros_like(tau)
    q_hat, qd_hat, _ = simulate_batch(control_model, q, qd, tau[:, None, :], dt, _rk4_substeps(dt))
    return q_hat[:, 0], qd_hat[:, 0]


def windowed_predictions(control_model: ControlModel, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float,
                         window_s: float, segment: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Open-loop simulation under the logged torques, restarted from the true state every ``window_s``.

    A window also restarts where ``segment`` changes (a new episode or a restart in a dataset). A
    window whose simulation fails leaves NaN from the failing sample to its end. All windows are
    integrated at once (:func:`simulate_batch`).
    """
    tau = np.asarray(tau, dtype=float)
    T, n = tau.shape
    step = max(1, int(round(window_s / dt)))
    starts = set(range(0, T, step))
    if segment is not None and T:
        starts |= set((np.flatnonzero(np.diff(np.asarray(segment)) != 0) + 1).tolist())
    edges = np.array(sorted(starts) + [T])
    a, lengths = edges[:-1], np.diff(edges)
    q_hat, qd_hat = np.full((T, n), np.nan), np.full((T, n), np.nan)
    if not len(a):
        return q_hat, qd_hat
    width = int(lengths.max())
    taus = np.zeros((len(a), width, n))
    for w, (start, length) in enumerate(zip(a, lengths)):
        taus[w, :length] = tau[start:start + length]
    qw, qdw, _ = simulate_batch(control_model, np.asarray(q, dtype=float)[a], np.asarray(qd, dtype=float)[a], taus, dt,
                                _rk4_substeps(dt))
    keep = np.arange(width)[None, :] < lengths[:, None]
    return qw[keep].reshape(T, n), qdw[keep].reshape(T, n)


def _scored_bfr(x: np.ndarray, x_hat: np.ndarray) -> tuple[list[float], float]:
    """BFR per joint over the rows where the truth is finite; a failed prediction scores as the mean.

    A failed (NaN) prediction is replaced by the truth's mean, the worst fit that still gives a
    finite score (it adds the sample's whole variance to the error). Returns the BFR and the
    fraction of failed rows.
    """
    valid = np.all(np.isfinite(x), axis=1)
    x, x_hat = x[valid], x_hat[valid].copy()
    if not len(x):
        return [0.0] * x.shape[1], 1.0
    failed = ~np.all(np.isfinite(x_hat), axis=1)
    x_hat[failed] = x.mean(axis=0)
    return bfr(x, x_hat).tolist(), float(failed.mean())


def headline_bfr(control_model: ControlModel, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, q_next: np.ndarray,
                 qd_next: np.ndarray, dt: float, window_s: float, segment: np.ndarray | None = None,
                 suffix: str = "") -> dict[str, Any]:
    """The headline BFRs of a (fine-tuned) model along a recorded trajectory.

    Args:
        control_model: the model as it is now (after an adaptive episode: its final weights).
        q, qd: the true state at the start of every sample (T, n).
        tau: the held torque of every sample (T, n).
        q_next, qd_next: the true state at its end (T, n); NaN rows are left out.
        dt: sample period (s); RK4 integrates at :data:`HEADLINE_RK4_STEP`.
        window_s: length of the restarted open-loop windows (s).
        segment: optional segment ids; windows also restart where it changes.
        suffix: appended to every key (e.g. ``"_heldout"``).

    Returns:
        ``bfr_q_onestep_final``, ``bfr_qd_onestep_final`` (one-sample predictions of the final model
        from every true state), ``bfr_q_window``, ``bfr_qd_window`` (``window_s`` open-loop windows),
        ``onestep_final_failed``, ``window_failed`` (fractions of samples whose prediction failed) and
        ``window_s``; all keys with ``suffix``.
    """
    q, qd, tau = (np.asarray(a, dtype=float) for a in (q, qd, tau))
    q_next, qd_next = np.asarray(q_next, dtype=float), np.asarray(qd_next, dtype=float)
    out: dict[str, Any] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        q1, qd1 = onestep_predictions(control_model, q, qd, tau, dt)
        qw, qdw = windowed_predictions(control_model, q, qd, tau, dt, window_s, segment)
    out["bfr_q_onestep_final"], _ = _scored_bfr(q_next, q1)
    out["bfr_qd_onestep_final"], out["onestep_final_failed"] = _scored_bfr(qd_next, qd1)
    out["bfr_q_window"], _ = _scored_bfr(q_next, qw)
    out["bfr_qd_window"], out["window_failed"] = _scored_bfr(qd_next, qdw)
    out["window_s"] = float(window_s)
    return {f"{k}{suffix}": v for k, v in out.items()}


def dataset_headline_bfr(control_model: ControlModel, data: Dataset, window_s: float,
                         suffix: str = "_heldout") -> dict[str, Any]:
    """:func:`headline_bfr` along a dataset's logged trajectories (e.g. a held-out closed-loop one)."""
    return headline_bfr(control_model, data.q0, data.qd0, data.tau, data.q1, data.qd1, data.dt, window_s,
                        data.segment, suffix)
