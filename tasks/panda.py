"""Franka Emika Panda, 7 joints without the hand, torque-controlled (MJCF after MuJoCo Menagerie).

The ``track`` reference is a sinusoid per joint about the Menagerie ``home`` keyframe, each joint at
its own period, with amplitudes that keep it at least 0.2 rad inside its joint limits
(``tests/test_arms.py`` checks this); ``excite`` applies open-loop torques and restarts the arm inside
its joint limits.
"""

from __future__ import annotations

from tasks.arm import Arm, sinusoid_reference, smc_gains, tracking_preset

N_JOINTS = 7
#: The Menagerie ``home`` keyframe (rad): the initial state of both tasks.
HOME = (0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853)
DEFAULT_Q0 = HOME
#: Periods (s) of the per-joint sinusoids; phase 0, so ``q_ref(0) = HOME``.
PERIODS = [10.0, 8.0, 9.0, 7.0, 6.0, 5.0, 4.0]
AMPLITUDE = [0.5, 0.4, 0.5, 0.4, 0.5, 0.4, 0.5]
DEFAULT_REFERENCE = sinusoid_reference(HOME, AMPLITUDE, PERIODS)

ARM = Arm(
    name="panda", n_joints=N_JOINTS, mjcf="panda", q0=HOME, reference=DEFAULT_REFERENCE, excite_q0=HOME,
    presets=tracking_preset(HOME, AMPLITUDE, kp=[60.0, 200.0, 50.0, 100.0, 30.0, 30.0, 30.0],
                            kd=[6.0, 20.0, 5.0, 10.0, 3.0, 3.0, 3.0],
                            dither=[5.0, 5.0, 5.0, 5.0, 1.0, 1.0, 1.0]),
    control=smc_gains([5.0, 20.0, 5.0, 9.0, 4.0, 4.0, 4.0]),
    hyperparams_from="two_joint",
)
SUITE = ARM.suite()
xml_path = ARM.xml_path
