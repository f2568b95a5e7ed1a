"""Every registered method runs end to end on every arm: dataset, model, episode, result.json, MCAP."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tasks
from linn_bench import experiment
from linn_bench.methods import METHODS
from linn_bench.recording import read_episode

PER_JOINT = ("tracking_rmse", "tracking_rmse_final", "max_abs_error", "tau_rms", "chattering", "eps_max")
BFRS = ("bfr_q_onestep", "bfr_qd_onestep", "bfr_q_sim", "bfr_qd_sim")


@pytest.mark.slow
@pytest.mark.parametrize("task", tasks.domain_names())
@pytest.mark.parametrize("method", list(METHODS))
def test_every_method_runs_and_writes_its_files(task, method, session_results):
    overrides = {"episode.duration": 1.0}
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
        assert (value is None) == (method == "pd")
        if value is not None:
            assert len(value) == n and all(0.0 <= v <= 100.0 for v in value)
    assert on_disk["timing"]["control_step_us_median"] > 0
    episode = read_episode(out / "episode.mcap")
    steps = len(episode.channels["/joint_state"]["t"])
    assert steps == (100 if result["status"] == "ok" else steps)
    for topic in ("/joint_state", "/reference", "/command", "/sliding", "/model"):
        assert len(episode.channels[topic]["t"]) == steps
    # The recorded command is what the controller computed: tau = p_hat + K_v s (no robust term here).
    control = on_disk["config"]["control"]
    if not control["robust"]:
        expected = episode.channels["/model"]["p_hat"] + np.asarray(control["Kv"]) * episode.channels["/sliding"]["s"]
        np.testing.assert_allclose(episode.channels["/command"]["tau"], expected, rtol=1e-9, atol=1e-9)
    assert episode.metadata["config"] == on_disk["config"]
