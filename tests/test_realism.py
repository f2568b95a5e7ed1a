"""A real arm's sensors, actuators and disturbances (issue 24): each option against an independent
computation (the true trajectory, MuJoCo's own applied torque, closed forms of the MJCF's figures).

The episodes are short and use stand-in controllers where the controller does not matter: an open-loop
one (a fixed, state-independent command sequence), so that two runs of one plant can be compared
step by step.
"""

from __future__ import annotations

import numpy as np
import pytest

import tasks
from linn_bench.control.smc import SlidingModeController, StepInfo
from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.methods import builtin
from linn_bench.methods.protocol import ControllerContext
from linn_bench.metrics.episode import episode_metrics
from linn_bench.models.linn import build as build_linn
from linn_bench.sim.runner import run_tracking

TWO_JOINT_LIMITS = np.array([510.0, 710.0])  # ctrlrange of assets/mjcf/two_joint.xml


class OpenLoop:
    """A controller whose command at step ``k`` is ``u[k]``, whatever the state."""

    def __init__(self, u: np.ndarray, dt: float, Lambda=(5.0, 5.0)):
        self.u, self.dt, self.k = np.asarray(u, dtype=float), dt, 0
        self.Lambda = np.asarray(Lambda, dtype=float)
        self.adapted = 0

    def compute(self, q, qd, q_ref, qd_ref, qdd_ref) -> StepInfo:
        e, de = q_ref - q, qd_ref - qd
        s = de + self.Lambda * e
        tau = self.u[self.k].copy()
        self.k += 1
        zero = np.zeros_like(q)
        return StepInfo(e, de, s, zero, zero, zero, tau, None)

    def adapt(self) -> None:
        self.adapted += 1


class QfrcReader:
    """A probe that keeps MuJoCo's ``qfrc_actuator`` at every step's hook: the torque of the step before."""

    def begin(self, env, log, controller) -> None:
        self.qfrc, self.rows = env.physics.data.ptr.qfrc_actuator, []

    def step(self, k: int) -> None:
        self.rows.append(self.qfrc.copy())

    def chunk(self, log, a, b) -> None:
        pass


def _cfg(method: str = "pd", duration: float = 1.0, **sets):
    return config.resolve("two_joint", method, {"episode.duration": duration, **sets})


def _pd(cfg: dict):
    return builtin.sliding_mode(ControllerContext("two_joint", cfg, None, None))


def _commands(steps: int, seed: int = 3) -> np.ndarray:
    """A smooth open-loop torque sequence well inside the limits, the arm's gravity roughly held."""
    t = np.arange(steps) * 1e-3
    rng = np.random.default_rng(seed)
    return np.stack([55.0 + 10 * np.sin(7 * t) + rng.normal(0, 3, steps),
                     8.0 + 2 * np.cos(5 * t) + rng.normal(0, 1, steps)], axis=1)


def test_noise_is_the_same_for_the_same_seed_and_differs_across_seeds():
    sigma = [2e-3, 5e-4]
    cfg = _cfg(duration=5.0, **{"sensor.noise_q": sigma, "sensor.noise_qd": 0.01})
    a, b, c = (run_tracking("two_joint", cfg, _pd(cfg), seed) for seed in (0, 0, 1))
    np.testing.assert_array_equal(a.q_meas, b.q_meas)
    np.testing.assert_array_equal(a.q, b.q)
    na, nc = a.q_meas - a.q, c.q_meas - c.q
    assert not np.allclose(na, nc)
    for noise in (na, nc):  # Gaussian of the stated std. dev. on each joint (500 samples: within 15 %)
        np.testing.assert_allclose(noise.std(axis=0), sigma, rtol=0.15)
        assert np.all(np.abs(noise.mean(axis=0)) < 4 * np.asarray(sigma) / np.sqrt(len(noise)))
    np.testing.assert_allclose((a.qd_meas - a.qd).std(axis=0), 0.01, rtol=0.15)


