"""Why a baseline tracks worse than ``pd`` (no model at all), for the leaderboard's footnotes.

Keys are ``(task, method)``; :func:`linn_bench.leaderboard.worse_than_pd_notes` prints the text under
the table for every row whose final tracking RMSE exceeds ``pd``'s on some joint. Each text names the
cause and the measurement behind it (details in the README, "Baselines in the loop").
"""

from __future__ import annotations

_THREE_JOINT_OFF_CURVE = (
    "the `paper` training data move the three joints in phase along one curve (five closed-loop "
    "periods of in-phase sinusoids: q₁ is an affine function of q₂, q₃ to within 0.009 rad, pairwise "
    "correlations ≥ 0.9996), so a black-box network cannot tell a torque's dependence on q₁ from its "
    "dependence on q₂, q₃. The loop's reference lies off that curve (q₃ − 1.08 q₂ differs from the "
    "data's by up to 0.3 rad, about 25× the data's spread), where the network extrapolates. Along the "
    "loop's reference (seed 0) DeLaN's yaw torque is off by 2.6 N m RMS where the true one is 0.28 N m "
    "RMS, and 2.5 N m of it is a spurious gravity torque on the vertical yaw axis (its learned "
    "∂V/∂q₁, 0.05 N m RMS along the training data, up to 4.2 N m on the reference); its Coriolis and "
    "H q̈ errors are 0.04 and 0.11 N m. Joint 1 has the smallest gains (K_v = 5, Λ = 5). Friction "
    "(0.02 N m) and the robust term (ε_N = 0.01 N m on joint 1) are two orders of magnitude smaller. "
    "The LINN models are linear in eq. (21)'s physical features and extrapolate; networks do not. "
    "Data that excite the joints independently (beyond the paper's regime) are the fix."
)

WORSE_THAN_PD: dict[tuple[str, str], str] = {
    ("three_joint", "delan"): _THREE_JOINT_OFF_CURVE,
    ("three_joint", "lnn"): "presumably delan's cause (the same in-phase training data, a network "
                            "extrapolating off their curve); measured for delan, not separately for lnn.",
}
