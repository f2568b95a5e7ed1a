"""Metrics of a model along a recorded closed-loop episode, and the headline BFRs of the final model.

* :func:`episode_metrics` — the per-joint tracking and prediction metrics of a tracking episode's
  ``result.json`` (tracking RMSE, ε, torque use, and the BFRs of the one-step predictions logged in
  the loop, of the final model's open-loop simulation and of its windowed simulation);
* :func:`headline_bfr`, :func:`dataset_headline_bfr` — the headline identification metrics (issue 9):
  the final (fine-tuned) model's one-step and windowed predictions along a recorded trajectory. The
  true model scores >= 99 % on every one of them on both arms.

What happened to the model (issue 23): beside a BFR, the share of its predictions that *blew up*
(:func:`blown_up`: not finite, or beyond a physical bound — a one-step prediction implying a joint
acceleration above :data:`BLOWUP_QDD`, a windowed one a joint speed above :data:`BLOWUP_QD`) and the
*robust* BFR over the predictions that did not, so that a model that fails at a few states reads
apart from one that predicts nothing; and the share of the recorded states at which the model's
``Ĥ`` is not positive definite, with its smallest eigenvalue and its median condition number
(:func:`mass_matrix_metrics`).

Every simulation here integrates with RK4 at :data:`linn_bench.metrics.simulation.SIM_STEP`.

The torque of every metric is the one the arm got (``log.tau_applied``: the command after the
actuators' limits), not the controller's command: torque use and chattering are about what the
motors delivered, and a state transition is paired with the torque that produced it. Where nothing
saturated the two are the same numbers, so the metrics of such a run are those of the command.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from linn_bench.core.dataset import Dataset
from linn_bench.core.failures import FAILURES_KEY, first_failure
from linn_bench.metrics.scores import bfr
from linn_bench.metrics.simulation import Simulation, sim_substeps, simulate, simulate_batch
from linn_bench.models.base import ControlModel


#: A one-step prediction blew up when it implies a joint acceleration beyond this (rad/s²): 3.5 times
#: the largest any dataset of the suite reaches (285 rad/s², two_joint's PRBS; the Menagerie arms'
#: data stay under 100), 50-70 times the Panda's rated joint accelerations.
BLOWUP_QDD = 1e3
#: A windowed (multi-step) prediction blew up when a joint speed passes this (rad/s): 10 times the
#: speed bound of a run's start on the Menagerie arms, 30-70 times their rated speeds.
BLOWUP_QD = 1e2


def blown_up(qd_hat: np.ndarray, qd_start: np.ndarray | None = None, dt: float | None = None) -> np.ndarray:
    """Rows (T,) of predictions that blew up: not finite, or beyond the physical bound.

    With ``qd_start`` (the true velocity each one-step prediction starts from) and ``dt`` the bound
    is on the implied acceleration ``|q̂d − q̇_start| / dt > BLOWUP_QDD``; without, on the speed
    ``|q̂d| > BLOWUP_QD``.
    """
    qd_hat = np.asarray(qd_hat, dtype=float)
    with np.errstate(invalid="ignore"):
        if qd_start is None:
            beyond = np.abs(qd_hat) > BLOWUP_QD
        else:
            beyond = np.abs(qd_hat - np.asarray(qd_start, dtype=float)) > BLOWUP_QDD * float(dt)
    return ~np.isfinite(qd_hat).all(axis=1) | beyond.any(axis=1)


def robust_bfr(x: np.ndarray, x_hat: np.ndarray, blown: np.ndarray) -> list[float] | None:
    """BFR per joint over the rows whose truth is finite and whose prediction did not blow up;
    None when no row is left."""
    keep = np.all(np.isfinite(x), axis=1) & ~np.asarray(blown, dtype=bool)
    if not keep.any():
        return None
    return bfr(x[keep], x_hat[keep]).tolist()


def blowup_share(x: np.ndarray, blown: np.ndarray) -> float:
    """The share of the rows with a finite truth whose prediction blew up (0 when there are none)."""
    valid = np.all(np.isfinite(x), axis=1)
    return float(np.asarray(blown, dtype=bool)[valid].mean()) if valid.any() else 0.0


def mass_matrices(control_model: ControlModel, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``Ĥ`` of a control model at a batch of states (B, n, n): its batched forward's, where it gives
    one, else its :meth:`~linn_bench.models.base.ControlModel.mass_matrix` state by state."""
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    H = None
    if len(q):
        with np.errstate(all="ignore"):
            try:
                H = control_model.forward_batch(q, qd, np.zeros_like(q))[1]
            except (TypeError, ValueError, np.linalg.LinAlgError):
                H = None
    if H is None:
        H = np.stack([control_model.mass_matrix(q[i], qd[i]) for i in range(len(q))]) if len(q) else \
            np.zeros((0, q.shape[1], q.shape[1]))
    return np.asarray(H, dtype=float)


