"""The dm-control tasks: registry, observations, references, rewards and plant perturbations."""

from __future__ import annotations

import numpy as np
import pytest

import tasks

A = np.array([2.9, 0.76, 0.87, 3.04, 0.87])


def two_joint_H(q2: float, a: np.ndarray) -> np.ndarray:
    c2 = np.cos(q2)
    return np.array([[a[0] + a[1] + 2 * a[2] * c2, a[1] + a[2] * c2], [a[1] + a[2] * c2, a[1]]])


@pytest.mark.parametrize("domain,task", tasks.ALL_TASKS)
def test_every_task_steps_at_the_control_period(domain, task):
    env = tasks.load(domain, task, seed=0)
    ts = env.reset()
    n = tasks.ALL_DOMAINS[domain].N_JOINTS
    assert ts.observation["q"].shape == (n,) and ts.observation["qd"].shape == (n,)
    ts = env.step(np.zeros(n))
    assert env.physics.data.time == pytest.approx(tasks.DEFAULT_CONTROL_PERIOD, abs=1e-12)
    if task == "track":
        for key in ("q_ref", "qd_ref", "qdd_ref"):
            assert ts.observation[key].shape == (n,)
        assert 0.0 <= ts.reward <= 1.0


@pytest.mark.parametrize("domain", tasks.domain_names())
def test_track_starts_at_the_papers_initial_state(domain):
    env = tasks.load(domain, "track")
    ts = env.reset()
    np.testing.assert_allclose(ts.observation["q"], tasks.DOMAINS[domain].DEFAULT_Q0)
    np.testing.assert_allclose(ts.observation["qd"], 0.0)


def test_two_joint_reference_is_the_papers_sinusoid():
    env = tasks.load("two_joint", "track")
    env.reset()
    for _ in range(37):
        ts = env.step(np.zeros(2))
    t = 37 * 0.01
    np.testing.assert_allclose(ts.observation["q_ref"], 0.1 * np.sin(t), atol=1e-12)
    np.testing.assert_allclose(ts.observation["qd_ref"], 0.1 * np.cos(t), atol=1e-12)
    np.testing.assert_allclose(ts.observation["qdd_ref"], -0.1 * np.sin(t), atol=1e-12)


def test_three_joint_reference_in_degrees():
    ref = tasks.SinusoidReference.build(3, **tasks.three_joint.DEFAULT_REFERENCE)
    q, _, _ = ref(5.0)  # half a period: the sinusoid's maximum
    np.testing.assert_allclose(np.rad2deg(q), [60.0, 40.0, 60.0], atol=1e-9)


def test_reference_overrides_broadcast_and_validate():
    ref = tasks.SinusoidReference.build(2, offset=0.5, amplitude=[0.1, 0.2], omega=2.0, phase=0.0)
    q, qd, qdd = ref(0.25)
    np.testing.assert_allclose(q, 0.5 + np.array([0.1, 0.2]) * np.sin(0.5))
    np.testing.assert_allclose(qdd, -4 * np.array([0.1, 0.2]) * np.sin(0.5))
    with pytest.raises(ValueError, match="reference.amplitude"):
        tasks.SinusoidReference.build(2, offset=0, amplitude=[1, 2, 3], omega=1, phase=0)


def test_tracking_reward_is_one_on_the_reference_and_falls_off():
    env = tasks.load("two_joint", "track", reference={"amplitude": 0.0}, q0=(0.0, 0.0))
    env.reset()
    assert env.task.get_reward(env.physics) == pytest.approx(1.0)
    env.physics.set_state_qqd(np.array([0.5, 0.0]), np.zeros(2))
    assert env.task.get_reward(env.physics) < 0.1


def test_payload_changes_the_mass_matrix_as_a_point_mass_at_the_tip():
    mp = 1.5
    env = tasks.load("two_joint", "track", perturbation=tasks.PlantPerturbation(payload_kg=mp))
    env.reset()
    # A point mass at the tip (l1 = 1, l2 = 1) adds mp l1^2 to a1, mp l2^2 to a2 and mp l1 l2 to a3.
    a = A + mp * np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 2)
        env.physics.set_state_qqd(q, np.zeros(2))
        np.testing.assert_allclose(env.physics.mass_matrix(), two_joint_H(q[1], a), atol=1e-9)
        g = env.physics.bias()
        expected_g2 = a[4] * 9.8 * np.cos(q[0] + q[1])
        assert g[1] == pytest.approx(expected_g2, abs=1e-9)


def test_mass_and_friction_scales():
    env = tasks.load("three_joint", "track", perturbation=tasks.PlantPerturbation(mass_scale=1.3, friction_scale=2.0))
    nominal = tasks.load("three_joint", "track")
    for e in (env, nominal):
        e.reset()
        e.physics.set_state_qqd(np.array([0.2, 0.4, -0.3]), np.zeros(3))
    np.testing.assert_allclose(env.physics.mass_matrix(), 1.3 * nominal.physics.mass_matrix(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(env.physics.bias(), 1.3 * nominal.physics.bias(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(env.physics.frictionloss(), 2.0 * nominal.physics.frictionloss())


def test_bad_perturbation_and_unknown_names():
    with pytest.raises(ValueError, match="payload_kg"):
        tasks.PlantPerturbation(payload_kg=-1.0)
    with pytest.raises(ValueError, match="choose from"):
        tasks.load("four_joint", "track")
    with pytest.raises(ValueError, match="choose from: track, excite"):
        tasks.load("two_joint", "swing")


def test_excite_restarts_when_qd_passes_its_bound():
    env = tasks.load("two_joint", "excite", seed=3, qd_bound=5.0)
    env.reset()
    restarted = False
    for _ in range(300):
        ts = env.step(np.array([60.0, 20.0]))
        if ts.observation["restarted"][0]:
            restarted = True
            np.testing.assert_allclose(ts.observation["qd"], 0.0)
            break
    assert restarted and env.task.restarts == 1


def test_track_reward_is_dm_controls_tolerance():
    from dm_control.utils import rewards

    env = tasks.load("two_joint", "track")
    env.reset()
    physics, task = env.physics, env.task
    for q in ([0.0, 0.0], [0.003, -0.002], [0.02, 0.01], [0.3, -0.5]):
        physics.set_state_qqd(np.array(q), np.zeros(2))
        q_ref, _, _ = task.reference(physics.data.time)
        err = float(np.linalg.norm(q_ref - physics.q()))
        expected = rewards.tolerance(err, bounds=(0.0, 0.01), margin=0.1)
        assert task.get_reward(physics) == pytest.approx(expected, rel=1e-12, abs=1e-15)
