"""The numbers of the two studies the claims, tables and figures share: the E1 gain study and E4 against V."""

from __future__ import annotations

from typing import Any

import numpy as np

from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.plan import V_VALUES, gain_variant, period_name
from linn_bench.reproduction.results import diverged_text, finite_mean, metric
from linn_bench.reproduction.verdicts import th

#: A gain point whose final RMSE exceeds this (rad) has lost the reference (0.1 rad amplitude): the
#: update law's discrete loop is unstable there, whatever the runner's status says.
LOST = th("lost")


def gain_rows(c: Ctx) -> list[dict[str, Any]]:
    """One row per gain point and period: RMSE, chattering (per step and per second), BFR, divergence."""
    out = []
    for period, grid in c.plan.gain_grid.items():
        for f, kappa, leak in grid:
            d = c.res.get(gain_variant(f, kappa, leak, period), "two_joint", "linn")
            if not d:
                continue
            rm = metric(d, "tracking_rmse_final")
            ch = metric(d, "chattering")
            bw = metric(d, "bfr_qd_window")
            rmse_mean = finite_mean(rm)
            out.append({"period": period, "f": f, "kappa": kappa, "leak": leak, "runs": d, "rmse": rm, "chat": ch,
                        "chat_rate": ch / period, "bfr": bw, "div": diverged_text(d), "rmse_mean": rmse_mean,
                        "chat_mean": finite_mean(ch), "chat_rate_mean": finite_mean(ch) / period,
                        "lost": bool(np.isfinite(rmse_mean) and rmse_mean > LOST),
                        "paper": (f, kappa, leak, period) == (1.0, 0.1, "zero", c.period("two_joint", "linn"))})
    return out


def gain_best(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The gain point with the lowest mean final RMSE among those that track on every seed."""
    ok = [r for r in rows if r["div"].startswith("0/") and not r["lost"] and np.isfinite(r["rmse_mean"])]
    return min(ok, key=lambda r: r["rmse_mean"]) if ok else None


def v_rows(c: Ctx) -> list[dict[str, Any]]:
    """E4 at V = 1, 2, 4, 8 (V = 4: the paper run), at E4's default period."""
    pV = c.period("two_joint", "linn-convex")
    out = []
    for V in V_VALUES:
        d = (c.get("paper", "two_joint", "linn-convex", pV) if V == 4
             else c.res.get(f"V{V}-{period_name(pV)}", "two_joint", "linn-convex"))
        b, r = metric(d, "bfr_qd_window"), metric(d, "tracking_rmse_final")
        b1 = metric(d, "bfr_qd_onestep_final")
        out.append({"V": V, "runs": d, "bfr": b, "rmse": r, "bfr1": b1, "bfr_mean": finite_mean(b), "rmse_mean": finite_mean(r),
                    "bfr1_mean": finite_mean(b1), "div": diverged_text(d) if d else "not run", "n": len(d)})
    return out