def mass_matrix_metrics(control_model: ControlModel, q: np.ndarray, qd: np.ndarray) -> dict[str, Any]:
    """How physical ``Ĥ`` is at the states ``(q, qd)``.

    ``H_not_pd_share``: the share of the states at which ``Ĥ`` is not positive definite (its symmetric
    part — ``xᵀ Ĥ x`` is the symmetric part's form — has an eigenvalue ≤ 0, or ``Ĥ`` is not finite);
    ``H_min_eig``: the smallest eigenvalue of that symmetric part over the states; ``H_cond_median``:
    the median 2-norm condition number of ``Ĥ`` itself (what the forward model inverts: an
    indefinite ``Ĥ`` whose eigenvalues pass near 0 predicts nothing, one that stays far from singular
    can still predict). None where there is no finite ``Ĥ``.
    """
    H = mass_matrices(control_model, q, qd)
    if not len(H):
        return {"H_not_pd_share": 0.0, "H_min_eig": None, "H_cond_median": None}
    finite = np.isfinite(H).all(axis=(1, 2))
    lowest = np.full(len(H), -np.inf)
    cond = None
    if finite.any():
        sym = 0.5 * (H[finite] + H[finite].transpose(0, 2, 1))
        lowest[finite] = np.linalg.eigvalsh(sym)[:, 0]
        sv = np.linalg.svd(H[finite], compute_uv=False)
        with np.errstate(divide="ignore"):
            cond = float(np.median(np.where(sv[:, -1] > 0, sv[:, 0] / sv[:, -1], np.inf)))
    return {"H_not_pd_share": float(np.mean(lowest <= 0.0)),
            "H_min_eig": float(lowest[finite].min()) if finite.any() else None, "H_cond_median": cond}


def _period(log: Any) -> float:
    """A tracking log's control period (a stand-in without one: the default 10 ms)."""
    return float(getattr(log, "period", 0.01))


def applied_torque(log: Any) -> np.ndarray:
    """The torque the arm got at every step of ``log`` (a log without ``tau_applied``: its ``tau``)."""
    applied = getattr(log, "tau_applied", None)
    return log.tau if applied is None else applied


def _ran(tau: np.ndarray) -> np.ndarray:
    """The rows of steps that ran (not all-NaN: a step that never ran has no applied torque)."""
    return ~np.isnan(tau).all(axis=1)


def simulation_torque(log: Any) -> np.ndarray:
    """The applied torque, for simulations along the episode: the row of a step that never ran (NaN
    applied torque: the episode ended at a command that could not be applied) takes the command
    instead. That row has no true next state, so its prediction is never scored; the command keeps the
    simulation of the rows before it, and whether it reports a failure, as it was.
    """
    applied = applied_torque(log)
    if applied is log.tau or not len(applied) or _ran(applied[-1:])[0]:
        return applied
    out = applied.copy()
    out[-1] = log.tau[-1]
    return out


def saturated_fraction(log: Any) -> list[float]:
    """Per joint, the share of the steps that ran whose torque a limit changed (0 where nothing saturated)."""
    applied, saturated = applied_torque(log), getattr(log, "saturated", None)
    ran = _ran(applied) if len(applied) else np.zeros(0, bool)
    if saturated is None or not ran.any():
        return [0.0] * applied.shape[1]
    return [float(v) for v in np.asarray(saturated, dtype=bool)[ran].mean(axis=0)]


def simulate_final(control_model: ControlModel | None, q0: np.ndarray, qd0: np.ndarray, log: Any) -> Simulation | None:
    """The final (fine-tuned) model simulated open loop from ``(q0, qd0)`` under the episode's torques."""
    if control_model is None:
        return None
    return simulate(control_model, np.asarray(q0, dtype=float), np.asarray(qd0, dtype=float), simulation_torque(log),
                    _period(log), sim_substeps(_period(log)))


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
    tau = simulation_torque(log)
    T, n = tau.shape
    step = max(1, int(round(window_s / dt)))
    starts = np.arange(0, T, step)
    taus = np.zeros((len(starts), step, n))
    lengths = np.minimum(step, T - starts)
    for w, (a, length) in enumerate(zip(starts, lengths)):
        taus[w, :length] = tau[a:a + length]
    q, qd, failed = simulate_batch(control_model, log.q[starts], log.qd[starts], taus, dt, sim_substeps(dt))
    if reasons is not None:
        for w in np.flatnonzero((failed >= 0) & (failed < lengths)):
            a, length = starts[w], lengths[w]
            one = simulate(control_model, log.q[a], log.qd[a], tau[a:a + length], dt, sim_substeps(dt))
            reasons.append(one.reason or "windowed simulation failed")
    keep = np.arange(step)[None, :] < lengths[:, None]
    return q[keep].reshape(T, n), qd[keep].reshape(T, n)


