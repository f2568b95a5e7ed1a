"""Torque limits: every arm's motors are limited, the action spec states the limits, and the data
presets of two_joint and three_joint stay inside them with the documented margin (assets/mjcf/README.md)."""

from __future__ import annotations

import numpy as np
import pytest
from dm_env import specs

import tasks
from linn_bench.data import presets
from linn_bench.data.collect import collect

#: The documented margin: every limit is at least this factor above the largest |tau| measured.
MARGIN = 1.5


@pytest.mark.parametrize("domain,task", tasks.ALL_TASKS)
def test_action_spec_states_the_mjcf_torque_limits(domain, task):
    env = tasks.load(domain, task, seed=0)
    spec = env.action_spec()
    model = env.physics.model
    assert isinstance(spec, specs.BoundedArray) and spec.shape == (model.nu,) and spec.name == "tau"
    assert np.all(model.actuator_ctrllimited)
    np.testing.assert_array_equal(spec.minimum, model.actuator_ctrlrange[:, 0])
    np.testing.assert_array_equal(spec.maximum, model.actuator_ctrlrange[:, 1])
    assert np.all(np.isfinite(spec.minimum)) and np.all(spec.maximum > 0) and np.all(spec.minimum == -spec.maximum)


def test_motors_clip_to_the_limits():
    env = tasks.load("two_joint", "excite", seed=0)
    env.reset()
    hi = env.action_spec().maximum
    env.step(10 * hi)
    np.testing.assert_allclose(env.physics.data.actuator_force, hi)


def test_an_unlimited_motor_is_refused():
    env = tasks.load("two_joint", "excite", seed=0)
    env.physics.model.actuator_ctrllimited[1] = 0
    with pytest.raises(ValueError, match="motor2"):
        env.physics.torque_limits()


def test_two_joint_prbs_levels_are_inside_the_limits_with_margin():
    levels = np.asarray(presets.default_data_config("two_joint", "paper")["levels"])
    hi = tasks.load("two_joint", "excite").action_spec().maximum
    assert np.all(np.abs(levels).max(axis=1) * MARGIN <= hi)


@pytest.mark.slow
@pytest.mark.parametrize("task,preset", [(arm, preset) for arm in tasks.domain_names()
                                         for preset in presets.preset_names(arm) if (arm, preset) != ("two_joint", "paper")])
def test_data_presets_stay_inside_the_limits_with_margin(task, preset):
    data = collect(task, presets.default_data_config(task, preset), seed=0)
    hi = tasks.load(task, "excite").action_spec().maximum
    assert np.all(np.max(np.abs(data.tau), axis=0) * MARGIN <= hi)
