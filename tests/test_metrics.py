"""Identification metrics: BFR by hand, the perfect model simulates to ~100 %, failures are recorded."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from linn_bench.core.dataset import Dataset
from linn_bench.metrics import identification as metrics
from linn_bench.metrics import scores, simulation
from linn_bench.models import analytic
from linn_bench.models.linn import build

DT = 0.01


def test_bfr_by_hand() -> None:
    x = np.array([1.0, -1.0, 1.0, -1.0])
    assert scores.bfr(x, x) == pytest.approx(100.0)
    assert scores.bfr(x, x + np.array([0.5, 0, 0, 0])) == pytest.approx(75.0)
    assert scores.bfr(x, np.zeros(4)) == pytest.approx(0.0)  # the mean is worth 0 %
    assert scores.bfr(x, -3 * x) == 0.0  # clipped at 0
    two = scores.bfr(np.stack([x, 2 * x], 1), np.stack([x, np.zeros(4)], 1))
    np.testing.assert_allclose(two, [100.0, 0.0])
    assert scores.bfr(x, np.full(4, np.nan)) == 0.0


def _reference_dataset(task: str, seed: int, steps: int = 150, segments: int = 2) -> Dataset:
    """Logged-style data from a tight-tolerance adaptive ODE solve of the true arm (no friction)."""
    n = analytic.n_joints(task)
    rng = np.random.default_rng(seed)
    rows = {k: [] for k in ("q", "qd", "qdd", "tau", "q0", "qd0", "q1", "qd1", "segment", "t")}
    for seg in range(segments):
        q, qd = rng.uniform(-0.5, 0.5, n), np.zeros(n)
        for i in range(steps):
            hold = analytic.G(task, q) + rng.uniform(-3, 3, n)  # gravity compensation plus a random push

            def rhs(_t, x, hold=hold):
                return np.concatenate([x[n:], analytic.forward_dynamics(task, x[:n], x[n:], hold, with_friction=False)])

            x1 = solve_ivp(rhs, (0, DT), np.concatenate([q, qd]), method="DOP853", rtol=1e-11, atol=1e-12).y[:, -1]
            q1, qd1 = x1[:n], x1[n:]
            for k, v in (("q0", q), ("qd0", qd), ("q1", q1), ("qd1", qd1), ("tau", hold), ("q", (q + q1) / 2),
                         ("qd", (qd + qd1) / 2), ("qdd", (qd1 - qd) / DT), ("segment", seg), ("t", i * DT)):
                rows[k].append(v)
            q, qd = q1, qd1
    arrays = {k: np.array(v) for k, v in rows.items()}
    N = len(arrays["t"])
    return Dataset(**arrays, split={"train": [0, 0], "test": [0, N]}, meta={"dt": DT, "task": task})


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_perfect_model_bfr_is_100(task: str) -> None:
    test = _reference_dataset(task, seed=0)
    assert len(test.segments()) == 2
    model = analytic.AnalyticControlModel(task, with_friction=False)
    sim = metrics.simulation_metrics(model, test)
    assert sim["sim_failed_at_s"] is None
    assert min(sim["bfr_q_sim"] + sim["bfr_qd_sim"]) > 99.99
    one = metrics.onestep_metrics(model, test)
    assert one["onestep_failed"] == 0 and min(one["bfr_q_onestep"] + one["bfr_qd_onestep"]) > 99.999


def test_wrong_model_scores_lower() -> None:
    test = _reference_dataset("two_joint", seed=1)

    class Heavier(analytic.AnalyticControlModel):
        def forward(self, q, qd, tau):
            return super().forward(q, qd, tau - 0.3 * analytic.G("two_joint", q))

    sim = metrics.simulation_metrics(Heavier("two_joint", with_friction=False), test)
    assert max(sim["bfr_q_sim"]) < 99.0


def test_singular_model_is_recorded_not_raised() -> None:
    test = _reference_dataset("two_joint", seed=2, steps=20)
    model = build("two_joint", 2, {"variant": "linear", "features": "eq21"})
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
    sim = metrics.simulation_metrics(model.control_model(), test)
    assert sim["sim_failed_at_s"] == 0.0 and sim["bfr_q_sim"] == [0.0, 0.0] and "singular" in sim["sim_failure"]
    one = metrics.onestep_metrics(model.control_model(), test)
    assert one["onestep_failed"] == test.n_samples


def test_blow_up_is_recorded() -> None:
    model = analytic.AnalyticControlModel("two_joint", with_friction=False)
    taus = np.full((50, 2), 500.0)
    sim = simulation.simulate(model, np.zeros(2), np.zeros(2), taus, DT, bound=20.0)
    assert not sim.ok and sim.failed_at is not None and 0 < sim.failed_at < 50
    assert np.isnan(sim.q[sim.failed_at:]).all() and np.isfinite(sim.q[:sim.failed_at]).all()


@pytest.mark.parametrize("task,features", [("two_joint", "augmented"), ("three_joint", "dictionary")])
def test_component_errors_of_exact_fit_vanish(task: str, features: str) -> None:
    """A linear LINN fitted on clean data has ~0 component error against the truth (MuJoCo for three_joint)."""
    data = analytic.random_dataset(task, 900, seed=3, qd_range=2.0)
    model = build(task, analytic.n_joints(task), {"variant": "linear", "features": features})
    train = data.part("train")
    t = {k: torch.as_tensor(getattr(train, k)) for k in ("q", "qd", "qdd", "tau")}
    model.fit_least_squares(t["q"], t["qd"], t["qdd"], t["tau"])
    out = metrics.component_metrics(model, data.part("test"), task)
    assert max(out["H_rel_err"], out["Cqd_rel_err"], out["G_rel_err"]) < 1e-6


def test_tau_metrics_by_hand() -> None:
    data = analytic.random_dataset("two_joint", 50, seed=4).part("test")
    model = build("two_joint", 2, {})
    with torch.no_grad():
        for p in model.parameters():
            p.zero_()
    out = metrics.tau_metrics(model, data)  # tau_hat = 0
    np.testing.assert_allclose(out["test_tau_mse"], np.mean(data.tau**2, axis=0))
    assert out["tau_sq_err_mean"] == pytest.approx(np.mean(np.sum(data.tau**2, axis=1)))


def test_identification_metrics_keys() -> None:
    test = _reference_dataset("two_joint", seed=5, steps=30)
    model = build("two_joint", 2, {"variant": "linear", "features": "augmented"})
    with torch.no_grad():
        model.nets["H"].out.bias.copy_(torch.tensor([3.0, 1.0, 1.0, 1.0], dtype=torch.float64))
    out = metrics.identification_metrics(model, test, "two_joint", substeps=2)
    for key in ("test_tau_mse", "tau_sq_err_mean", "bfr_q_sim", "bfr_qd_sim", "sim_failed_at_s", "bfr_q_onestep",
                "bfr_qd_onestep", "H_rmse", "Cqd_rmse", "G_rmse", "H_rel_err", "Cqd_rel_err", "G_rel_err"):
        assert key in out


# --- the batched simulation and one-step metrics against the per-segment / per-sample loops --------


def _sequential_simulation_metrics(model, test: Dataset, substeps: int, bound: float) -> dict:
    """The simulation metrics as one :func:`simulation.simulate` per segment, stopping at the first failure."""
    n = test.n_joints
    q_hat, qd_hat = np.full((test.n_samples, n), np.nan), np.full((test.n_samples, n), np.nan)
    for k, rows in enumerate(test.segments()):
        sim = simulation.simulate(model, test.q0[rows.start], test.qd0[rows.start], test.tau[rows], test.dt, substeps,
                               bound)
        q_hat[rows], qd_hat[rows] = sim.q, sim.qd
        if not sim.ok:
            return {"bfr_q_sim": [0.0] * n, "bfr_qd_sim": [0.0] * n, "sim_failed_at_s": round(sim.failed_at * test.dt, 6),
                    "sim_failed_segment": k, "sim_failure": sim.reason}
    return {"bfr_q_sim": scores.bfr(test.q1, q_hat).tolist(), "bfr_qd_sim": scores.bfr(test.qd1, qd_hat).tolist(),
            "sim_failed_at_s": None, "sim_failed_segment": None, "sim_failure": None}


def _sequential_onestep_metrics(model, test: Dataset, substeps: int, bound: float) -> dict:
    """The one-step metrics as one :func:`simulation.simulate` per sample."""
    n = test.n_joints
    q_hat, qd_hat = np.full((test.n_samples, n), np.nan), np.full((test.n_samples, n), np.nan)
    failed = 0
    for i in range(test.n_samples):
        sim = simulation.simulate(model, test.q0[i], test.qd0[i], test.tau[i:i + 1], test.dt, substeps, bound)
        if sim.ok:
            q_hat[i], qd_hat[i] = sim.q[0], sim.qd[0]
        else:
            failed += 1
    ok = ~np.isnan(q_hat[:, 0])
    if not ok.any():
        return {"bfr_q_onestep": [0.0] * n, "bfr_qd_onestep": [0.0] * n, "onestep_failed": failed}
    return {"bfr_q_onestep": scores.bfr(test.q1[ok], q_hat[ok]).tolist(),
            "bfr_qd_onestep": scores.bfr(test.qd1[ok], qd_hat[ok]).tolist(), "onestep_failed": failed}


def _assert_same_metrics(new: dict, old: dict) -> None:
    assert new.keys() == old.keys()
    for key, value in old.items():
        if isinstance(value, list):
            np.testing.assert_allclose(new[key], value, rtol=1e-9, atol=1e-12, err_msg=key)
        else:
            assert new[key] == value, key


def _trained_models(task: str) -> dict:
    """A LINN mlp and convex trained by Adam on the true arm's data, and DeLaN and LNN at their initial weights."""
    from linn_bench.methods.registry import get_method
    from linn_bench.training import train as training
    from tests.linn_variants import SMALL

    n = analytic.n_joints(task)
    data = analytic.random_dataset(task, 600, seed=11, qd_range=1.0)
    out = {}
    for variant in ("mlp", "convex"):
        model = build(task, n, {"variant": variant, "features": "eq21", **SMALL})
        training.fit(model, data, {"solver": "adam", "epochs": 20, "lr": 1e-2, "batch_size": 128, "patience": 20},
                     seed=0, progress=False)
        out[variant] = model.control_model()
    for method in ("delan", "lnn"):
        torch.manual_seed(0)
        out[method] = get_method(method).build_model(task, n, {}).control_model()
    return out


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
def test_batched_simulation_and_onestep_equal_the_loops(task: str) -> None:
    """Every segment integrated at once and every one-step prediction at once give the per-segment and
    per-sample loops' metrics to round-off, failures (segment, time, reason) included."""
    test = _reference_dataset(task, seed=6, steps=40, segments=3)
    # Segments of different lengths: drop the first 15 rows of the second segment.
    keep = np.ones(test.n_samples, bool)
    keep[40:55] = False
    test = Dataset(**{k: getattr(test, k)[keep] for k in ("q", "qd", "qdd", "tau", "q0", "qd0", "q1", "qd1", "segment",
                                                          "t")},
                   split={"train": [0, 0], "test": [0, int(keep.sum())]}, meta={"dt": DT, "task": task})
    assert [s.stop - s.start for s in test.segments()] == [40, 25, 40]
    models = {"true": analytic.AnalyticControlModel(task, with_friction=False), **_trained_models(task)}
    failures = 0
    for name, model in models.items():
        for bound in (simulation.DEFAULT_BOUND, 3.0):  # 3.0: some segments or steps blow up
            old_sim = _sequential_simulation_metrics(model, test, 4, bound)
            _assert_same_metrics(metrics.simulation_metrics(model, test, 4, bound), old_sim)
            failures += old_sim["sim_failed_at_s"] is not None
            old_one = _sequential_onestep_metrics(model, test, 4, bound)
            _assert_same_metrics(metrics.onestep_metrics(model, test, 4, bound), old_one)
    assert failures >= 2  # the failure paths were exercised
    assert metrics.simulation_metrics(models["true"], test, 4)["sim_failed_at_s"] is None
