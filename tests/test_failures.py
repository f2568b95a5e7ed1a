"""A metric that could not be computed is shown as a failure, with one failure time everywhere."""

from __future__ import annotations

import re
from types import SimpleNamespace

import numpy as np
import pytest

from linn_bench.core.failures import Failure, describe, describe_many, first_failure, metric_failures, short_reason
from linn_bench.experiment.run import episode_metrics
from linn_bench.experiment.summary import format_summary
from linn_bench.metrics.simulation import simulate
from linn_bench.models.base import SingularModelError

DT = 0.01
Q_LIMIT = 0.5  # the fake model's H is singular beyond this q


class _SingularBeyond:
    """qdd = tau (unit mass), with a 'singular H' once q[0] passes Q_LIMIT: q = t²/2 under tau = 1."""

    def forward(self, q, qd, tau):
        if q[0] > Q_LIMIT:
            raise SingularModelError(f"learned H is singular at q = {np.round(q, 4).tolist()}")
        return np.asarray(tau, dtype=float)

    def forward_unchecked(self, q, qd, tau):  # the speed branch's simulate: H is checked after the run
        return np.asarray(tau, dtype=float), (np.zeros((2, 2)) if q[0] > Q_LIMIT else np.eye(2))

    def forward_batch(self, q, qd, tau, theta=None):
        H = np.where((np.asarray(q)[:, 0] > Q_LIMIT)[:, None, None], 0.0, np.eye(2)[None])
        return np.asarray(tau, dtype=float), H


def _log(steps: int = 200) -> SimpleNamespace:
    """A TrackingLog stand-in: the plant follows q = t²/2 exactly (qdd = tau = 1)."""
    t = np.arange(steps) * DT
    t1 = t + DT
    ones = np.ones((steps, 2))
    q_next, qd_next = 0.5 * t1[:, None] ** 2 * ones, t1[:, None] * ones
    return SimpleNamespace(period=DT, t=t, e=0.01 * ones, tau=ones, q=0.5 * t[:, None] ** 2 * ones, qd=t[:, None] * ones,
                           q_next=q_next, qd_next=qd_next, q_pred=q_next.copy(), qd_pred=qd_next.copy(),
                           p=ones, p_hat=ones)


def test_failure_time_is_the_start_of_the_failing_step() -> None:
    log = _log()
    model = _SingularBeyond()
    sim = simulate(model, np.zeros(2), np.zeros(2), log.tau, DT)
    assert not sim.ok and "singular" in sim.reason
    # analytically q = t²/2 passes 0.5 at t = 1 s: the step that starts at 1.00 s is the one that fails
    assert log.t[sim.failed_at] == pytest.approx(1.0, abs=DT + 1e-9)
    metrics = episode_metrics(log, sim, model, window_s=0.25)
    assert metrics["bfr_q_sim"] is None and metrics["bfr_qd_sim"] is None
    failure = metric_failures({"metrics": metrics})["bfr_qd_sim"]
    assert failure.at_s == pytest.approx(log.t[sim.failed_at])
    # the /simulation channel is stamped at the end of each step: its last finite sample is at the same time
    stamps = log.t + DT
    last_finite = stamps[np.all(np.isfinite(sim.qd), axis=1)][-1]
    assert last_finite == pytest.approx(failure.at_s)
    assert first_failure(stamps - DT, sim.qd, sim.reason).at_s == pytest.approx(failure.at_s)
    # the windows restart from the plant's state, so they stay below the limit until q passes it
    assert metrics["bfr_qd_window"] is None
    assert metrics["failures"]["bfr_qd_window"]["at_s"] == pytest.approx(1.0, abs=DT + 1e-9)
    assert metrics["bfr_qd_onestep"] == pytest.approx([100.0, 100.0], abs=1e-6)


