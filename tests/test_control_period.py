"""``control.period``: the controller, its update law and the runner at any multiple of the 1 ms physics step."""

from __future__ import annotations

import numpy as np
import pytest

from linn_bench.cli import main
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.experiment.spec import RunSpec
from linn_bench.models import analytic
from linn_bench.sim.runner import run_tracking

PERIODS = (0.001, 0.01)


def test_default_periods_follow_the_reproduction():
    """10 ms (the paper's sampling time) for E1; 1 ms where the evidence needs it (issue 9): E2 and three_joint."""
    assert config.resolve("two_joint", "linn")["control"]["period"] == 0.01
    assert config.resolve("two_joint", "linn-mlp")["control"]["period"] == 0.001
    for method in ("linn", "linn-offline", "oracle"):
        assert config.resolve("three_joint", method)["control"]["period"] == 0.001


@pytest.mark.parametrize("bad", [0.0015, 0.0, -0.01, 1e-4, "fast", float("inf"), True])
def test_a_bad_period_is_a_one_line_usage_error(bad):
    with pytest.raises(UsageError) as err:
        config.resolve("two_joint", "pd", {"control.period": bad})
    message = str(err.value)
    assert "control.period" in message and "\n" not in message


def test_a_bad_period_on_the_command_line_exits_2_with_one_line(tmp_path, capsys):
    code = main(["run", "two_joint", "--method", "pd", "--duration", "1", "--results-dir", str(tmp_path), "--quiet",
                 "--set", "control.period=0.0025"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert "control.period" in err and "0.0025" in err and len(err.splitlines()) == 1


def _episode(method: str, period: float, duration: float):
    cfg = config.resolve("two_joint", method, {"control.period": period, "episode.duration": duration,
                                               "episode.record": False})
    controller, control_model, _ = experiment.build_controller(RunSpec.from_config("two_joint", method, 0, cfg), cfg, results_dir=None,
                                                               progress=False)
    assert controller.dt == period
    return cfg, run_tracking("two_joint", cfg, controller, seed=0)


@pytest.mark.parametrize("period", PERIODS)
@pytest.mark.parametrize("method", ["pd", "oracle"])
def test_an_episode_runs_one_control_step_per_period(method, period):
    duration = 1.0
    cfg, log = _episode(method, period, duration)
    assert log.status == "ok" and log.period == period
    assert len(log.t) == round(duration / period)
    np.testing.assert_allclose(np.diff(log.t), period, rtol=1e-9)
    # The torque is held for one period: the reference the controller saw at step k is the one at k * period.
    q_ref = 0.1 * np.sin(log.t)
    np.testing.assert_allclose(log.q_ref[:, 0], q_ref, atol=1e-12)


@pytest.mark.parametrize("period", PERIODS)
def test_the_oracle_is_eq_20_and_its_lyapunov_function_falls_at_the_analytic_rate(period):
    cfg, log = _episode("oracle", period, 2.0)
    assert log.status == "ok"
    # p̂ of the oracle is the closed-form plant of eq. (20), Christoffel C and Coulomb friction included.
    lam = np.asarray(cfg["control"]["Lambda"])
    s1 = log.qdd_ref + lam * (log.qd_ref - log.qd)
    s2 = log.qd_ref + lam * (log.q_ref - log.q)
    p = (np.einsum("tij,tj->ti", analytic.H("two_joint", log.q), s1)
         + np.einsum("tij,tj->ti", analytic.C("two_joint", log.q, log.qd), s2)
         + analytic.G("two_joint", log.q) + analytic.friction("two_joint", log.qd))
    np.testing.assert_allclose(log.p_hat, p, rtol=1e-8, atol=1e-9)
    # With p̂ = p, L = 1/2 s^T H s obeys dL/dt = -s^T K_v s; over one period the fall matches the
    # trapezoid of that rate up to the zero-order hold's O(period) error.
    Kv = np.asarray(cfg["control"]["Kv"])
    L = log.lyapunov
    rate = np.einsum("ti,i,ti->t", log.s, Kv, log.s)
    fall = -np.diff(L)
    expected = 0.5 * period * (rate[:-1] + rate[1:])
    early = L[:-1] > 1e-4 * L[0]
    rel = np.abs(fall[early] - expected[early]) / expected[early]
    assert np.median(rel) < 10 * period  # measured: 0.3 % at 1 ms, 2.9 % at 10 ms
    assert L[-1] < 1e-5 * L[0]
    assert np.max(np.abs(log.e[-int(0.5 / period):])) < 1e-3
