"""Normalised errors: nmse = MSE / Var(tau_test) per joint, for every method; the leaderboard's columns."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from linn_bench.metrics import identification as metrics
from linn_bench.metrics import scores
from linn_bench.models import analytic
from linn_bench.models.base import Components, DynamicsModel
from linn_bench.reports.leaderboard import write_leaderboard
from tasks import closed_form


class _Exact(DynamicsModel):
    """eq. (20) with its friction, as a DynamicsModel."""

    method, n_joints = "exact", 2

    def components(self, q, qd):
        qn, qdn = q.numpy(), qd.numpy()
        c = np.einsum("bij,bj->bi", closed_form.two_joint_C(qn, qdn), qdn)
        return Components(*(torch.as_tensor(x) for x in (closed_form.two_joint_H(qn), c, closed_form.two_joint_G(qn),
                                                            analytic.friction("two_joint", qdn))))

    def config(self):
        return {}

    def control_model(self):
        return analytic.AnalyticControlModel("two_joint")


class _Constant(_Exact):
    """Predicts the same torque everywhere."""

    def __init__(self, tau):
        super().__init__()
        self.tau = torch.as_tensor(tau)

    def inverse_dynamics(self, q, qd, qdd):
        return self.tau.expand(q.shape[0], -1)


@pytest.fixture(scope="module")
def test_part():
    return analytic.random_dataset("two_joint", 400, 3).part("test")


def test_nmse_of_a_constant_predictor_is_one_and_of_the_exact_model_zero(test_part):
    const = metrics.tau_metrics(_Constant(test_part.tau.mean(axis=0)), test_part)
    np.testing.assert_allclose(const["test_tau_nmse"], [1.0, 1.0], rtol=1e-12)
    exact = metrics.tau_metrics(_Exact(), test_part)
    assert max(exact["test_tau_nmse"]) < 1e-20
    off = metrics.tau_metrics(_Constant(test_part.tau.mean(axis=0) + [3.0, 0.0]), test_part)
    var = test_part.tau.var(axis=0)
    np.testing.assert_allclose(off["test_tau_nmse"], [1.0 + 9.0 / var[0], 1.0], rtol=1e-10)
    np.testing.assert_allclose(np.asarray(off["test_tau_nmse"]) * var, off["test_tau_mse"], rtol=1e-12)


def test_nmse_of_a_constant_joint_is_nan():
    out = scores.nmse(np.array([1.0, 2.0]), np.array([[1.0, 0.0], [1.0, 2.0]]))
    assert np.isnan(out[0]) and out[1] == pytest.approx(2.0)


def _result(task, method, seed, rmse, nmse=None):
    from linn_bench.reports.board import default_hash

    return {"task": task, "method": method, "seed": seed, "status": "ok", "config": {},
            "config_hash": default_hash(task, method),
            "metrics": {"tracking_rmse_final": rmse}, "timing": {"train_s": 1.0},
            "identification": None if nmse is None else {"test_tau_mse": [10 * x for x in nmse], "test_tau_nmse": nmse}}


def test_leaderboard_shows_nmse_beside_mse_and_explains_a_baseline_worse_than_pd(tmp_path: Path, monkeypatch):
    from baselines import explanations

    monkeypatch.setattr(explanations, "CAUSES", {"x": explanations.Cause("the X effect", "because of X.")})
    monkeypatch.setattr(explanations, "WORSE_THAN_PD", {("three_joint", "delan"): ("x",)})
    for r in (_result("three_joint", "pd", 0, [0.01, 0.05, 0.2]),
              _result("three_joint", "delan", 0, [0.08, 0.002, 0.04], [0.01, 0.02, 0.03]),
              _result("three_joint", "delan", 1, [0.06, 0.002, 0.04], [0.03, 0.02, 0.03]),
              _result("three_joint", "lnn", 0, [0.001, 0.001, 0.3], [0.1, 0.1, 0.1]),
              _result("three_joint", "linn", 0, [0.001, 0.001, 0.001], [0.1, 0.1, 0.1])):
        folder = tmp_path / "runs" / r["task"] / r["method"] / f"seed{r['seed']}"
        folder.mkdir(parents=True)
        (folder / "result.json").write_text(json.dumps(r))
    md, table = write_leaderboard(tmp_path, "linn-bench leaderboard", every=True)
    with open(table, newline="") as fh:
        rows = {(r["task"], r["method"]): r for r in csv.DictReader(fh)}
    assert float(rows[("three_joint", "delan")]["test_tau_nmse_j1_mean"]) == pytest.approx(0.02)
    assert float(rows[("three_joint", "delan")]["test_tau_mse_j1_mean"]) == pytest.approx(0.2)
    assert rows[("three_joint", "pd")]["test_tau_nmse_j1_mean"] == ""
    text = md.read_text()
    assert "τ nMSE" in text and "τ MSE" in text
    assert "- **delan** tracks joint 1 worse than pd (final RMSE): [cause: the X effect](#cause-x)." in text
    assert text.count("because of X.") == 1 and '<a id="cause-x"></a>' in text  # written once, under its anchor
    assert "- **lnn** tracks joint 3 worse than pd (final RMSE): no cause recorded" in text
    assert "- **linn**" not in text


def test_every_explanation_names_a_registered_method_and_task_and_a_cause():
    import tasks
    from baselines.explanations import CAUSES, WORSE_THAN_PD
    from linn_bench.methods.registry import all_methods

    methods = all_methods()  # the built-in methods and the installed plugins (ffnn)
    assert all(t in tasks.DOMAINS and m in methods and m not in ("pd", "oracle") and ids
               and all(c in CAUSES for c in ids) for (t, m), ids in WORSE_THAN_PD.items())
    assert all(c.title.strip() and c.text.strip() for c in CAUSES.values())
