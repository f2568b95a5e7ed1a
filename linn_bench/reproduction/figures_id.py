"""The identification figures: analogues of the paper's Fig. 4 (two_joint, E1–E4) and Fig. 6 (three_joint).

Each panel draws the plant's q̇ along a recorded closed-loop episode (seed 0), the fine-tuned model's
simulated q̇ (0.25 s open-loop windows restarted from the plant's state: the paper's BFR, the one
the verdicts use) and its one-step prediction. Titles quote our BFRs as the claims do (mean ± std
over seeds) with the drawn seed's beside them, and the paper's where it gives one. The y range is
set by the episode after its start-up transient; what leaves it is shaded and its peak given.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.metrics import episode as metrics
from linn_bench.reproduction import facts
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.figbase import T_CUT, episode, final_control_model, mark_clipped, robust_limits, save, seed0
from linn_bench.sim.actuation import command_torque

TJ, TH = facts.TJ, facts.TH
LEGEND = ("plant q̇", "fine-tuned model, simulated (0.25 s windows)", "fine-tuned model, one step")


def _predictions(result: dict) -> dict[str, Any] | None:
    """The plant's q̇ and the final model's simulated and one-step q̇ along a run's episode (None without files)."""
    ep, cm = episode(result), final_control_model(result)
    if ep is None or cm is None:
        return None
    js = ep.channel("/joint_state")
    q, qd, tau, t = js["q"], js["qd"], command_torque(ep).applied, js["t"]
    dt = float((result.get("config") or {}).get("control", {}).get("period") or np.median(np.diff(t)))
    window = (result.get("config") or {}).get("episode", {}).get("sim_window_s", 0.25)
    with np.errstate(all="ignore"):
        _, qd1 = metrics.onestep_predictions(cm, q[:-1], qd[:-1], tau[:-1], dt)
        _, qdw = metrics.windowed_predictions(cm, q[:-1], qd[:-1], tau[:-1], dt, window)
    return {"t": t[1:], "plant": qd[1:], "sim": qdw, "one": qd1}


def _panel(ax: Any, p: dict[str, Any], j: int) -> None:
    """One joint's curves, the y range set after the start-up transient, the clipped parts shaded."""
    t = p["t"]
    ax.plot(t, p["plant"][:, j], color="k", linewidth=1.0)
    ax.plot(t, p["sim"][:, j], "--", color="tab:orange", linewidth=1.0)
    ax.plot(t, p["one"][:, j], ":", color="tab:blue", linewidth=1.0)
    lo, hi = robust_limits(t, p["plant"][:, j])
    mark_clipped(ax, t, [p["plant"][:, j], p["sim"][:, j], p["one"][:, j]], lo, hi, f"q̇{j + 1} (rad/s)", "rad/s")
    ax.grid(alpha=0.3)


def _legend(fig: Any) -> None:
    """One legend for the figure, below the panels (off the curves)."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="k"), Line2D([], [], color="tab:orange", linestyle="--"),
               Line2D([], [], color="tab:blue", linestyle=":")]
    fig.legend(handles, LEGEND, loc="lower center", ncol=3, fontsize="small", frameon=False)


def predictions_figure(c: Ctx, fig_dir: Path, name: str, panels: tuple[tuple[str, str, float | None], ...],
                       heading: str) -> str | None:
    """A Fig. 4 analogue: one column per two_joint experiment ``(label, method, period)``, one row per joint."""
    import matplotlib.pyplot as plt

    drawn = []
    for label, method, period in panels:
        runs = c.get("paper", TJ, method, period)
        p = _predictions(runs[min(runs)]) if runs else None
        if p is not None:
            drawn.append((label, method, period if period is not None else c.period(TJ, method), p))
    if not drawn:
        return None
    fig, axes = plt.subplots(2, len(drawn), figsize=(4.3 * len(drawn), 7.2), sharex=True, squeeze=False)
    for col, (label, method, period, p) in enumerate(drawn):
        for j in range(2):
            _panel(axes[j, col], p, j)
        axes[-1, col].set_xlabel("t (s)")
        axes[0, col].set_title(
            f"{label} {method}, {c.pn(period)}\nours: {facts.simulated(c, method, period)}\n"
            f"{facts.one_step(c, method, period)}\nseed 0 drawn: simulated "
            f"{seed0(c, TJ, method, 'bfr_qd_window', period)} %, one step "
            f"{seed0(c, TJ, method, 'bfr_qd_onestep_final', period)} %", fontsize=7)
    title = (f"{heading}: q̇ of the plant and of the fine-tuned LINNs along the closed-loop episode\n(seed 0 drawn; "
             f"BFRs: mean ± std over seeds {', '.join(map(str, c.plan.seeds))}); paper: no number (Fig. 4, "
             f"“Simulated q̂”); y range set by t ≥ {T_CUT:g} s, what leaves it is shaded red")
    fig.suptitle(title, fontsize="small")
    _legend(fig)
    fig.tight_layout(rect=(0, 0.04, 1, 0.95))
    return save(fig, fig_dir / name, title).name


def fig4(c: Ctx, fig_dir: Path) -> list[str]:
    """The Fig. 4 analogues: E1–E4 at their default periods, and E2–E4 at 1 ms (where claims 6 and 8 are judged)."""
    out = [predictions_figure(c, fig_dir, facts.FIG4, tuple((label, m, None) for label, m in facts.EXPERIMENTS),
                              "Fig. 4 analogue (each experiment at its default control period)")]
    if 0.001 in c.plan.periods:
        out.append(predictions_figure(c, fig_dir, facts.FIG4_1MS,
                                      tuple((label, m, 0.001) for label, m in facts.EXPERIMENTS[1:]),
                                      "Fig. 4 analogue at 1 ms (E2's default period; claims 6 and 8)"))
    return [x for x in out if x is not None]


def fig6(c: Ctx, fig_dir: Path) -> str | None:
    """The Fig. 6 analogue: simulated and one-step q̇2, q̇3 of the fine-tuned three_joint LINN (seed 0)."""
    import matplotlib.pyplot as plt

    runs = c.get("paper", TH, "linn")
    p = _predictions(runs[min(runs)]) if runs else None
    if p is None:
        return None
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.4), sharex=True)
    for ax, j in zip(axes, (1, 2)):
        _panel(ax, p, j)
        ax.set_title(f"q̇{j + 1}", fontsize="small")
    axes[-1].set_xlabel("t (s)")
    title = (f"Fig. 6 analogue: three_joint, the fine-tuned LINN at {c.pn(c.period(TH, 'linn'))} (seed 0 drawn)\n"
             f"ours (seeds {', '.join(map(str, c.plan.seeds))}): {facts.fig6(c)}; {facts.fig6_one_step(c)}\n"
             f"seed 0 drawn: simulated {seed0(c, TH, 'linn', 'bfr_qd_window', cols=facts.J23)} %, one step "
             f"{seed0(c, TH, 'linn', 'bfr_qd_onestep_final', cols=facts.J23)} %; paper (Fig. 6, simulated): "
             "BFR_q̇ 91.40 / 89.40 %")
    fig.suptitle(title, fontsize="small")
    _legend(fig)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    return save(fig, fig_dir / facts.FIG6, title).name
