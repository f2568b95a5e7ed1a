"""Why a method tracks some joint worse than ``pd`` (no model at all): the causes, as data.

:data:`CAUSES` maps a cause id to its :class:`Cause` (a short title and the text with the measurement
behind it); :data:`WORSE_THAN_PD` maps a ``(task, method)`` to the ids of the causes that explain its
row. :mod:`linn_bench.reports.causes` writes each cause once, in the leaderboard's "Causes" section,
and links every row it explains to it. A cause with ``measured = False`` is not an explanation: its
text says what was measured and tried. Details of the three_joint cause: docs/baselines.md,
"Baselines in the loop".
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Cause:
    """One cause of tracking worse than pd.

    Attributes:
        title: a few words, the link text of the rows it explains.
        text: what was measured (and how), in a paragraph.
        measured: False when no cause is established yet and ``text`` says what was measured and tried.
    """

    title: str
    text: str
    measured: bool = True


_THREE_JOINT_OFF_CURVE = (
    "The three_joint training data move the three joints in phase along one curve (five closed-loop "
    "periods of in-phase sinusoids: pairwise correlations of q ≥ 0.9998 in `paper`, ≥ 0.9995 in "
    "`identifiable`; q₃ is an affine function of q₂ to within 0.002 rad, 0.010 with the dither), so a "
    "model whose torques are a network of q cannot tell a torque's dependence on q₁ from its dependence "
    "on q₂, q₃. The loop's reference lies off that curve (q₃ − 1.08 q₂ is 0.24–0.30 rad from the data's; "
    "in (q₂, q₃), which the yaw torque depends on, every reference point is ≥ 0.17 rad from every "
    "training sample, with either preset), where the networks extrapolate. Measured along the loop's "
    "reference (seed 0, the trained model's inverse dynamics against the true plant's, 20 s), the yaw "
    "torque error is 0.87 N m RMS for LNN (500 epochs, test nMSE [2.8e-4, 9.7e-6, 5.5e-6]), 1.82 for DeLaN "
    "(test nMSE [3.5e-3, 1.3e-4, 9.7e-5]), 0.67 for ffnn, 0.33 for linn-convex and 0.31 for linn-mlp, "
    "where the true yaw torque is 0.28 N m RMS; along the training data the same models err by 0.02, "
    "0.008, 0.12, 0.09 and 0.04 N m. LNN's is a spurious gravity torque Ĝ₁ (0.91 N m RMS, mean 0.66, "
    "max 1.6 N m) on the vertical yaw axis, whose true G₁ is 0; its H q̈ and Coriolis errors are 0.05 "
    "and 0.09 N m. DeLaN's is 1.73 N m of Ĝ₁ (max 3.7 N m), H q̈ 0.09 and Coriolis 0.03 N m. Of the "
    "other three, 0.49 (ffnn), 0.39 (linn-convex) and 0.17 N m (linn-mlp) are the position and velocity "
    "part, 0.23, 0.20 and 0.21 N m the inertia part. Joint 1 has the smallest gains (K_v = 5, Λ = 5), so "
    "a torque error d costs about d / (K_v Λ) rad there. Friction (0.02 N m) and the robust term (ε_N = "
    "0.01 N m) are far smaller. With the `identifiable` preset DeLaN still tracks joint 1 worse than pd "
    "(0.062 rad against pd's 0.014, 10 s, seed 0; yaw error 1.73 N m RMS, 1.66 of it Ĝ₁): its dither "
    "moves q by only ≈ 0.01 rad. linn, linear in eq. (21)'s physical features, extrapolates (it tracks "
    "the yaw joint to about 0.004 rad from the same data); networks do not, and linn-mlp's and "
    "linn-convex's online adaptation (of their last layer only) does not undo it. Both presets leave "
    "these configurations uncovered; data that excite the joints independently are the fix (details: "
    "docs/baselines.md, \"Baselines in the loop\")."
)

_MENAGERIE_OFF_LINE = (
    "The Menagerie arms' data preset is five PD-tracked trajectories home − A cos(2πt/T) with every joint "
    "at the same period T (`tasks.arm.tracking_preset`), so its samples lie near one line through `home` in "
    "joint space: the pairwise correlations of q are ≥ 0.996 (ur5e), ≥ 0.984 (panda) and ≥ 0.986 "
    "(iiwa14), and the first principal direction holds 99.8, 99.3 and 99.4 % of their variance. The "
    "tracking reference moves each joint at its own period and leaves that line: its states lie a median "
    "0.73, 0.74 and 0.72 rad (at most 0.95–0.98 rad) from the nearest training sample, where the test "
    "trajectory's lie 0.025, 0.044 and 0.038 rad (seed 0; `tests/test_leaderboard_causes.py` checks these "
    "facts). The LINN models, fitted there to a test nMSE of about 1e-4, err along the reference by a "
    "median over joints of 21, 16 and 15 times their error on the test data (linn's least-squares model, "
    "which linn-offline runs as it is) and 96, 81 and 57 times (linn-aug). The joints that go worse than "
    "pd are those with small torques along the reference, where pd's error is small too: the base yaw "
    "(joint 1: 0.18, 0.35 and 0.55 N m RMS, against 19–56 N m on joint 2) and the wrists (0.02–1.4 N m). "
    "With the same gains an offline model tracks a joint worse than no model roughly where its torque error "
    "exceeds the torque itself: on ur5e linn's model errs by 1.1 and 2.8 times the torque on joints 1 and "
    "5, the two linn-offline tracks worse than pd; on panda and iiwa14 linn-offline loses joint 1 with an "
    "error of 0.43 and 0.35 times its torque (the joints are coupled through the inertia, so the per-joint "
    "reading is a rule of thumb). Tried: the same models with the "
    "reference moved onto the data's line (`--set reference.omega=[0.5236, …]`, every joint at the test "
    "trajectory's period, 12 s; seed 0, 20 s) track every joint better than pd on all three arms, "
    "linn-offline at most 0.38 and linn-aug at most 0.15 times pd's final RMSE there. For lnn and delan it "
    "is part of the cause (the next one: their fit, then this). Data that move the joints independently "
    "are the fix (issue 23)."
)

_MENAGERIE_SHORT_TRAINING = (
    "On the Menagerie arms lnn and delan train for 30 epochs (lnn: lr 1e-3 for 10 epochs, then 1e-4 and "
    "1e-5; delan: lr 1e-3, no schedule), against 500–600 on the paper arms, to keep a 7-joint run in "
    "minutes (`[<arm>.train]` in `linn_bench/hyperparams/lnn.toml` and `delan.toml`). Their fit is poor "
    "on their own test data: the joint mean of the test nMSE is 0.032, 0.089 and 0.043 (LNN; ur5e, panda, "
    "iiwa14, seed 0) and 0.34, 0.50 and 0.61 (DeLaN; 1 is a constant predictor), against at most 0.015 "
    "and 0.043 on the paper arms. DeLaN's torque error along the reference is no larger than on its test "
    "data (median ratio over joints 0.5–0.7; almost all of it Ĝ), LNN's 1.2–3.5 times larger: the fit, "
    "more than the data's coverage. The joints they track worse than pd have small torques along the "
    "reference (joint 1: 0.18–0.55 N m RMS; the wrists: 0.02–1.4 N m) where a model that errs by more than "
    "the torque itself loses to no model: LNN's error along the reference exceeds the torque on joints "
    "1, 5, 6 (ur5e), 1, 7 (panda) and 1, 6, 7 (iiwa14), DeLaN's on 1, 5, 6, on 1, 7 and on 1, 7: 15 of "
    "the 18 joints these six rows track worse than pd, and no joint they track better. Tried: with the "
    "reference moved onto the data's line (`--set reference.omega=[0.5236, …]`, seed 0, 20 s), where the "
    "LINN models beat pd on every joint, both still track joints 1, 5, 6 (ur5e) and 1, 7 (panda, iiwa14) "
    "worse than pd, so coverage alone does not explain these rows. Tried: 10 times the epochs "
    "(`--set train.epochs=300`, panda, seed 0; the runs took 141 and 82 s of CPU, training included, on a "
    "loaded machine). LNN's test nMSE falls from 0.089 to 0.0020 (joint mean) and its torque error along "
    "the reference from [0.76, 4.3, 2.0, 1.4, 0.25, 0.20, 0.43] to [0.28, 2.1, 0.91, 1.2, 0.21, 0.25, "
    "0.071] N m RMS; it then tracks every joint but joint 1 better than pd (final RMSE [0.019, 0.028, "
    "0.058, 0.030, 0.0092, 0.015, 0.0030] rad against pd's [0.016, 0.31, 0.11, 0.34, 0.030, 0.042, "
    "0.0047]), its joint-1 error being 0.80 times the torque there. DeLaN's test nMSE falls from 0.50 to "
    "0.022, but its error along the reference barely moves ([0.48, 8.6, 1.9, 4.0, 0.32, 0.47, 0.28] → "
    "[0.50, 4.4, 1.3, 3.6, 0.33, 0.56, 0.32] N m RMS, now 0.7–4.6 times its error on the test data: the "
    "data's coverage, the cause above), and it still tracks joints 1 and 7 worse than pd (0.021 and "
    "0.018 rad). So the epoch budget explains most of LNN's rows; what is left of DeLaN's is the coverage."
)

CAUSES: dict[str, Cause] = {
    "three-joint-off-curve": Cause("three_joint: training data on one curve, the reference off it, networks "
                                   "extrapolate", _THREE_JOINT_OFF_CURVE),
    "menagerie-off-line": Cause("Menagerie arms: training data on one line in joint space, the reference off it",
                                _MENAGERIE_OFF_LINE),
    "menagerie-short-training": Cause("Menagerie arms: LNN and DeLaN fitted poorly in 30 epochs, and err by more "
                                      "than the small joints' torques", _MENAGERIE_SHORT_TRAINING),
}

_OFF_LINE, _SHORT = ("menagerie-off-line",), ("menagerie-short-training",)

WORSE_THAN_PD: dict[tuple[str, str], tuple[str, ...]] = {
    **{("three_joint", m): ("three-joint-off-curve",) for m in ("delan", "lnn", "linn-mlp", "linn-convex", "ffnn")},
    **{(arm, m): _OFF_LINE for arm in ("ur5e", "panda", "iiwa14") for m in ("linn", "linn-aug", "linn-offline")},
    **{(arm, m): _SHORT + _OFF_LINE for arm in ("ur5e", "panda", "iiwa14") for m in ("lnn", "delan")},
}
