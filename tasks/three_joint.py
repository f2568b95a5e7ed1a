"""Three-joint yaw-pitch-pitch arm (after Truong et al., 2019), with Coulomb joint friction."""

from __future__ import annotations

import numpy as np
from dm_control.utils import containers

from linn_bench.assets import mjcf_path
from tasks import common

SUITE = containers.TaggedTasks()

N_JOINTS = 3
#: The paper's initial state (DESIGN §5: the three q entries of the printed x0; qd = 0).
DEFAULT_Q0 = (0.0001, 0.01, 0.05)
#: q1d = 30 + 30 sin(2 pi t / 10 - pi / 2), q2d = 20 + 20 sin(...), q3d = 40 + 20 sin(...) degrees.
DEFAULT_REFERENCE = {
    "offset": list(np.deg2rad([30.0, 20.0, 40.0])),
    "amplitude": list(np.deg2rad([30.0, 20.0, 20.0])),
    "omega": 2 * np.pi / 10.0,
    "phase": -np.pi / 2,
}


def xml_path():
    """Path of this domain's MJCF."""
    return mjcf_path("three_joint")


@SUITE.add("benchmarking")
def track(reference: dict | None = None, q0=DEFAULT_Q0, qd0=(0.0, 0.0, 0.0), perturbation=None,
          duration: float | None = common.DEFAULT_DURATION, random=None,
          control_period: float = common.DEFAULT_CONTROL_PERIOD):
    """Track the paper's reference (or an overridden one) from the paper's initial state."""
    return common.track_environment(xml_path(), N_JOINTS, DEFAULT_REFERENCE, reference, q0, qd0, perturbation,
                                    duration, random, control_period)


@SUITE.add("data")
def excite(q0=(0.0, 0.0, 0.0), qd0=(0.0, 0.0, 0.0), perturbation=None, qd_bound: float | None = None,
           duration: float | None = None, random=None, control_period: float = common.DATA_PERIOD):
    """Open-loop torque excitation, optionally restarting the arm when |qd| passes ``qd_bound``."""
    return common.excite_environment(xml_path(), N_JOINTS, q0, qd0, perturbation, qd_bound, duration, random,
                                     control_period)
