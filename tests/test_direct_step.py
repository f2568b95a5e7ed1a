"""The tracking loop steps MuJoCo directly: the same trajectory, observations, errors and checks as
stepping the dm-control environment, and the cheaper plant and control checks decide exactly as the
term-by-term ones."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
import torch
from dm_control.rl.control import PhysicsError

import tasks
from linn_bench.control import SlidingModeController
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.control.smc import StepInfo
from linn_bench.experiment import config
from linn_bench.models.linn import build
from linn_bench.sim.recording import EpisodeRecorder, read_episode
from linn_bench.sim.runner import _check_control, _det, run_tracking

ARMS = ("two_joint", "three_joint")


def _env(domain, period, **kwargs):
    return tasks.load(domain, "track", seed=0, control_period=period, **kwargs)


@pytest.mark.parametrize("domain", ARMS)
@pytest.mark.parametrize("period", [0.001, 0.01])
def test_stepper_gives_the_trajectory_of_env_step(domain, period):
    perturbation = tasks.PlantPerturbation(payload_kg=0.5, friction_scale=1.5)
    env_a, env_b = _env(domain, period, perturbation=perturbation), _env(domain, period, perturbation=perturbation)
    ts = env_a.reset()
    env_b.reset()
    step = tasks.common.physics_stepper(env_b)
    data = env_b.physics.data.ptr
    n, steps = env_a.physics.n_joints, 300
    times = tasks.common.observation_times(env_b, steps)
    refs = env_b.task.reference.sample(times)
    lo, hi = env_a.physics.torque_limits()
    rng = np.random.default_rng(3)
    for k in range(steps):
        assert data.time == times[k]
        for key, ref in zip(("q_ref", "qd_ref", "qdd_ref"), refs):
            assert np.array_equal(ts.observation[key], ref[k]), key
        tau = rng.uniform(lo, hi) * 0.3
        ts = env_a.step(tau)
        step(tau)
        for key, arr in (("q", data.qpos), ("qd", data.qvel)):
            assert np.max(np.abs(ts.observation[key] - arr)) <= 1e-12
            assert np.array_equal(ts.observation[key], arr)  # bit for bit: the same MuJoCo calls
    assert np.array_equal(env_a.physics.data.qfrc_bias, data.qfrc_bias)  # mjData in sync as after env.step


def test_stepper_raises_dm_controls_physics_error():
    env_a, env_b = _env("two_joint", 0.01), _env("two_joint", 0.01)
    env_a.reset()
    env_b.reset()
    step = tasks.common.physics_stepper(env_b)
    bad = np.array([np.nan, 0.0])
    with pytest.raises(PhysicsError) as expected:
        env_a.step(bad)
    with pytest.raises(PhysicsError) as got:
        step(bad)
    assert str(got.value) == str(expected.value)
    assert "mjWARN_BADCTRL" in str(got.value)


def test_a_task_that_overrides_the_step_hooks_gets_env_step():
    env = _env("two_joint", 0.01)

    class Counting(type(env.task)):
        calls = 0

        def after_step(self, physics):
            Counting.calls += 1

    env.task.__class__ = Counting
    env.reset()
    Counting.calls = 0  # the reset's initialize_episode calls it once
    step = tasks.common.physics_stepper(env)
    step(np.zeros(2))
    step(np.zeros(2))
    assert Counting.calls == 2


def _env_step_loop(domain, cfg, controller):
    """The tracking loop as it was: ``env.step`` and the task's observations (no probes)."""
    dt = cfg["control"]["period"]
    env = tasks.load(domain, "track", seed=0, reference=cfg["reference"], q0=cfg["initial"]["q"],
                     qd0=cfg["initial"]["qd"], perturbation=tasks.PlantPerturbation(**cfg["plant"]),
                     duration=cfg["episode"]["duration"], control_period=dt)
    ts = env.reset()
    rows = {k: [] for k in ("q", "qd", "q_ref", "tau", "s", "p_hat", "q_next", "qd_next")}
    for _ in range(int(round(cfg["episode"]["duration"] / dt))):
        obs = ts.observation
        info = controller.compute(obs["q"], obs["qd"], obs["q_ref"], obs["qd_ref"], obs["qdd_ref"])
        controller.adapt()
        for key in ("q", "qd", "q_ref"):
            rows[key].append(obs[key].copy())
        for key in ("tau", "s", "p_hat"):
            rows[key].append(getattr(info, key).copy())
        ts = env.step(info.tau)
        rows["q_next"].append(ts.observation["q"])
        rows["qd_next"].append(ts.observation["qd"])
    return {k: np.array(v) for k, v in rows.items()}


