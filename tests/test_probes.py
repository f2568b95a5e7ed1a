"""The probes and the batched metrics give what the per-step computations gave, and the recording stays
crash-safe: a file cut after any second holds every earlier row."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from linn_bench.control import SlidingModeController
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.experiment import config
from linn_bench.metrics.episode import episode_metrics, simulate_final, windowed_simulation
from linn_bench.metrics.simulation import Simulation, simulate
from linn_bench.models.base import SingularModelError
from linn_bench.models.linn import build
from linn_bench.sim.probes import default_probes
from linn_bench.sim.recording import EpisodeRecorder, read_episode
from linn_bench.sim.runner import run_tracking


def _reference_simulate(model, q0, qd0, taus, dt, substeps=10, bound=1e4) -> Simulation:
    """The per-state RK4 of the committed main (a checked forward and an SVD at every evaluation)."""
    T, n = taus.shape
    q_out, qd_out = np.full((T, n), np.nan), np.full((T, n), np.nan)
    q, qd, h = np.array(q0, float), np.array(qd0, float), dt / substeps
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(T):
            tau = taus[i]
            try:
                for _ in range(substeps):
                    a1 = model.forward(q, qd, tau)
                    a2 = model.forward(q + 0.5 * h * qd, qd + 0.5 * h * a1, tau)
                    v2 = qd + 0.5 * h * a1
                    a3 = model.forward(q + 0.5 * h * v2, qd + 0.5 * h * a2, tau)
                    v3 = qd + 0.5 * h * a2
                    a4 = model.forward(q + h * v3, qd + h * a3, tau)
                    v4 = qd + h * a3
                    q = q + h / 6 * (qd + 2 * v2 + 2 * v3 + v4)
                    qd = qd + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            except (SingularModelError, np.linalg.LinAlgError) as err:
                return Simulation(q_out, qd_out, failed_at=i, reason=f"forward model failed: {err}")
            if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
                return Simulation(q_out, qd_out, failed_at=i, reason="state is not finite")
            if max(np.abs(q).max(), np.abs(qd).max()) > bound:
                return Simulation(q_out, qd_out, failed_at=i, reason=f"state left |x| <= {bound:g}")
            q_out[i], qd_out[i] = q, qd
    return Simulation(q_out, qd_out)


def _linn(seed=0, variant="linear"):
    torch.manual_seed(seed)
    model = build("two_joint", 2, {"variant": variant, "features": "eq21", "hidden": [16, 16]})
    with torch.no_grad():
        model.nets["H"].out.bias.add_(torch.tensor([0.3, 0.0, 0.0, 0.1], dtype=torch.float64))
    return model.control_model()


class _Snapshot:
    """Copies the recorder's temporary file after each second, as if the process died right then."""

    def __init__(self, recorder, tmp_path):
        self.recorder, self.dir, self.copies = recorder, tmp_path, []

    def begin(self, env, log, controller):
        pass

    def chunk(self, log, a, b):
        dst = self.dir / f"killed_at_{b}.mcap"
        shutil.copyfile(self.recorder.tmp_path, dst)
        self.copies.append((b, dst))


class _Weights:
    """The reference for the one-step prediction: the adapted weights of every step."""

    def begin(self, env, log, controller):
        self.theta, self.rows = controller.model.theta, []
        self.step = lambda k: self.rows.append(self.theta.copy())

    def chunk(self, log, a, b):
        pass


@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("probe")
    cfg = config.resolve("two_joint", "linn", {"episode.duration": 3.0})
    model = _linn()
    controller = SlidingModeController({**cfg["control"], "adapt": True}, model, cfg["control"]["period"])
    recorder = EpisodeRecorder(tmp / "episode.mcap", {"task": "two_joint"})
    weights, snapshot = _Weights(), _Snapshot(recorder, tmp)
    probes = [weights, *default_probes(controller, recorder=recorder, predictor=model), snapshot]
    log = run_tracking("two_joint", cfg, controller, 0, probes=probes)
    recorder.close()
    return cfg, model, controller, log, weights, snapshot, recorder.path


def test_truth_probe_is_the_plant_at_each_step(episode):
    cfg, model, controller, log, *_ = episode
    assert log.status == "ok" and len(log.t) == 300
    import tasks

    plant = MujocoPlantModel(tasks.load("two_joint", "track").physics.model.ptr)
    lam = np.asarray(cfg["control"]["Lambda"])
    for k in (0, 1, 150, 299):
        s1 = log.qdd_ref[k] + lam * (log.qd_ref[k] - log.qd[k])
        s2 = log.qd_ref[k] + lam * (log.q_ref[k] - log.q[k])
        np.testing.assert_array_equal(log.p[k], plant.torque(log.q[k], log.qd[k], s1, s2))
        H = plant.mass_matrix(log.q[k], log.qd[k])
        assert log.lyapunov[k] == pytest.approx(0.5 * log.s[k] @ H @ log.s[k], rel=1e-13)


