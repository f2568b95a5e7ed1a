"""The sliding-mode controller, its update laws, and closed-loop properties in the MuJoCo loop."""

from __future__ import annotations

import json

import numpy as np
import pytest

import tasks
from linn_bench.cli import main
from linn_bench.control import SlidingModeController
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.control.smc import sat
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.models.base import AdaptiveControlModel
from linn_bench.sim.runner import run_tracking


class ToyAdaptive(AdaptiveControlModel):
    """A two-joint adaptive model with fixed, hand-written bases."""

    def __init__(self, weights, convex=False, H_v=None):
        super().__init__(weights, convex=convex)
        self.H_v = H_v

    def basis(self, q, qd):
        out = {"C": np.array([1.0, qd[0]]), "G": np.array([1.0, np.cos(q[0])]), "F": np.array([qd[1]])}
        if self.convex:
            out["H_v"] = self.H_v
        else:
            out["H"] = np.array([1.0, np.sin(q[1])])
        return out


def toy_weights(rng, convex=False):
    w = {"C": rng.normal(size=(2, 2, 2)), "G": rng.normal(size=(2, 2)), "F": rng.normal(size=(2, 1))}
    if convex:
        w["w_H"] = rng.normal(size=3)
    else:
        w["H"] = rng.normal(size=(2, 2, 2))
    return w


CONTROL = {"Lambda": [5.0, 4.0], "Kv": [20.0, 10.0], "robust": False, "eps_N": [0.0, 0.0], "gamma": 0.05,
           "f": 2.0, "kappa": 0.3, "leak": "zero", "adapt": True}


def test_sat_is_the_papers_function():
    gamma = 0.05
    s = np.array([-0.2, -0.01, 0.0, 0.03, 1.0])
    expected = [-(1 - np.exp(-0.2 / gamma)), -(1 - np.exp(-0.01 / gamma)), 0.0, 1 - np.exp(-0.03 / gamma),
                1 - np.exp(-1 / gamma)]
    np.testing.assert_allclose(sat(s, gamma), expected, rtol=1e-14)


def test_control_law_and_update_law_18_by_hand():
    rng = np.random.default_rng(0)
    model = ToyAdaptive(toy_weights(rng))
    w0 = {k: v.copy() for k, v in model.weights.items()}
    ctrl = SlidingModeController({**CONTROL, "robust": True, "eps_N": [0.3, 0.2]}, model, dt=0.01)
    q, qd = np.array([0.3, -0.2]), np.array([0.5, 1.0])
    qr, qdr, qddr = np.array([0.1, 0.2]), np.array([-0.3, 0.4]), np.array([1.0, -2.0])
    info = ctrl.compute(q, qd, qr, qdr, qddr)
    lam = np.array(CONTROL["Lambda"])
    e, de = qr - q, qdr - qd
    s, s1, s2 = de + lam * e, qddr + lam * de, qdr + lam * e
    phi = model.basis(q, qd)
    H = np.array([[sum(w0["H"][a, k, b] * phi["H"][k] for k in range(2)) for b in range(2)] for a in range(2)])
    C = np.array([[sum(w0["C"][a, k, b] * phi["C"][k] for k in range(2)) for b in range(2)] for a in range(2)])
    G = w0["G"] @ phi["G"]
    F = w0["F"] @ phi["F"]
    p_hat = H @ s1 + C @ s2 + G + F
    tau = p_hat + np.array(CONTROL["Kv"]) * s + np.array([0.3, 0.2]) * sat(s, 0.05)
    np.testing.assert_allclose(info.p_hat, p_hat, rtol=1e-12)
    np.testing.assert_allclose(info.tau, tau, rtol=1e-12)
    ctrl.adapt()
    f, kappa, dt, ns = CONTROL["f"], CONTROL["kappa"], 0.01, np.linalg.norm(s)
    for a in range(2):
        for k in range(2):
            for b in range(2):
                dWH = f * phi["H"][k] * s1[b] * s[a] - kappa * f * ns * w0["H"][a, k, b]
                dWC = f * phi["C"][k] * s2[b] * s[a] - kappa * f * ns * w0["C"][a, k, b]
                assert model.weights["H"][a, k, b] == pytest.approx(w0["H"][a, k, b] + dt * dWH, rel=1e-12)
                assert model.weights["C"][a, k, b] == pytest.approx(w0["C"][a, k, b] + dt * dWC, rel=1e-12)
            dWG = f * phi["G"][k] * s[a] - kappa * f * ns * w0["G"][a, k]
            assert model.weights["G"][a, k] == pytest.approx(w0["G"][a, k] + dt * dWG, rel=1e-12)


