"""Why a method tracks some joint worse than ``pd`` (no model at all): the causes, as data.

:data:`CAUSES` maps a cause id to its :class:`Cause` (a short title and the text with the measurement
behind it); :data:`WORSE_THAN_PD` maps a ``(task, method)`` to the id of the cause that explains its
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
    "black-box network cannot tell a torque's dependence on q₁ from its dependence on q₂, q₃. The loop's "
    "reference lies off that curve (q₃ − 1.08 q₂ is 0.24–0.30 rad from the data's; in (q₂, q₃), which "
    "the yaw torque depends on, every reference point is ≥ 0.17 rad from every training sample, with "
    "either preset), where the networks extrapolate. Along the loop's reference (seed 0) "
    "LNN's yaw torque (500 epochs, test nMSE [2.8e-4, 9.7e-6, 5.5e-6]) is off by 0.87 N m RMS where the "
    "true yaw torque is 0.28 N m RMS; 0.91 N m of it is a spurious gravity torque Ĝ₁ (mean 0.66, "
    "max 1.6 N m) on the vertical yaw axis, whose true G₁ is 0; its H q̈ and Coriolis errors are 0.05 "
    "and 0.09 N m, and along the training data its yaw error is 0.02 N m. Joint 1 has the smallest "
    "gains (K_v = 5, Λ = 5). Friction (0.02 N m) and the robust term (ε_N = 0.01 N m) are far smaller. "
    "DeLaN's (test nMSE [3.5e-3, 1.3e-4, 9.7e-5]) is off by 1.82 N m RMS, 1.73 of it Ĝ₁ (max 3.7 N m), "
    "H q̈ 0.09 and Coriolis 0.03 N m. With the `identifiable` preset DeLaN still tracks joint 1 worse than "
    "pd (0.062 rad against pd's 0.014, 10 s, seed 0; yaw error 1.73 N m RMS, 1.66 of it Ĝ₁): its dither "
    "moves q by only ≈ 0.01 rad. "
    "The LINN models are linear in eq. (21)'s physical features and extrapolate; networks do not. "
    "Both presets leave these configurations uncovered; data that excite the joints independently "
    "are the fix (details: README, \"Baselines in the loop\")."
)

CAUSES: dict[str, Cause] = {
    "three-joint-off-curve": Cause("three_joint: training data on one curve, the reference off it",
                                   _THREE_JOINT_OFF_CURVE),
}

WORSE_THAN_PD: dict[tuple[str, str], str] = {
    ("three_joint", "delan"): "three-joint-off-curve",
    ("three_joint", "lnn"): "three-joint-off-curve",
}