def test_one_step_prediction_uses_the_weights_of_that_step(episode):
    cfg, model, controller, log, weights, *_ = episode
    final = model.theta.copy()
    try:
        for k in (0, 1, 99, 100, 250, 299):
            model.theta[...] = weights.rows[k]
            ref = _reference_simulate(model, log.q[k], log.qd[k], log.tau[k:k + 1], log.period, substeps=1)
            np.testing.assert_allclose(log.q_pred[k], ref.q[0], rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(log.qd_pred[k], ref.qd[0], rtol=1e-12, atol=1e-14)
            # norms are after that step's update: the weights the next step starts from
            after = weights.rows[k + 1] if k + 1 < len(weights.rows) else final
            model.theta[...] = after
            assert log.weight_norms["norm_H"][k] == pytest.approx(np.linalg.norm(model.weights["H"]), rel=1e-13)
    finally:
        model.theta[...] = final
    assert not np.allclose(weights.rows[0], final)


def test_batched_windows_and_deferred_check_equal_the_per_state_simulation(episode):
    cfg, model, controller, log, *_ = episode
    q_win, qd_win = windowed_simulation(model, log, 0.25)
    step = 25
    for a in range(0, len(log.t), step):
        ref = _reference_simulate(model, log.q[a], log.qd[a], log.tau[a:a + step], log.period)
        np.testing.assert_allclose(q_win[a:a + step], ref.q, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(qd_win[a:a + step], ref.qd, rtol=1e-9, atol=1e-12)
    sim = simulate_final(model, cfg["initial"]["q"], cfg["initial"]["qd"], log)
    ref = _reference_simulate(model, np.asarray(cfg["initial"]["q"]), np.asarray(cfg["initial"]["qd"]), log.tau,
                              log.period)
    assert sim.failed_at == ref.failed_at and sim.reason == ref.reason
    np.testing.assert_array_equal(sim.q, ref.q)
    metrics = episode_metrics(log, sim, model, 0.25)
    assert all(0.0 <= v <= 100.0 for v in metrics["bfr_q_window"])


def test_deferred_singularity_test_reports_the_first_singular_state():
    model = _linn(seed=3)
    model.weights["H"][...] = 0.0
    model.weights["H"][:, -1, :] = np.array([[1.0, 0.0], [0.0, 1.0]])  # H = I, except:
    model.weights["H"][1, 2, 1] = -1.0  # H[1, 1] = 1 - cos q1: singular when q1 passes 0
    taus = np.zeros((80, 2))
    q0, qd0 = np.array([-0.3, 0.0]), np.array([2.0, 0.0])
    ref = _reference_simulate(model, q0, qd0, taus, 0.01)
    sim = simulate(model, q0, qd0, taus, 0.01)
    assert ref.failed_at is not None and sim.failed_at == ref.failed_at and sim.reason == ref.reason
    np.testing.assert_array_equal(np.isnan(sim.q), np.isnan(ref.q))
    np.testing.assert_allclose(sim.q[: ref.failed_at], ref.q[: ref.failed_at], rtol=1e-12)


def test_recording_reads_back_as_the_logs_arrays(episode):
    cfg, model, controller, log, _, _, path = episode
    ep = read_episode(path)
    assert ep.complete
    np.testing.assert_allclose(ep.channel("/joint_state")["t"], log.t, atol=1e-12)
    for topic, field, array in (("/joint_state", "q", log.q), ("/reference", "qdd", log.qdd_ref),
                                ("/command", "tau", log.tau), ("/sliding", "s", log.s), ("/model", "p", log.p),
                                ("/model", "eps", log.p - log.p_hat),
                                ("/adaptation", "norm_C", log.weight_norms["norm_C"])):
        np.testing.assert_array_equal(ep.channel(topic)[field], array)


def test_a_killed_run_leaves_every_completed_second(episode):
    *_, log, _, snapshot, _ = episode
    assert [b for b, _ in snapshot.copies] == [100, 200, 300]
    for rows, copy in snapshot.copies:
        with pytest.warns(UserWarning, match="truncated"):
            ep = read_episode(copy)
        for topic in ("/joint_state", "/command", "/model", "/adaptation"):
            assert len(ep.channel(topic)["t"]) == rows
        np.testing.assert_array_equal(ep.channel("/command")["tau"], log.tau[:rows])


def test_cheap_singularity_screen_decides_as_the_condition_number():
    from linn_bench.models.base import singular_rows

    rng = np.random.default_rng(5)
    for n in (2, 3, 4):
        H = rng.normal(size=(400, n, n))
        # near-singular rows at every scale around the 1e12 limit, and some non-finite ones
        u = rng.normal(size=(200, n, 1))
        eps = 10.0 ** rng.uniform(-16, -8, size=(200, 1, 1))
        H[:200] = u @ rng.normal(size=(200, 1, n)) + eps * rng.normal(size=(200, n, n))
        H[5, 0, 0], H[6, 1, 1] = np.nan, np.inf
        expected = np.array([not (np.isfinite(h).all() and np.linalg.cond(h) <= 1e12) for h in H])
        assert 20 < expected.sum() < 400
        np.testing.assert_array_equal(singular_rows(H), expected)
