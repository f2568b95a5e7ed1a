"""Universal Robots UR5e, 6 joints, torque-controlled (MJCF after MuJoCo Menagerie).

The ``track`` reference is a sinusoid per joint about the Menagerie ``home`` keyframe, each joint at
its own period, with amplitudes that keep it at least 0.2 rad inside its joint limits
(``tests/test_arms.py`` checks this); ``excite`` applies open-loop torques and restarts the arm inside
its joint limits.
"""

from __future__ import annotations

import numpy as np
from dm_control.utils import containers

from linn_bench.assets import mjcf_path
from tasks import common

SUITE = containers.TaggedTasks()

N_JOINTS = 6
#: The Menagerie ``home`` keyframe (rad): the initial state of both tasks.
HOME = (-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)
DEFAULT_Q0 = HOME
#: Periods (s) of the per-joint sinusoids; phase 0, so ``q_ref(0) = HOME``.
PERIODS = [10.0, 8.0, 9.0, 7.0, 6.0, 5.0]
DEFAULT_REFERENCE = {
    "offset": list(HOME),
    "amplitude": [0.5, 0.4, 0.4, 0.5, 0.5, 0.5],
    "omega": list(2 * np.pi / np.asarray(PERIODS)),
    "phase": 0.0,
}


def xml_path():
    """Path of this domain's MJCF."""
    return mjcf_path("ur5e")


@SUITE.add("benchmarking")
def track(reference: dict | None = None, q0=DEFAULT_Q0, qd0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), perturbation=None,
          duration: float | None = common.DEFAULT_DURATION, random=None,
          control_period: float = common.DEFAULT_CONTROL_PERIOD):
    """Track the default reference (or an overridden one) from ``q0``."""
    return common.track_environment(xml_path(), N_JOINTS, DEFAULT_REFERENCE, reference, q0, qd0, perturbation,
                                    duration, random)


@SUITE.add("data")
def excite(q0=DEFAULT_Q0, qd0=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), perturbation=None, qd_bound: float | None = None,
           duration: float | None = None, random=None, control_period: float = common.DATA_PERIOD):
    """Open-loop torque excitation, restarting inside the joint limits when |qd| passes ``qd_bound``."""
    return common.excite_environment(xml_path(), N_JOINTS, q0, qd0, perturbation, qd_bound, duration, random,
                                     control_period)