def _linn_controller(cfg, dt):
    torch.manual_seed(0)
    model = build("two_joint", 2, {"variant": "linear", "features": "eq21"})
    with torch.no_grad():
        model.nets["H"].out.bias.add_(torch.tensor([0.3, 0.0, 0.0, 0.1], dtype=torch.float64))
    return SlidingModeController({**cfg["control"], "adapt": True}, model.control_model(), dt)


@pytest.mark.parametrize("period", [0.001, 0.01])
def test_run_tracking_equals_the_env_step_loop(period):
    cfg = config.resolve("two_joint", "linn", {"episode.duration": 1.5, "control.period": period})
    expected = _env_step_loop("two_joint", cfg, _linn_controller(cfg, period))
    log = run_tracking("two_joint", cfg, _linn_controller(cfg, period), 0, probes=[])
    assert log.status == "ok" and len(log.t) == len(expected["q"])
    for key, want in expected.items():
        got = getattr(log, key)
        assert np.max(np.abs(got - want)) <= 1e-12, key
        assert np.array_equal(got, want), key


def test_run_tracking_stops_at_the_step_the_plant_is_unstable():
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 1.0})

    class Bad:
        dt, Lambda, model = cfg["control"]["period"], np.ones(2), None

        def __init__(self):
            self.k = 0

        def compute(self, q, qd, *_):
            self.k += 1
            tau = np.array([np.inf if self.k == 7 else 0.0, 0.0])
            z = np.zeros(2)
            return StepInfo(z, z, z, z, z, z, tau, None)

        def adapt(self):
            pass

    log = run_tracking("two_joint", cfg, Bad(), 0, probes=[])
    assert log.status == "diverged" and log.reason == "non-finite torque"
    assert len(log.t) == 7 and log.diverged_at_s == pytest.approx(0.06)
    assert np.all(np.isfinite(log.q_next[:6])) and np.all(np.isnan(log.q_next[6]))


def _check_reference(tau: np.ndarray, H: np.ndarray | None) -> str | None:
    """The term-by-term test of the committed main."""
    if not all(map(math.isfinite, tau.tolist())):
        return "non-finite torque"
    if H is None:
        return None
    flat = [x for row in H.tolist() for x in row]
    if not all(map(math.isfinite, flat)):
        return "non-finite H_hat"
    scale = max(map(abs, flat))
    with np.errstate(over="ignore"):
        bound = 1e-12 * np.float64(scale) ** H.shape[0]  # inf past the float range (main raised OverflowError)
    if scale == 0.0 or abs(_det(H)) <= bound:
        return "singular H_hat"
    return None


@pytest.mark.parametrize("n", [2, 3, 4])
def test_fast_control_check_decides_as_the_term_by_term_one(n):
    rng = np.random.default_rng(n)
    specials = [np.inf, -np.inf, np.nan, 0.0, 1e200, -1e200, 1e-200]
    decided = set()
    for trial in range(3000):
        H = rng.normal(size=(n, n))
        kind = trial % 6
        if kind == 1:  # singular or nearly
            H[-1] = H[0] * rng.choice([1.0, 1.0 + 1e-13, 2.0])
        elif kind == 2:
            H[rng.integers(n), rng.integers(n)] = rng.choice(specials)
        elif kind == 3:
            H *= rng.choice([1e120, 1e-120, 0.0])
        elif kind == 4:
            H[:, rng.integers(n)] = 0.0
        tau = rng.normal(size=n)
        if trial % 7 == 0:
            tau[rng.integers(n)] = rng.choice(specials)
        if trial % 11 == 0:
            tau[:] = 1e308  # a sum that overflows although every entry is finite
        z = np.zeros(n)
        for H_hat in (H, None):
            want = _check_reference(tau, H_hat)
            assert _check_control(StepInfo(z, z, z, z, z, z, tau, H_hat)) == want
            decided.add(want)
    assert decided == {None, "non-finite torque", "non-finite H_hat", "singular H_hat"}


class _FullPassPlant(MujocoPlantModel):
    """The plant's terms from the full MuJoCo passes (mj_fwdPosition, mj_fwdVelocity), as before."""

    def _position(self, q):
        self.data.qpos[:] = q
        self.data.qvel[:] = 0.0
        mujoco.mj_fwdPosition(self.model, self.data)

    def _bias_into(self, qd, out):
        self.data.qvel[:] = qd
        mujoco.mj_fwdVelocity(self.model, self.data)
        mujoco.mj_rne(self.model, self.data, 0, out)