def test_an_actuator_delay_shifts_the_applied_torque_by_exactly_k_physics_steps():
    k, steps = 7, 400
    u = _commands(steps)
    cfg0 = _cfg(duration=0.4, **{"control.period": 0.001})
    cfgk = _cfg(duration=0.4, **{"control.period": 0.001, "plant.actuator_delay_steps": k})
    read0, readk = QfrcReader(), QfrcReader()
    plain = run_tracking("two_joint", cfg0, OpenLoop(u, 0.001), 0, probes=[read0])
    delayed = run_tracking("two_joint", cfgk, OpenLoop(u, 0.001), 0, probes=[readk])
    got0, gotk = np.array(read0.rows[1:]), np.array(readk.rows[1:])  # MuJoCo's torque of steps 0 .. T-2
    np.testing.assert_array_equal(gotk[k:], got0[:-k])
    np.testing.assert_array_equal(gotk[:k], 0.0)
    np.testing.assert_array_equal(delayed.tau_applied[:-1], gotk)  # the log holds what MuJoCo applied
    # the delayed arm moves as the undelayed one under the command sequence shifted by k steps
    shifted = np.concatenate([np.zeros((k, 2)), u[:-k]])
    again = run_tracking("two_joint", cfg0, OpenLoop(shifted, 0.001), 0, probes=[])
    np.testing.assert_array_equal(delayed.q, again.q)
    assert not np.array_equal(delayed.q, plain.q)


def test_an_actuator_delay_within_a_control_step_is_exact_at_the_physics_step():
    """At a 10 ms period a delay of 3 physics steps: the arm moves as under 1 ms commands that hold each
    10 ms command and start 3 ms late; the log's row is the mean torque of its 10 physics steps."""
    u = _commands(50)
    cfg = _cfg(duration=0.5, **{"plant.actuator_delay_steps": 3})
    delayed = run_tracking("two_joint", cfg, OpenLoop(u, 0.01), 0, probes=[])
    held = np.concatenate([np.zeros((3, 2)), np.repeat(u, 10, axis=0)[:-3]])
    fine = run_tracking("two_joint", _cfg(duration=0.5, **{"control.period": 0.001}), OpenLoop(held, 0.001), 0,
                        probes=[])
    np.testing.assert_array_equal(delayed.q_next, fine.q_next[9::10])
    np.testing.assert_allclose(delayed.tau_applied, held.reshape(50, 10, 2).mean(axis=1), rtol=1e-14, atol=1e-12)


def test_a_sensor_delay_reads_the_state_of_k_physics_steps_ago():
    cfg = _cfg(duration=0.3, **{"control.period": 0.001, "sensor.delay_steps": 4})
    log = run_tracking("two_joint", cfg, _pd(cfg), 0, probes=[])
    np.testing.assert_array_equal(log.q_meas[4:], log.q[:-4])
    np.testing.assert_array_equal(log.qd_meas[4:], log.qd[:-4])
    np.testing.assert_array_equal(log.q_meas[:4], np.broadcast_to(cfg["initial"]["q"], (4, 2)))  # at rest before 0
    cfg10 = _cfg(duration=0.3, **{"sensor.delay_steps": 20})  # 10 ms period: two control steps
    log10 = run_tracking("two_joint", cfg10, _pd(cfg10), 0, probes=[])
    np.testing.assert_array_equal(log10.q_meas[2:], log10.q[:-2])


def test_quantisation_steps_are_the_stated_resolution():
    r = 2 * np.pi / 4096  # a 12-bit encoder on joint 1; joint 2 read exactly
    cfg = _cfg(duration=2.0, **{"sensor.resolution_q": [r, 0.0]})
    log = run_tracking("two_joint", cfg, _pd(cfg), 0, probes=[])
    counts = log.q_meas[:, 0] / r
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(np.abs(log.q_meas[:, 0] - log.q[:, 0]) <= r / 2 + 1e-12)
    steps = np.diff(log.q_meas[:, 0])
    moved = steps[steps != 0]
    assert moved.size and np.allclose(moved / r, np.round(moved / r), atol=1e-6)
    assert np.min(np.abs(moved)) >= r * (1 - 1e-9)
    np.testing.assert_array_equal(log.q_meas[:, 1], log.q[:, 1])


