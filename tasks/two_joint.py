"""Two-joint arm of eq. (20) of the paper, in the vertical plane, with Coulomb joint friction."""

from __future__ import annotations

from dm_control.utils import containers

from linn_bench.assets import mjcf_path
from tasks import common

SUITE = containers.TaggedTasks()

N_JOINTS = 2
#: The paper's initial state x0 = [0.09, 0, -0.09, 0] (q1, qd1, q2, qd2) and reference 0.1 sin t.
DEFAULT_Q0 = (0.09, -0.09)
DEFAULT_REFERENCE = {"offset": 0.0, "amplitude": 0.1, "omega": 1.0, "phase": 0.0}


def xml_path():
    """Path of this domain's MJCF."""
    return mjcf_path("two_joint")


@SUITE.add("benchmarking")
def track(reference: dict | None = None, q0=DEFAULT_Q0, qd0=(0.0, 0.0), perturbation=None,
          duration: float | None = common.DEFAULT_DURATION, random=None,
          control_period: float = common.DEFAULT_CONTROL_PERIOD):
    """Track the paper's sinusoid (or an overridden one) from the paper's initial state."""
    return common.track_environment(xml_path(), N_JOINTS, DEFAULT_REFERENCE, reference, q0, qd0, perturbation,
                                    duration, random, control_period)


@SUITE.add("data")
def excite(q0=(0.0, 0.0), qd0=(0.0, 0.0), perturbation=None, qd_bound: float | None = None,
           duration: float | None = None, random=None, control_period: float = common.DATA_PERIOD):
    """Open-loop torque excitation, optionally restarting the arm when |qd| passes ``qd_bound``."""
    return common.excite_environment(xml_path(), N_JOINTS, q0, qd0, perturbation, qd_bound, duration, random,
                                     control_period)