def test_convex_update_law_19_and_offline_leak():
    rng = np.random.default_rng(1)
    H_v = np.stack([np.eye(2) * (v + 1) + 0.1 * v for v in range(3)])
    model = ToyAdaptive(toy_weights(rng, convex=True), convex=True, H_v=H_v)
    w0 = model.weights["w_H"].copy()
    ctrl = SlidingModeController({**CONTROL, "leak": "offline"}, model, dt=0.01)
    info = ctrl.compute(np.zeros(2), np.zeros(2), np.array([0.2, -0.1]), np.zeros(2), np.array([1.0, 0.5]))
    alpha = np.exp(w0) / np.exp(w0).sum()
    np.testing.assert_allclose(info.H_hat, np.tensordot(alpha, H_v, axes=1), rtol=1e-12)
    ctrl.adapt()
    drive = np.array([info.s1 @ H_v[v] @ info.s for v in range(3)])
    # With leak = "offline" the e-modification pulls toward the offline weights, which w_H still is.
    np.testing.assert_allclose(model.weights["w_H"], w0 + 0.01 * CONTROL["f"] * drive, rtol=1e-12)


@pytest.mark.parametrize("task", tasks.domain_names())
def test_oracle_lyapunov_function_does_not_increase_and_error_vanishes(task):
    cfg = config.resolve(task, "oracle", {"episode.duration": 8.0})
    env = tasks.load(task, "track")
    ctrl = SlidingModeController(cfg["control"], MujocoPlantModel(env.physics.model.ptr), cfg["control"]["period"])
    log = run_tracking(task, cfg, ctrl, seed=0)
    assert log.status == "ok"
    L = log.lyapunov
    # L_y = 1/2 s^T H s, continuous-time dL/dt = -s^T K_v s; sampling at 10 ms leaves increases at
    # the 1e-6 relative level once s is tiny.
    assert np.max(np.diff(L)) <= 1e-5 * L[0]
    # The Menagerie arms' references are faster (periods 4-10 s, 0.3-0.5 rad on every joint): the 10 ms
    # zero-order hold leaves a sampled-data residual (|e| ~ 5e-4 rad, L ~ 5e-5 L0; the same with the
    # friction off, so it is not the stiction of MuJoCo's frictionloss).
    paper_arm = tasks.get_arm(task).hyperparams_from is None
    assert L[-1] < (1e-5 if paper_arm else 1e-3) * L[0]
    assert np.max(np.abs(log.e[-100:])) < 1e-3


@pytest.mark.slow
def test_online_adaptation_beats_the_offline_model(session_results):
    common = {"episode.duration": 10.0, "episode.record": False}
    online = experiment.run("two_joint", "linn", 0, common, results_dir=session_results, progress=False)
    offline = experiment.run("two_joint", "linn-offline", 0, common, results_dir=session_results, progress=False)
    assert online["status"] == offline["status"] == "ok"
    assert np.linalg.norm(online["metrics"]["tracking_rmse_final"]) < np.linalg.norm(offline["metrics"]["tracking_rmse_final"])


@pytest.mark.slow
def test_adaptation_copes_with_an_unseen_payload_better(session_results):
    common = {"episode.duration": 10.0, "episode.record": False, "plant.payload_kg": 1.0}
    adapt = experiment.run("two_joint", "linn", 0, common, results_dir=session_results, progress=False)
    fixed = experiment.run("two_joint", "linn", 0, {**common, "control.adapt": False}, results_dir=session_results,
                           progress=False)
    assert np.linalg.norm(adapt["metrics"]["tracking_rmse_final"]) < np.linalg.norm(fixed["metrics"]["tracking_rmse_final"])