def test_qd_from_the_difference_of_the_measured_q_and_its_filter():
    T, tau = 0.01, 0.05
    cfg = _cfg(duration=1.0, **{"sensor.qd_from": "difference", "sensor.noise_q": 1e-3})
    log = run_tracking("two_joint", cfg, _pd(cfg), 0, probes=[])
    np.testing.assert_allclose(log.qd_meas[1:], np.diff(log.q_meas, axis=0) / T, rtol=1e-12, atol=1e-12)
    assert np.all(log.qd_meas[0] == 0)
    filt = _cfg(duration=1.0, **{"sensor.qd_from": "difference", "sensor.noise_q": 1e-3, "sensor.qd_filter_s": tau})
    flog = run_tracking("two_joint", filt, _pd(filt), 0, probes=[])
    raw = np.concatenate([[np.zeros(2)], np.diff(flog.q_meas, axis=0) / T])
    alpha, y, want = T / (tau + T), np.zeros(2), []
    for x in raw:
        y = y + alpha * (x - y)
        want.append(y)
    np.testing.assert_allclose(flog.qd_meas, want, rtol=1e-12, atol=1e-12)


def test_a_payload_step_changes_the_mass_at_the_stated_time_and_not_before():
    class Masses:
        def begin(self, env, log, controller):
            self.model, self.seen = env.physics.model.ptr, []

        def chunk(self, log, a, b):
            self.seen.append((a, b, float(self.model.body_mass[2]), float(self.model.body_ipos[2, 0])))

    u = _commands(150)
    base = run_tracking("two_joint", _cfg(duration=1.5), OpenLoop(u, 0.01), 0, probes=[])
    probe = Masses()
    cfg = _cfg(duration=1.5, **{"plant.payload_step_kg": 1.0, "plant.payload_step_s": 0.7})
    log = run_tracking("two_joint", cfg, OpenLoop(u, 0.01), 0, probes=[probe])
    np.testing.assert_array_equal(log.q[:71], base.q[:71])  # the state at 0.7 s is the step's start
    assert not np.array_equal(log.q_next[70], base.q_next[70])
    # link 2 (1 kg, centre of mass at 0.87 m) and the 1 kg payload at its tip (1 m): 2 kg at 0.935 m
    assert probe.seen[0][:2] == (0, 70) and probe.seen[0][2:] == (1.0, 0.87)
    assert all(a >= 70 and m == 2.0 and abs(x - 0.935) < 1e-12 for a, b, m, x in probe.seen[1:])
    np.testing.assert_array_equal(log.payload_kg, np.where(np.arange(len(log.t)) < 70, 0.0, 1.0))


def test_the_metrics_of_a_noisy_run_are_of_the_true_state():
    cfg = _cfg("oracle", duration=2.0, **{"sensor.noise_q": 0.002})
    log = run_tracking("two_joint", cfg, builtin.oracle(ControllerContext("two_joint", cfg, None, None)), 0)
    true_e = log.q_ref - log.q
    np.testing.assert_array_equal(log.e, true_e)
    np.testing.assert_allclose(log.e_meas, log.q_ref - log.q_meas, rtol=0, atol=1e-15)
    m = episode_metrics(log, None, None, 0.25)
    np.testing.assert_allclose(m["tracking_rmse"], np.sqrt(np.mean(true_e ** 2, axis=0)), rtol=1e-12)
    half = len(log.t) // 2
    np.testing.assert_allclose(m["tracking_rmse_final"], np.sqrt(np.mean(true_e[half:] ** 2, axis=0)), rtol=1e-12)
    measured = np.sqrt(np.mean((log.q_ref - log.q_meas)[half:] ** 2, axis=0))
    assert np.all(measured > 1.5 * np.asarray(m["tracking_rmse_final"]))  # the noise is not in the metric
    np.testing.assert_allclose(log.s, (log.qd_ref - log.qd) + 5.0 * true_e, rtol=1e-12, atol=1e-12)