def test_wording() -> None:
    f = Failure(3.58, "forward model failed: learned H is singular at q = [-2e145, 2.5e146]")
    assert describe(f) == "failed at 3.58 s (singular Ĥ)"
    assert short_reason("state left |x| <= 10000") == "state beyond 1e+04"
    assert short_reason("state is not finite") == "non-finite state"
    many = describe_many([f, Failure(0.13, "state left |x| <= 10000")], 3)
    assert many == "failed in 2/3 seeds at 0.13–3.58 s: singular Ĥ, state beyond 1e+04"
    assert describe_many([f], 1) == describe(f)


def test_legacy_result_files() -> None:
    legacy = {"metrics": {"bfr_q_sim": [0.0, 0.0], "bfr_qd_sim": [0.0, 0.0], "bfr_qd_window": [60.0, 0.0],
                          "sim_failed_at_s": 3.58, "sim_failure": "forward model failed: learned H is singular"}}
    failures = metric_failures(legacy)
    assert set(failures) == {"bfr_q_sim", "bfr_qd_sim"} and failures["bfr_qd_sim"].at_s == 3.58
    assert metric_failures({"metrics": {"bfr_qd_sim": [0.0, 0.0], "sim_failed_at_s": None}}) == {}


def _result(metrics: dict, method: str = "linn") -> dict:
    return {"task": "two_joint", "method": method, "seed": 0, "status": "ok", "diverged_at_s": None,
            "diverge_reason": None, "metrics": metrics,
            "timing": {"train_s": 1.0, "episode_wall_s": 2.0, "control_step_us_median": 50.0,
                       "control_step_us_p99": 80.0}}


def _row(summary: str, label: str) -> str:
    return next(line for line in summary.splitlines() if line.startswith(label + " "))


@pytest.mark.parametrize("legacy", [False, True])
def test_summary_never_shows_a_failed_metric_as_a_number(legacy: bool) -> None:
    failure = {"at_s": 3.58, "reason": "forward model failed: learned H is singular at q = [1e145, 2e146]"}
    metrics = {"tracking_rmse_final": [1e-3, 2e-3], "max_abs_error": [0.1, 0.1], "eps_max": [2.0, 3.0],
               "tau_rms": [30.0, 8.0], "chattering": [0.1, 0.1], "bfr_q_onestep": [99.9, 99.5],
               "bfr_qd_onestep": [84.3, 59.1], "bfr_q_window": [95.6, 85.6], "bfr_qd_window": [60.1, 0.0],
               "sim_window_s": 0.25}
    if legacy:  # as written before failures were recorded: zeros and the sim_failed_* keys
        metrics.update(bfr_q_sim=[0.0, 0.0], bfr_qd_sim=[0.0, 0.0], sim_failed_at_s=3.58, sim_failure=failure["reason"])
    else:
        metrics.update(bfr_q_sim=None, bfr_qd_sim=None, failures={"bfr_q_sim": failure, "bfr_qd_sim": failure})
    summary = format_summary(_result(metrics))
    for label in ("bfr_q_sim (%)", "bfr_qd_sim (%)"):
        value = _row(summary, label)[len(label):].strip()
        assert value == "failed at 3.58 s (singular Ĥ)"
    assert _row(summary, "bfr_qd_window (%, 0.25 s)").endswith("60.10 / 0.00")  # a genuine zero stays a zero


def test_summary_of_a_method_without_model() -> None:
    metrics = {"tracking_rmse_final": [1e-3, 2e-3], "max_abs_error": [0.1, 0.1], "eps_max": [2.0, 3.0],
               "tau_rms": [30.0, 8.0], "chattering": [0.1, 0.1], "bfr_qd_sim": None, "bfr_qd_onestep": None}
    summary = format_summary(_result(metrics, method="pd"))
    assert _row(summary, "bfr_qd_sim (%)").endswith("— (no model to score)")
    assert not re.search(r"bfr.*\d", "\n".join(line for line in summary.splitlines() if line.startswith("bfr")))
