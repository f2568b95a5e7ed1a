"""dm_env's own conformance suite (``dm_env.test_utils.EnvironmentTestMixin``) on every registered task.

One test class per (domain, task) of ``tasks.ALL_TASKS``, each running the mixin's 16 checks. The
episodes are cut to 0.2 s (20 control steps) and the action sequence runs 50 random actions drawn
uniformly from the action spec (the torque limits), so that every class also crosses the end of an
episode (LAST, then FIRST) as the mixin recommends.
"""

from __future__ import annotations

import numpy as np
from absl.testing import absltest
from dm_env import test_utils

import tasks

EPISODE_S = 0.2
N_ACTIONS = 50


def _make_case(domain: str, task: str) -> type:
    class Case(test_utils.EnvironmentTestMixin, absltest.TestCase):
        def make_object_under_test(self):
            return tasks.load(domain, task, seed=0, duration=EPISODE_S)

        def make_action_sequence(self):
            spec = self.environment.action_spec()
            rng = np.random.default_rng(0)
            for _ in range(N_ACTIONS):
                yield rng.uniform(spec.minimum, spec.maximum).astype(spec.dtype)

    Case.__name__ = Case.__qualname__ = f"Test_{domain}_{task}"
    return Case


for _domain, _task in tasks.ALL_TASKS:
    _case = _make_case(_domain, _task)
    globals()[_case.__name__] = _case
del _case, _domain, _task


def test_every_registered_task_has_a_conformance_class():
    names = {f"Test_{d}_{t}" for d, t in tasks.ALL_TASKS}
    assert names <= set(globals()) and len(names) == 2 * len(tasks.ALL_DOMAINS)