def test_a_disturbance_acts_as_the_same_torque_added_to_the_command():
    u = _commands(100)
    d = np.array([15.0, -4.0])
    cfg = _cfg(duration=1.0, **{"plant.disturbance": "step", "plant.disturbance_nm": list(d),
                                "plant.disturbance_start_s": 0.3})
    log = run_tracking("two_joint", cfg, OpenLoop(u, 0.01), 0, probes=[])
    added = u + np.where(np.arange(100)[:, None] >= 30, d, 0.0)
    same = run_tracking("two_joint", _cfg(duration=1.0), OpenLoop(added, 0.01), 0, probes=[])
    np.testing.assert_allclose(log.q, same.q, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(log.disturbance, np.where(np.arange(100)[:, None] >= 30, d, 0.0))
    np.testing.assert_array_equal(log.tau_applied, u)  # the motors' torque is the command's, apart


@pytest.mark.parametrize("kind, extra", [("impulse", {"plant.disturbance_width_s": 0.05}),
                                         ("sinusoid", {"plant.disturbance_hz": 2.0})])
def test_impulse_and_sinusoid_disturbances_are_their_closed_forms(kind, extra):
    cfg = _cfg(duration=1.0, **{"control.period": 0.001, "plant.disturbance": kind, "plant.disturbance_nm": [3.0, 1.0],
                                "plant.disturbance_start_s": 0.2, **extra})
    log = run_tracking("two_joint", cfg, _pd(cfg), 0, probes=[])
    t = np.arange(1000) * 1e-3
    on = t >= 0.2 - 1e-12
    if kind == "impulse":
        want = np.where((on & (t < 0.25 - 1e-12))[:, None], [3.0, 1.0], 0.0)
    else:
        want = np.where(on[:, None], np.sin(2 * np.pi * 2.0 * (t - 0.2))[:, None] * [3.0, 1.0], 0.0)
    np.testing.assert_allclose(log.disturbance, want, rtol=0, atol=1e-12)


def test_noise_disturbance_is_seeded():
    cfg = _cfg(duration=0.5, **{"plant.disturbance": "noise", "plant.disturbance_nm": 5.0})
    a, b, c = (run_tracking("two_joint", cfg, _pd(cfg), s, probes=[]) for s in (4, 4, 5))
    np.testing.assert_array_equal(a.disturbance, b.disturbance)
    assert not np.allclose(a.disturbance, c.disturbance)
    np.testing.assert_allclose(a.disturbance.std(), 5.0 / np.sqrt(10), rtol=0.2)  # mean of 10 physics steps


def test_a_dead_zone_wider_than_s_stops_the_update_law():
    cfg = _cfg("slotine-li", duration=0.5, **{"control.deadzone": 1e3})
    controller = builtin.slotine_li_controller(ControllerContext("two_joint", cfg, None, None))
    theta0 = controller.theta.copy()
    run_tracking("two_joint", cfg, controller, 0, probes=[])
    np.testing.assert_array_equal(controller.theta, theta0)
    cfg = _cfg("slotine-li", duration=0.5)
    moving = builtin.slotine_li_controller(ControllerContext("two_joint", cfg, None, None))
    run_tracking("two_joint", cfg, moving, 0, probes=[])
    assert not np.array_equal(moving.theta, theta0)


def test_a_controller_told_of_saturation_pauses_its_update_law_on_those_steps_only():
    u = _commands(60)
    cut = np.zeros(60, bool)
    cut[[10, 11, 40, 57]] = True
    u[cut, 0] = 600.0  # beyond joint 1's 510 N m
    cfg = _cfg("slotine-li", duration=0.6, **{"sensor.saturation_told": True})
    told = OpenLoop(u, 0.01)
    log = run_tracking("two_joint", cfg, told, 0, probes=[])
    assert log.status == "ok" and told.adapted == 60 - cut.sum()
    np.testing.assert_array_equal(log.saturated.any(axis=1), np.any(np.abs(u) > TWO_JOINT_LIMITS, axis=1))
    untold = OpenLoop(u, 0.01)
    run_tracking("two_joint", _cfg("slotine-li", duration=0.6), untold, 0, probes=[])
    assert untold.adapted == 60


def test_defaults_leave_the_configuration_and_its_hash_as_they_were():
    plain = _cfg("linn")
    explicit = _cfg("linn", **{"sensor.noise_q": 0.0, "plant.actuator_delay_steps": 0, "control.deadzone": 0.0,
                               "sensor.qd_from": "physics"})
    assert explicit == plain and "sensor" not in plain and "deadzone" not in plain["control"]
    assert paths.config_hash(explicit) == paths.config_hash(plain)
    real = _cfg("linn", **{"sensor.noise_q": 1e-3, "plant.actuator_delay_steps": 5, "plant.payload_step_kg": 1.0,
                           "plant.payload_step_s": 0.5, "control.deadzone": 0.01})
    assert real["sensor"] == {"noise_q": [1e-3, 1e-3]} and real["plant"]["actuator_delay_steps"] == 5
    assert paths.config_hash(real) != paths.config_hash(plain)
    assert paths.model_key(real) == paths.model_key(plain)  # the realism runs share the benchmark's models


@pytest.mark.parametrize("sets, words", [
    ({"sensor.noise_q": -0.1}, "sensor.noise_q must be"),
    ({"sensor.delay_steps": 1.5}, "sensor.delay_steps must be an integer"),
    ({"plant.actuator_delay_steps": 5000}, "plant.actuator_delay_steps"),
    ({"sensor.qd_from": "kalman"}, "sensor.qd_from must be one of"),
    ({"plant.disturbance": "gust"}, "plant.disturbance must be one of"),
    ({"plant.disturbance": "step"}, "needs a magnitude"),
    ({"plant.disturbance_hz": 3.0}, "there is no disturbance"),
    ({"plant.disturbance": "step", "plant.disturbance_nm": 1.0, "plant.disturbance_hz": 3.0}, "only to: sinusoid"),
    ({"plant.payload_step_s": 1.0}, "there is no payload step"),
    ({"plant.payload_step_kg": 1.0, "plant.payload_step_s": 0.005}, "whole number of control periods"),
    ({"plant.payload_step_kg": -1.0}, "payload cannot become negative"),
    ({"plant.payload_step_kg": 1.0, "plant.payload_step_s": 50.0}, "plant.payload_step_s must be"),
    ({"sensor.qd_from": "difference", "sensor.noise_qd": 0.1}, "sensor.noise_qd does not apply"),
    ({"control.deadzone": 0.1}, "control.deadzone does not apply"),
    ({"sensor.saturation_told": True}, "sensor.saturation_told does not apply"),
])
def test_settings_that_cannot_apply_are_refused(sets, words):
    with pytest.raises(UsageError, match=words):
        _cfg("pd", **sets)


def test_the_stepper_with_a_zero_external_torque_is_the_plain_one():
    envs = [tasks.load("two_joint", "track", seed=0) for _ in range(2)]
    for env in envs:
        env.reset()
    plain = tasks.common.physics_stepper(envs[0])
    zero = tasks.common.physics_stepper(envs[1], applied=np.zeros((2000, 2)))
    for tau in _commands(200):
        plain(tau)
        zero(tau)
    np.testing.assert_array_equal(envs[0].physics.data.qpos, envs[1].physics.data.qpos)
    np.testing.assert_array_equal(envs[0].physics.data.qvel, envs[1].physics.data.qvel)


@pytest.mark.parametrize("fused", [True, False])
def test_the_dead_zone_of_the_sliding_mode_controller_on_both_paths(fused):
    cfg = config.resolve("two_joint", "linn")
    model = build_linn("two_joint", 2, cfg["model"]).control_model()
    control = {**cfg["control"], "deadzone": 0.05}
    ctrl = SlidingModeController(control, model, 0.01, fused=fused)
    assert ctrl.fused == fused
    theta = model.theta.copy()
    q, qd = np.array([0.1, -0.2]), np.array([0.3, 0.1])
    inside = (q + np.array([0.004, 0.0]), qd + np.array([0.0, 0.02]), np.zeros(2))  # s = (0.02, 0.02): |s| < 0.05
    ctrl.compute(q, qd, *inside)
    ctrl.adapt()
    np.testing.assert_array_equal(model.theta, theta)
    outside = (q + np.array([0.02, 0.0]), qd, np.zeros(2))  # s = (0.1, 0)
    info = ctrl.compute(q, qd, *outside)
    assert np.linalg.norm(info.s) > 0.05
    ctrl.adapt()
    assert not np.array_equal(model.theta, theta)