def test_a_broken_model_gives_status_diverged_not_a_crash():
    rng = np.random.default_rng(2)
    weights = toy_weights(rng)
    weights["H"][:] = 0.0  # H_hat = 0: singular
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 2.0})
    log = run_tracking("two_joint", cfg, SlidingModeController({**cfg["control"], "adapt": False}, ToyAdaptive(weights),
                                                               cfg["control"]["period"]), seed=0)
    assert log.status == "diverged" and log.diverged_at_s == 0.0 and log.reason == "singular H_hat"

    weights = toy_weights(rng)
    weights["G"][:] = 1e9  # absurd gravity: the arm is flung past its bound
    log = run_tracking("two_joint", cfg, SlidingModeController({**cfg["control"], "adapt": False}, ToyAdaptive(weights),
                                                               cfg["control"]["period"]), seed=0)
    assert log.status == "diverged" and log.diverged_at_s is not None and log.diverged_at_s < 2.0


def test_a_diverged_run_is_recorded_and_exits_zero(tmp_path, capsys):
    code = main(["run", "two_joint", "--method", "pd", "--duration", "3", "--results-dir", str(tmp_path), "--quiet",
                 "--set", "episode.q_bound=0.3"])  # pd sags under gravity past 0.3 rad
    assert code == 0
    assert "diverged at t =" in capsys.readouterr().out
    run_dir = next((tmp_path / "runs" / "two_joint" / "pd").glob("*/seed0"))
    result = json.loads((run_dir / "result.json").read_text())
    assert result["status"] == "diverged" and 0 < result["diverged_at_s"] < 3.0
    assert (run_dir / "episode.mcap").is_file()


def test_normalised_update_law_divides_the_gain_by_the_regressor_norm():
    rng = np.random.default_rng(3)
    weights = toy_weights(rng)
    plain = ToyAdaptive({k: v.copy() for k, v in weights.items()})
    normed = ToyAdaptive({k: v.copy() for k, v in weights.items()})
    mu = 0.7
    args = (np.array([0.3, -0.2]), np.array([0.5, 1.0]), np.array([0.1, 0.2]), np.array([-0.3, 0.4]), np.array([1.0, -2.0]))
    c_plain = SlidingModeController({**CONTROL, "kappa": 0.0}, plain, dt=0.01)
    c_norm = SlidingModeController({**CONTROL, "kappa": 0.0, "normalize_mu": mu}, normed, dt=0.01)
    info = c_plain.compute(*args)
    c_norm.compute(*args)
    c_plain.adapt()
    c_norm.adapt()
    phi = plain.basis(args[0], args[1])
    sq = (phi["H"] @ phi["H"]) * (info.s1 @ info.s1) + (phi["C"] @ phi["C"]) * (info.s2 @ info.s2) \
        + phi["G"] @ phi["G"] + phi["F"] @ phi["F"]
    for part in ("H", "C", "G", "F"):
        np.testing.assert_allclose(normed.weights[part] - weights[part],
                                   (plain.weights[part] - weights[part]) / (1 + mu * sq), rtol=1e-12)


@pytest.mark.parametrize("task", ("two_joint", "three_joint"))
def test_true_plant_forward_batch_is_the_one_state_path_and_the_closed_form(task):
    """The oracle's batched forward dynamics equals its one-state path bit for bit, and eq. (10) of the
    closed-form plant (``analytic.py``)."""
    from linn_bench.models import analytic

    plant = MujocoPlantModel(tasks.load(task, "track").physics.model.ptr)
    rng = np.random.default_rng(3)
    n = plant.n_joints
    q, qd, tau = rng.uniform(-np.pi, np.pi, (12, n)), rng.uniform(-4, 4, (12, n)), rng.uniform(-20, 20, (12, n))
    qdd, H = plant.forward_batch(q, qd, tau)
    for i in range(len(q)):
        one, H_one = plant.forward_unchecked(q[i], qd[i], tau[i])
        assert np.array_equal(qdd[i], one) and np.array_equal(H[i], H_one)
        rhs = tau[i] - analytic.C(task, q[i], qd[i]) @ qd[i] - analytic.G(task, q[i]) - analytic.friction(task, qd[i])
        np.testing.assert_allclose(qdd[i], np.linalg.solve(analytic.H(task, q[i]), rhs), rtol=1e-7, atol=1e-7)
