"""Two-joint arm of eq. (20) of the paper, in the vertical plane, with Coulomb joint friction."""

from __future__ import annotations

import tasks.closed_form as closed_form
from tasks.arm import Arm, Preset

N_JOINTS = 2
#: The paper's initial state x0 = [0.09, 0, -0.09, 0] (q1, qd1, q2, qd2) and reference 0.1 sin t.
DEFAULT_Q0 = (0.09, -0.09)
DEFAULT_REFERENCE = {"offset": 0.0, "amplitude": 0.1, "omega": 1.0, "phase": 0.0}

PRESETS = {
    # The paper's open-loop PRBS torques (section 4.1), restarting past qd_bound.
    "paper": Preset(planner="prbs", defaults={
        "preset": "paper",
        "n_samples": 5000,
        "n_train": 4000,
        "levels": [[30.0, 50.0], [5.0, 15.0]],
        "bit_period": 0.05,
        "qd_bound": 15.0,
        "noise_std_q": 0.0,
        "noise_std_qd": 0.0,
    }),
    # Beyond the paper: PD to random set points with a PRBS dither, the whole workspace in view.
    "workspace": Preset(planner="workspace", defaults={
        "preset": "workspace",
        "n_samples": 5000,
        "n_train": 4000,
        "setpoint_range": [0.3, 0.3],
        "setpoint_period": 1.0,
        "kp": [200.0, 60.0],
        "kd": [30.0, 8.0],
        "prbs_amplitude": [10.0, 3.0],
        "bit_period": 0.05,
        "nominal_mass_scale": 0.85,
        "noise_std_q": 0.0,
        "noise_std_qd": 0.0,
    }),
}

ARM = Arm(
    name="two_joint", n_joints=N_JOINTS, mjcf="two_joint", q0=DEFAULT_Q0, reference=DEFAULT_REFERENCE,
    excite_q0=(0.0, 0.0), presets=PRESETS, closed_form=closed_form.TWO_JOINT, metric_truth="closed_form",
)
SUITE = ARM.suite()
xml_path = ARM.xml_path
