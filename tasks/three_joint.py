"""Three-joint yaw-pitch-pitch arm (after Truong et al., 2019), with Coulomb joint friction."""

from __future__ import annotations

import numpy as np

import tasks.closed_form as closed_form
from tasks.arm import GENERIC_FEATURE_SETS, Arm, Preset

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

#: Section 4.2 as printed: five closed-loop trajectories, one period each, no dither, all 5,000
#: samples for training; a sixth trajectory (T = 12 s, not a training period) is the held-out
#: closed-loop test. The offline fit is gradient descent on eq. (9) (linn.toml).
PAPER_DATA = {
    "preset": "paper",
    "periods": [5.0, 7.0, 10.0, 13.0, 15.0],
    "offset_deg": [27.5, 42.5, 50.0],
    "amplitude_deg": [27.5, 42.5, 47.0],
    "test_periods": [12.0],
    "kp": [150.0, 600.0, 300.0],
    "kd": [20.0, 60.0, 25.0],
    "nominal_mass_scale": 0.8,
    "dither_amplitude": [0.0, 0.0, 0.0],
    "bit_period": 0.05,
    "noise_std_q": 0.0,
    "noise_std_qd": 0.0,
}

PRESETS = {
    "paper": Preset(planner="tracking", split="test_periods", defaults=PAPER_DATA),
    # Beyond the paper: a PRBS dither on the same trajectories makes the dictionary model
    # identifiable, and exact least squares then recovers it (linn.toml's preset table).
    # The T = 15 s trajectory is the test part.
    "identifiable": Preset(planner="tracking", split="test_periods", defaults={
        **PAPER_DATA, "preset": "identifiable", "test_periods": [15.0], "dither_amplitude": [2.0, 10.0, 4.0]}),
}

ARM = Arm(
    name="three_joint", n_joints=N_JOINTS, mjcf="three_joint", q0=DEFAULT_Q0, reference=DEFAULT_REFERENCE,
    excite_q0=(0.0, 0.0, 0.0), presets=PRESETS, feature_sets=(*GENERIC_FEATURE_SETS, "dictionary"),
    # The identification metrics of this arm have always compared with MuJoCo's M and bias (equal to
    # the closed form to ~1e-12, tests/test_analytic.py); kept so that committed results do not move.
    closed_form=closed_form.THREE_JOINT, metric_truth="mujoco",
)
SUITE = ARM.suite()
xml_path = ARM.xml_path