@pytest.mark.parametrize("domain", ARMS)
def test_plant_terms_from_the_minimal_passes_equal_the_full_passes(domain):
    env = _env(domain, 0.01, perturbation=tasks.PlantPerturbation(payload_kg=0.8, mass_scale=1.2))
    model = env.physics.model.ptr
    fast, full = MujocoPlantModel(model), _FullPassPlant(model)
    rng = np.random.default_rng(7)
    q, qd, a, v = (rng.normal(size=(200, model.nv)) * s for s in (2.0, 3.0, 5.0, 3.0))
    p, H = fast.torque_batch(q, qd, a, v)
    for i in range(len(q)):
        want = full.torque(q[i], qd[i], a[i], v[i])
        assert np.array_equal(p[i], want)
        assert np.array_equal(H[i], full.mass_matrix(q[i], qd[i]))
        assert np.array_equal(fast.torque(q[i], qd[i], a[i], v[i]), want)
        assert np.array_equal(fast.forward_unchecked(q[i], qd[i], a[i])[0], full.forward_unchecked(q[i], qd[i], a[i])[0])
    # and the physics: H against mj_fullM of the simulated arm at its current state
    env.reset()
    want_H = env.physics.mass_matrix()
    assert np.array_equal(fast.mass_matrix(env.physics.q(), env.physics.qd()), want_H)


def test_record_columns_writes_columnar_chunks_that_read_back_as_rows(tmp_path: Path):
    times = np.arange(2500) * 0.001 + 0.001
    q = np.random.default_rng(0).normal(size=(2500, 2))
    q[2400:] = np.nan
    with EpisodeRecorder(tmp_path / "e.mcap", {}) as rec:
        rec.record_columns("/simulation", times, {"q": q, "x": q[:, 0]})
        copy = tmp_path / "killed.mcap"
        copy.write_bytes(rec.tmp_path.read_bytes())  # as if the process died after the series
    ep = read_episode(tmp_path / "e.mcap")
    sim = ep.channel("/simulation")
    assert np.array_equal(sim["t"], np.round(times * 1e9) / 1e9)
    assert np.array_equal(sim["q"], q, equal_nan=True) and np.array_equal(sim["x"], q[:, 0], equal_nan=True)
    assert ep.end["messages"] == "2500"
    with pytest.warns(UserWarning, match="truncated"):
        killed = read_episode(copy)
    assert np.array_equal(killed.channel("/simulation")["q"], q, equal_nan=True)  # every chunk was closed


_KILLED_RUN = """
import sys
from pathlib import Path
from linn_bench.experiment import config
from linn_bench.control import SlidingModeController
from linn_bench.sim.probes import default_probes
from linn_bench.sim.recording import EpisodeRecorder
from linn_bench.sim.runner import run_tracking
cfg = config.resolve("two_joint", "pd", {"episode.duration": 600.0, "control.period": 0.001})
controller = SlidingModeController(cfg["control"], None, 0.001)
recorder = EpisodeRecorder(Path(sys.argv[1]), {"task": "two_joint"})
run_tracking("two_joint", cfg, controller, 0, probes=default_probes(controller, recorder=recorder))
"""


@pytest.mark.slow
def test_a_killed_tracking_run_leaves_a_readable_file_of_whole_seconds(tmp_path: Path):
    path = tmp_path / "episode.mcap"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_RUN, str(path)], env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 240
        tmp = None
        while time.monotonic() < deadline:
            temps = list(tmp_path.glob(".episode.mcap.*"))
            if temps and temps[0].stat().st_size > 150_000:  # a few seconds of 1 ms rows
                tmp = temps[0]
                break
            assert proc.poll() is None, "the run ended before it could be killed"
            time.sleep(0.2)
        assert tmp is not None, "the run wrote too little in time"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    with pytest.warns(UserWarning, match="truncated"):
        ep = read_episode(tmp)
    for topic in ("/joint_state", "/command", "/sliding", "/model"):
        t = ep.channel(topic)["t"]
        assert len(t) >= 1000 and len(t) % 1000 == 0  # whole simulated seconds, nothing torn
        assert np.allclose(t, np.arange(len(t)) * 0.001, atol=1e-9)
    assert np.all(np.isfinite(ep.channel("/joint_state")["q"]))


def test_dictionary_features_into_equal_numpy_features_also_at_non_finite_angles():
    from linn_bench.models import features as feat

    rng = np.random.default_rng(5)
    states = [rng.normal(size=3) * 3 for _ in range(200)] + [np.array([0.1, np.inf, 0.2]), np.array([0.0, 0.3, -np.inf]),
                                                           np.array([np.nan, np.nan, 1.0])]
    d = feat.dims("dictionary", 3)
    out = {p: np.empty(d[p]) for p in d}
    out["_trig"] = np.empty(5)
    with np.errstate(invalid="ignore"):
        for q in states:
            qd = rng.normal(size=3)
            feat.numpy_features_into("dictionary", q, qd, out)
            want = feat.numpy_features("dictionary", q, qd)
            for p in feat.PARTS:
                assert np.array_equal(out[p], want[p], equal_nan=True), p
