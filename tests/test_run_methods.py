"""Every registered method runs end to end on every arm: dataset, model, episode, result.json, MCAP."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tasks
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.experiment.spec import RunSpec
from linn_bench.methods.registry import METHODS
from linn_bench.sim.recording import read_episode

PER_JOINT = ("tracking_rmse", "tracking_rmse_final", "max_abs_error", "tau_rms", "chattering", "eps_max")
BFRS = ("bfr_q_onestep", "bfr_qd_onestep", "bfr_q_onestep_final", "bfr_qd_onestep_final", "bfr_q_window", "bfr_qd_window")


#: The paper's arms and one Menagerie arm (ur5e, 6 joints; panda and iiwa14 share its code path and
#: its preset planner, and are run by the ``arms`` sweep): the suite stays minutes.
PLUMBING_ARMS = ("two_joint", "three_joint", "ur5e")
#: A short version of a Menagerie arm's data preset (two training trajectories and the test one).
SHORT_TRACKING_DATA = {"data.periods": [2.0, 3.0], "data.test_periods": [2.5]}


@pytest.mark.slow
@pytest.mark.parametrize("task", PLUMBING_ARMS)
@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_runs_and_writes_its_files(task, method, session_results):
    overrides = {"episode.duration": 1.0}
    if METHODS[method].learned and tasks.get_arm(task).hyperparams_from is not None:
        overrides.update(SHORT_TRACKING_DATA)
    if METHODS[method].learned and METHODS[method].model_method not in ("linn", "linn-aug"):
        overrides.update({"train.epochs": 2})  # a short fit: this test is about the plumbing
    result = experiment.run(task, method, 0, overrides, results_dir=session_results, progress=False)
    n = tasks.DOMAINS[task].N_JOINTS
    out = session_results / result["run_dir"]
    on_disk = json.loads((out / "result.json").read_text())
    assert on_disk["status"] in ("ok", "diverged") and on_disk["method"] == method and on_disk["task"] == task
    for key in PER_JOINT:
        assert len(on_disk["metrics"][key]) == n
    for key in BFRS:
        value = on_disk["metrics"][key]
        failed = key in on_disk["metrics"].get("failures", {})  # could not be computed: null, not a 0
        assert (value is None) == (method == "pd" or failed)
        if failed:
            assert on_disk["metrics"]["failures"][key]["reason"]
        if value is not None:
            assert len(value) == n and all(0.0 <= v <= 100.0 for v in value)
    assert on_disk["timing"]["control_step_us_median"] > 0
    episode = read_episode(out / "episode.mcap")
    steps = len(episode.channels["/joint_state"]["t"])
    expected = int(round(1.0 / on_disk["config"]["control"]["period"]))
    assert steps == (expected if result["status"] == "ok" else steps)
    for topic in ("/joint_state", "/reference", "/command", "/sliding", "/model"):
        assert len(episode.channels[topic]["t"]) == steps
    # The recorded command is what the controller computed: tau = p_hat + K_v s - v, v = -eps_N sat(s).
    control = on_disk["config"]["control"]
    s = episode.channels["/sliding"]["s"]
    expected = episode.channels["/model"]["p_hat"] + np.asarray(control["Kv"]) * s
    if control["robust"]:
        expected = expected + np.asarray(control["eps_N"]) * _sat(s, control["gamma"])
    np.testing.assert_allclose(episode.channels["/command"]["tau"], expected, rtol=1e-9, atol=1e-9)
    if method == "oracle":
        assert max(on_disk["metrics"]["eps_max"]) <= 1e-9 * max(on_disk["metrics"]["tau_rms"])
    assert episode.metadata["config"] == on_disk["config"]


# --- properties of the methods, on short episodes ------------------------------------------------

SMALL = {"data.n_samples": 300, "data.n_train": 250}


def _sat(s: np.ndarray, gamma: float) -> np.ndarray:
    """The paper's switching function, written out here independently of the controller."""
    magnitude = 1.0 - np.exp(-np.abs(s) / gamma)  # 1 - exp(-s/γ) for s >= 0, odd in s
    return np.where(s >= 0, magnitude, -magnitude)


@pytest.mark.parametrize("task", tasks.domain_names())
def test_the_oracle_has_no_model_mismatch(task, tmp_path):
    result = experiment.run(task, "oracle", 0, {"episode.duration": 0.5}, results_dir=tmp_path, progress=False)
    assert result["status"] == "ok"
    scale = max(result["metrics"]["tau_rms"])
    assert scale > 1.0  # the arm is really pushed
    assert max(result["metrics"]["eps_max"]) <= 1e-9 * scale  # p_hat is the true p, to round-off
    episode = read_episode(tmp_path / result["run_dir"] / "episode.mcap")
    assert np.max(np.abs(episode.channels["/model"]["eps"])) <= 1e-9 * scale


@pytest.mark.parametrize("method,extra", [("pd", {}), ("linn", SMALL), ("oracle", {})])
def test_torque_is_p_hat_plus_kv_s_plus_the_robust_term(method, extra, tmp_path):
    """tau = p_hat + K_v s - v with v = -eps_N sat(s), the robust term on."""
    overrides = {**extra, "episode.duration": 0.5, "control.robust": True, "control.eps_N": [3.0, 1.5],
                 "control.gamma": 0.05}
    result = experiment.run("two_joint", method, 0, overrides, results_dir=tmp_path, progress=False)
    episode = read_episode(tmp_path / result["run_dir"] / "episode.mcap")
    s = episode.channels["/sliding"]["s"]
    p_hat = episode.channels["/model"]["p_hat"]
    robust = np.array([3.0, 1.5]) * _sat(s, 0.05)
    assert np.max(np.abs(robust)) > 0.1  # the robust term is really there
    expected = p_hat + np.array(result["config"]["control"]["Kv"]) * s + robust
    np.testing.assert_allclose(episode.channels["/command"]["tau"], expected, rtol=1e-9, atol=1e-9)
    if method == "pd":
        assert np.all(p_hat == 0.0)


def test_linn_offline_keeps_its_weights_and_linn_adapts_them(tmp_path):
    from linn_bench.sim.runner import run_tracking

    changed = {}
    for method in ("linn-offline", "linn"):
        cfg = config.resolve("two_joint", method, {**SMALL, "episode.duration": 0.5})
        controller, model, _ = experiment.build_controller(RunSpec.from_config("two_joint", method, 0, cfg), cfg, tmp_path, progress=False)
        before = {k: v.copy() for k, v in model.weights.items()}
        log = run_tracking("two_joint", cfg, controller, 0, predictor=model)
        assert log.status == "ok" and len(log.t) == 50
        changed[method] = max(float(np.max(np.abs(model.weights[k] - before[k]))) for k in before)
    assert changed["linn-offline"] == 0.0
    assert changed["linn"] > 0.0
