"""The numbers a claim and its figure share: each figure's title quotes the very text its claim quotes.

A claim names its figures with one of these texts beside each (the "figure" column of the claim
table), and the figure's title holds the same text (and the paper's number where there is one), so a
reader who opens the figure sees the number the verdict rests on. Every text is made here, once.
"""

from __future__ import annotations

import numpy as np

from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.horizons import by_horizon, longest_horizon
from linn_bench.reproduction.results import ms
from linn_bench.reproduction.studies import gain_best, gain_rows, v_rows
from linn_bench.reproduction.verdicts import th

TJ, TH = "two_joint", "three_joint"
FIG3 = "fig3_two_joint_E1_tracking.png"
FIG4 = "fig4_two_joint_predictions.png"
FIG4_1MS = "fig4_two_joint_predictions_1ms.png"  # E2, E3, E4 at 1 ms: the period claims 6 and 8 are judged at
FIG5 = "fig5_three_joint_tracking.png"
FIG6 = "fig6_three_joint_windows.png"
FIG_H = "fig_horizon_scan.png"
FIG_GAIN = "fig_e1_gain_frontier.png"
FIG_V = "fig_e4_v_sweep.png"
#: The Fig. 4 analogue's experiments: (label, method).
EXPERIMENTS = (("E1", "linn"), ("E2", "linn-mlp"), ("E3", "linn-aug"), ("E4", "linn-convex"))
J23 = slice(1, 3)  # joints 2 and 3 of three_joint (the paper's Fig. 6)


def tracking(c: Ctx, task: str) -> str:
    """The final-half tracking RMSE of ``linn`` on ``task`` (Fig. 3 / Fig. 5 analogues; claims 1, 10)."""
    return f"final-half RMSE {c.f('paper', task, 'linn', 'tracking_rmse_final')} rad"


def simulated(c: Ctx, method: str, period: float | None = None) -> str:
    """The simulated BFR q̇ of one two_joint experiment (its default period unless given; a Fig. 4
    analogue panel; claims 2, 6, 7, 8)."""
    return f"simulated BFR q̇ {c.f('paper', TJ, method, 'bfr_qd_window', period, ok_only=False)} %"


def one_step(c: Ctx, method: str, period: float | None = None) -> str:
    """The one-step BFR q̇ of one two_joint experiment (a Fig. 4 analogue panel)."""
    return f"one-step BFR q̇ {c.f('paper', TJ, method, 'bfr_qd_onestep_final', period, ok_only=False)} %"


def fig6(c: Ctx) -> str:
    """The simulated BFR of q̇2, q̇3 of the fine-tuned three_joint LINN along its episodes (claim 11)."""
    return f"simulated BFR q̇2 / q̇3 {c.f('paper', TH, 'linn', 'bfr_qd_window', ok_only=False, cols=J23)} %"


def fig6_one_step(c: Ctx) -> str:
    """The one-step BFR of q̇2, q̇3 of the fine-tuned three_joint LINN (claim 11's other reading)."""
    return f"one-step BFR q̇2 / q̇3 {c.f('paper', TH, 'linn', 'bfr_qd_onestep_final', ok_only=False, cols=J23)} %"


def horizon(c: Ctx, task: str, method: str, cols: slice | None = None) -> tuple[float | None, str]:
    """The longest scanned horizon at which the true model scores ≥ 99 % along ``method``'s episodes,
    and the fine-tuned model's simulated BFR q̇ there (claims 0, 2, 11 and the horizon figure)."""
    entries = c.horizons.get(f"{task}|{method}", {})
    h = longest_horizon(entries, th("oracle_min"))
    if h is None:
        return None, "—"
    final = by_horizon(entries, "final", h)
    if cols is not None and final.shape[1] >= (cols.stop or 0):
        final = final[:, cols]
    seeds = len([e for e in entries.values() if "final" in e])
    plural = "s" if seeds > 1 else ""
    return h, f"true model ≥ 99 % up to {h:g} s; the fine-tuned model there: {ms(final)} % ({seeds} seed{plural})"


def gain(c: Ctx) -> str:
    """The best point of the E1 gain study (claim 1's note and the frontier figure)."""
    best = gain_best(gain_rows(c))
    if best is None:
        return "—"
    return f"best f = {best['f']:g}, κ = {best['kappa']:g} at {c.pn(best['period'])}: final RMSE {ms(best['rmse'])} rad"


def v_means(c: Ctx, key: str) -> list[float]:
    """The joint mean of the seed means of one BFR of E4 at V = 1, 2, 4, 8 (``bfr``: simulated, ``bfr1``: one step)."""
    return [r[f"{key}_mean"] for r in v_rows(c)]


def v_sweep(c: Ctx, key: str = "bfr") -> str:
    """E4's mean BFR q̇ against V (claim 9 and the V figure)."""
    label = "simulated" if key == "bfr" else "one-step"
    means = v_means(c, key)
    if not all(np.isfinite(means)):
        return "—"
    return f"mean {label} BFR q̇ {' → '.join(f'{b:.1f}' for b in means)} % for V = " \
           f"{', '.join(str(r['V']) for r in v_rows(c))}"