def episode_metrics(log: Any, sim: Simulation | None, control_model: ControlModel | None,
                    window_s: float, windows: bool = True) -> dict[str, Any]:
    """The per-joint metrics of ``result.json`` for a tracking episode (:class:`linn_bench.sim.runner.TrackingLog`).

    ``windows=False`` leaves out the windowed simulation (``bfr_*_window``), for a caller that scores
    the windows itself (a run's headline BFRs, :func:`headline_bfr`).

    ``tau_rms`` and ``chattering`` are of the applied torque over the steps that ran (a step that
    never ran, at a refused command, has none); ``saturated_fraction`` is :func:`saturated_fraction`.
    """
    has_model = control_model is not None
    e, tau = log.e, applied_torque(log)
    if len(tau) and not _ran(tau[-1:])[0]:
        tau = tau[_ran(tau)]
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
        "saturated_fraction": saturated_fraction(log),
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
        blown = blown_up(log.qd_pred[valid], log.qd[valid], _period(log))
        out["onestep_blowup"] = blowup_share(log.qd_next[valid], blown)
        out["bfr_q_onestep_robust"] = robust_bfr(log.q_next[valid], log.q_pred[valid], blown)
        out["bfr_qd_onestep_robust"] = robust_bfr(log.qd_next[valid], log.qd_pred[valid], blown)
        out["sim_window_s"] = window_s
        out[FAILURES_KEY] = failures
    else:
        for key in keys:
            out[key] = None
    return out


# ---------------------------------------------------------------------------------------------
# The headline identification metrics: the final (fine-tuned) model along a recorded trajectory.


def onestep_predictions(control_model: ControlModel, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                        dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sample predictions ``(q̂[k+1], q̂d[k+1])`` from every true state ``(q[k], qd[k])``, batched.

    Rows whose step failed (singular H, non-finite, blow-up) are NaN.
    """
    tau = np.asarray(tau, dtype=float)
    if not len(tau):
        return np.zeros_like(tau), np.zeros_like(tau)
    q_hat, qd_hat, _ = simulate_batch(control_model, q, qd, tau[:, None, :], dt, sim_substeps(dt))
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
                                sim_substeps(dt))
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
        dt: sample period (s); RK4 integrates at :data:`linn_bench.metrics.simulation.SIM_STEP`.
        window_s: length of the restarted open-loop windows (s).
        segment: optional segment ids; windows also restart where it changes.
        suffix: appended to every key (e.g. ``"_heldout"``).

    Returns:
        ``bfr_q_onestep_final``, ``bfr_qd_onestep_final`` (one-sample predictions of the final model
        from every true state), ``bfr_q_window``, ``bfr_qd_window`` (``window_s`` open-loop windows),
        ``onestep_final_failed``, ``window_failed`` (fractions of samples whose prediction failed) and
        ``window_s``; beside each pair of BFRs the share of its predictions that blew up
        (``onestep_final_blowup``, ``window_blowup``, :func:`blown_up`) and the BFRs over the rest
        (``bfr_*_onestep_final_robust``, ``bfr_*_window_robust``); ``H_final_not_pd_share`` and
        ``H_final_min_eig``, ``H_final_cond_median`` of the model at the states ``(q, qd)``
        (:func:`mass_matrix_metrics`);
        all keys with ``suffix``.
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
    blown = blown_up(qd1, qd, dt)
    out["onestep_final_blowup"] = blowup_share(qd_next, blown)
    out["bfr_q_onestep_final_robust"] = robust_bfr(q_next, q1, blown)
    out["bfr_qd_onestep_final_robust"] = robust_bfr(qd_next, qd1, blown)
    blown = blown_up(qdw)
    out["window_blowup"] = blowup_share(qd_next, blown)
    out["bfr_q_window_robust"] = robust_bfr(q_next, qw, blown)
    out["bfr_qd_window_robust"] = robust_bfr(qd_next, qdw, blown)
    for key, value in mass_matrix_metrics(control_model, q, qd).items():
        out[key.replace("H_", "H_final_", 1)] = value
    return {f"{k}{suffix}": v for k, v in out.items()}


def dataset_headline_bfr(control_model: ControlModel, data: Dataset, window_s: float,
                         suffix: str = "_heldout") -> dict[str, Any]:
    """:func:`headline_bfr` along a dataset's logged trajectories (e.g. a held-out closed-loop one)."""
    return headline_bfr(control_model, data.q0, data.qd0, data.tau, data.q1, data.qd1, data.dt, window_s,
                        data.segment, suffix)
