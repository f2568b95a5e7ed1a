"""The report's figures: analogues of the paper's Fig. 3–6, the horizon scan, the E1 gain frontier and E4
against V.

Every title quotes the number its claim quotes (:mod:`linn_bench.reproduction.facts`) and the
paper's where there is one; legends sit off the curves; the y range of a time series is set by the
episode after its start-up transient, and what leaves it is shaded and its peak given
(:mod:`linn_bench.reproduction.figbase`). The identification figures are in
:mod:`linn_bench.reproduction.figures_id`.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import Any

import numpy as np

import tasks
from linn_bench.reproduction import facts
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.figbase import episode, mark_clipped, robust_limits, save, seed0
from linn_bench.reproduction.figures_id import fig4, fig6
from linn_bench.reproduction.horizons import HORIZONS_S, by_horizon, longest_horizon
from linn_bench.reproduction.plan import Plan
from linn_bench.reproduction.results import Results, finite_mean, train_json_metric
from linn_bench.reproduction.studies import gain_rows, v_rows
from linn_bench.reproduction.verdicts import th
from linn_bench.sim.actuation import command_torque

TJ, TH = facts.TJ, facts.TH
#: Each figure's file name and its caption in the report's list of figures.
FIGURE_CAPTIONS = {
    facts.FIG3: "Fig. 3 analogue, E1 tracking and control inputs (seed 0)",
    facts.FIG4: "Fig. 4 analogue, the plant's q̇ and the fine-tuned E1–E4 models' simulated and one-step q̇ (seed 0)",
    facts.FIG4_1MS: "Fig. 4 analogue at 1 ms, E2–E4 (the period claims 6 and 8 are judged at; seed 0)",
    facts.FIG5: "Fig. 5 analogue, three_joint tracking and control inputs (seed 0)",
    facts.FIG6: ("Fig. 6 analogue, the plant's q̇2, q̇3 and the fine-tuned three_joint LINN's simulated and one-step q̇ "
                 "(seed 0)"),
    facts.FIG_H: "the simulated BFR against the horizon, of the true model and the fine-tuned models",
    facts.FIG_GAIN: "E1 gain study: final tracking RMSE against torque chattering, the frontier and the oracle",
    facts.FIG_V: "E4 against V: simulated and one-step BFR of the final model, and tracking RMSE",
}


def torque_limits(task: str) -> np.ndarray:
    """The arm's stated torque limits (N m, the MJCF's ``ctrlrange``; symmetric on these arms)."""
    lo, hi = tasks.load(task, "track").physics.torque_limits()
    return np.maximum(np.abs(lo), np.abs(hi))


def burst_note(c: Ctx, task: str, ep: Any, spans: list[tuple[float, float]]) -> str:
    """When the clipped torque bursts of a run happen, what drives them, and the arm's torque limits."""
    cmd = command_torque(ep)
    model, sliding = ep.channel("/model"), ep.channel("/sliding")
    t = cmd.t
    inside = np.zeros(len(t), bool)
    for a, b in spans:
        inside |= (t >= a) & (t <= b)
    limits = torque_limits(task)
    saturated = 0.0 if cmd.saturated is None else float(np.mean(cmd.saturated))
    if not inside.any():
        return (f"no torque burst; the arm's torque limits {' / '.join(f'{x:g}' for x in limits)} N m, "
                f"{100 * saturated:.2g} % of the steps saturated")
    cfg = (c.get("paper", task, "linn").get(min(c.get("paper", task, "linn"))) or {}).get("config", {})
    kv = np.asarray(cfg.get("control", {}).get("Kv", [np.nan]), dtype=float)
    kvs = np.nanmax(np.abs(sliding["s"][inside]) * kv, axis=0)
    h_err = finite_mean(train_json_metric(c.get("paper", task, "linn"), task, "linn", "metrics", "H_rel_err"))
    peak = np.nanmax(np.abs(cmd.applied[inside]), axis=0)
    when = ", ".join(f"{a:.2f}–{b:.2f} s" for a, b in spans)
    p_hat_peak, p_peak = np.nanmax(np.abs(model["p_hat"][inside])), np.nanmax(np.abs(model["p"][inside]))
    if not p_hat_peak > 2 * p_peak:  # the model's term is not what drives them: a transient or spikes
        return (f"the start-up transient and short torque spikes at t = {when} are clipped (shaded red); peak |τ| "
                f"{' / '.join(f'{x:.0f}' for x in peak)} N m, within the arm's stated torque limits "
                f"{' / '.join(f'{x:g}' for x in limits)} N m ({100 * saturated:.2g} % of the steps saturated)")
    return (f"torque bursts at t = {when} (shaded red, clipped): oscillations of the closed loop in which the model term p̂ "
            f"reaches {' / '.join(f'{x:.0f}' for x in np.nanmax(np.abs(model['p_hat'][inside]), axis=0))} N m while the "
            f"true p stays within {' / '.join(f'{x:.0f}' for x in np.nanmax(np.abs(model['p'][inside]), axis=0))} N m: "
            f"p̂ = Ĥ(q̈d + Λė) + …, with the offline Ĥ off by {h_err:.2g}× its size (relative error) and Λė carrying "
            f"the velocity error; K_v s adds at most {' / '.join(f'{x:.0f}' for x in kvs)} N m. Peak |τ| "
            f"{' / '.join(f'{x:.0f}' for x in peak)} N m, within the arm's stated torque limits "
            f"{' / '.join(f'{x:g}' for x in limits)} N m ({100 * saturated:.2g} % of the steps saturated)")


def _tracking_figure(c: Ctx, fig_dir: Path, name: str, task: str, label: str, paper: str) -> tuple[str, str] | None:
    """A Fig. 3 / Fig. 5 analogue: tracking and control inputs of linn on one arm (seed 0), and its caption note."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    runs = c.get("paper", task, "linn")
    r = runs.get(min(runs)) if runs else None
    ep = episode(r)
    if ep is None:
        return None
    js, ref, cmd = ep.channel("/joint_state"), ep.channel("/reference"), command_torque(ep)
    n = js["q"].shape[1]
    limits = torque_limits(task)
    fig, axes = plt.subplots(n, 2, figsize=(11, 2.4 * n + 1.4), sharex=True, squeeze=False)
    spans: list[tuple[float, float]] = []
    for j in range(n):
        axes[j, 0].plot(js["t"], js["q"][:, j], color="tab:blue")
        axes[j, 0].plot(ref["t"], ref["q"][:, j], "--", color="tab:orange")
        axes[j, 0].set_ylabel(f"q{j + 1} (rad)")
        axes[j, 1].plot(cmd.t, cmd.applied[:, j], color="tab:green", linewidth=0.8)
        lo, hi = robust_limits(cmd.t, cmd.applied[:, j])
        spans += mark_clipped(axes[j, 1], cmd.t, [cmd.applied[:, j]], lo, hi, f"τ{j + 1} (N m)", "N m")
        axes[j, 1].set_title(f"joint {j + 1}: the arm's stated torque limit ±{limits[j]:g} N m", fontsize=7)
        for ax in axes[j]:
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    merged = sorted(spans)
    joined: list[tuple[float, float]] = []
    for a, b in merged:
        if joined and a <= joined[-1][1] + 0.1:
            joined[-1] = (joined[-1][0], max(joined[-1][1], b))
        else:
            joined.append((a, b))
    note = burst_note(c, task, ep, joined)
    if joined:
        fig.text(0.5, 0.05, textwrap.fill(note[0].upper() + note[1:] + ".", 200), ha="center", va="bottom", fontsize=6.5)
    title = (f"{label}, seed 0 drawn, control period {c.pn(c.period(task, 'linn'))}: {r.get('status')}\n"
             f"ours (seeds {', '.join(map(str, c.plan.seeds))}): {facts.tracking(c, task)}; seed 0: "
             f"{seed0(c, task, 'linn', 'tracking_rmse_final')} rad; paper: {paper}")
    fig.suptitle(title, fontsize="small")
    fig.legend([Line2D([], [], color="tab:blue"), Line2D([], [], color="tab:orange", linestyle="--"),
                Line2D([], [], color="tab:green")], ["q (plant)", "q_d (reference)", "τ applied"], loc="lower center",
               ncol=3, fontsize="small", frameon=False)
    fig.tight_layout(rect=(0, 0.11 if joined else 0.04, 1, 1))
    return save(fig, fig_dir / name, title).name, note


def _horizon_figure(c: Ctx, fig_dir: Path) -> str | None:
    """The simulated BFR q̇ against the window length: the true model and the fine-tuned models, both arms."""
    import matplotlib.pyplot as plt

    panels = [(TJ, [("E1", "linn"), ("E2", "linn-mlp"), ("E3", "linn-aug"), ("E4", "linn-convex")]), (TH, [("", "linn")])]
    if not any(c.horizons.get(f"{t}|{m}") for t, ms_ in panels for _, m in ms_):
        return None
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), squeeze=False)
    for ax, (task, methods) in zip(axes[0], panels):
        ref = c.horizons.get(f"{task}|{methods[0][1]}", {})
        ok = {k: e for k, e in ref.items() if "true" in e}
        if not ok:
            continue
        hs = list(HORIZONS_S)
        true = np.array([np.nanmean(by_horizon(ok, "true", h), axis=0) for h in hs])
        for j in range(true.shape[1]):
            ax.plot(hs, true[:, j], "-o", color=str(0.2 + 0.25 * j), markersize=3, label=f"true model, q̇{j + 1}")
        for k, (label, method) in enumerate(methods):
            entries = {s: e for s, e in c.horizons.get(f"{task}|{method}", {}).items() if "final" in e}
            if not entries:
                continue
            final = np.array([np.nanmean(by_horizon(entries, "final", h), axis=0) for h in hs])
            if task == TH:
                for j in range(final.shape[1]):
                    ax.plot(hs, final[:, j], "--s", color=f"C{j}", markersize=3, label=f"fine-tuned LINN, q̇{j + 1}")
            else:
                ax.plot(hs, final.mean(axis=1), "--s", color=f"C{k}", markersize=3,
                        label=f"{label} {method}, fine-tuned (joint mean)")
        if task == TH:
            for j, v in ((1, 91.40), (2, 89.40)):
                ax.axhline(v, color=f"C{j}", linestyle=":", linewidth=0.8, label=f"paper, q̇{j + 1}: {v:.2f} %")
        ax.axhline(th("oracle_min"), color="k", linewidth=0.6, linestyle="-.", label="99 %")
        ax.axvline(0.25, color="tab:red", linewidth=0.8, label="the report's horizon (0.25 s)")
        longest = longest_horizon(ok, th("oracle_min"))
        if longest is not None:
            ax.axvline(longest, color="tab:purple", linewidth=0.8, linestyle="--",
                       label=f"longest with the true model ≥ 99 %: {longest:g} s")
        ax.set_xscale("log")
        ax.set_xlabel("window length (horizon) of the open-loop simulation (s)")
        ax.set_ylabel("BFR q̇ (%)")
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
        seeds = "seed 0" if task == TJ else "seeds " + ", ".join(ok)
        ax.set_title(f"{task} ({c.pn(next(iter(ok.values()))['period'])}; {seeds})", fontsize="small")
        ax.legend(fontsize=6.5, loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    title = (f"The simulated BFR against the horizon. two_joint E1: {facts.horizon(c, TJ, 'linn')[1]}\n"
             f"three_joint (q̇2, q̇3): {facts.horizon(c, TH, 'linn', cols=facts.J23)[1]}; paper: 91.40 / 89.40 %")
    fig.suptitle(title, fontsize="small")
    fig.tight_layout()
    return save(fig, fig_dir / facts.FIG_H, title).name


def _frontier(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other point beats in both coordinates (lower is better), by increasing x."""
    front, best = [], float("inf")
    for x, y in sorted(points):
        if y < best:
            front.append((x, y))
            best = y
    return front


def _frontier_figure(c: Ctx, gains: list[dict[str, Any]], fig_dir: Path) -> str:
    """The E1 gain study: tracking RMSE against torque chattering, with the frontier and the oracle."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(10.5, 6))
    shown = [g for g in gains if np.isfinite(g["rmse_mean"]) and not g["lost"]]
    for period, marker in zip(c.plan.gain_grid, ("o", "s", "^")):
        pts = [g for g in shown if g["period"] == period]
        if not pts:
            continue
        ax.scatter([g["chat_rate_mean"] for g in pts], [g["rmse_mean"] for g in pts], marker=marker,
                   label=f"control period {c.pn(period)}")
        for g in pts:
            ax.annotate(f"f={g['f']:g} κ={g['kappa']:g}{' o' if g['leak'] == 'offline' else ''}"
                        f"{' (paper)' if g['paper'] else ''}", (g["chat_rate_mean"], g["rmse_mean"]), fontsize=6, alpha=0.8)
    front = _frontier([(g["chat_rate_mean"], g["rmse_mean"]) for g in shown])
    if front:
        ax.plot(*zip(*front), "k-", linewidth=0.8, label="frontier (no point better in both)")
    for period, style in zip(c.plan.periods, (":", "-.")):
        oracle = finite_mean(c.m("paper", TJ, "oracle", "tracking_rmse_final", period))
        if np.isfinite(oracle):
            ax.axhline(oracle, color="grey", linestyle=style, label=f"oracle at {c.pn(period)}: {oracle:.2g} rad")
    lost = [g for g in gains if g["lost"]]
    if lost:
        ax.text(0.01, 0.01, "not shown (reference lost, RMSE > 0.1 rad): "
                + ", ".join(f"f={g['f']:g} κ={g['kappa']:g} {c.pn(g['period'])}" for g in lost),
                transform=ax.transAxes, fontsize=6, va="bottom")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("torque chattering rate: mean |Δτ| per control step / control period (N m/s), joint mean")
    ax.set_ylabel("final-half tracking RMSE (rad), joint mean")
    ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.0, 0.5), frameon=False)
    title = (f"E1 gain study (two_joint linn, seeds {', '.join(map(str, c.plan.seeds))} averaged; o = leak toward the "
             f"offline weights)\nours: {facts.gain(c)}\nthe paper's gains (f = 1, κ = 0.1): {facts.tracking(c, TJ)}; "
             "paper: no gain study")
    fig.suptitle(title, fontsize="small")
    fig.tight_layout()
    return save(fig, fig_dir / facts.FIG_GAIN, title).name


def _v_figure(c: Ctx, rows: list[dict[str, Any]], fig_dir: Path) -> str:
    """E4 against V: simulated and one-step BFR of the final model, and tracking RMSE, per joint."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4.6))
    Vs = [r["V"] for r in rows]
    for ax, key, label in zip(axes, ("bfr", "bfr1", "rmse"),
                              ("simulated BFR q̇ (0.25 s windows), final model (%)", "one-step BFR q̇, final model (%)",
                               "final-half tracking RMSE (rad)")):
        for j in range(2):
            vals = [np.atleast_2d(r[key])[:, j] if np.atleast_2d(r[key]).shape[1] > j else np.array([np.nan]) for r in rows]
            mean = [np.nanmean(v) if np.isfinite(v).any() else np.nan for v in vals]
            std = [np.nanstd(v, ddof=1) if np.isfinite(v).sum() > 1 else 0.0 for v in vals]
            ax.errorbar(Vs, mean, yerr=std, marker="o", capsize=3, label=f"joint {j + 1}")
            for V, v in zip(Vs, vals):
                ax.scatter([V] * len(v), v, s=8, alpha=0.4, color=f"C{j}")
        ax.set_xscale("log", base=2)
        ax.set_xticks(Vs, [str(V) for V in Vs])
        ax.set_xlabel("V (convex components of Ĥ)")
        ax.set_ylabel(label, fontsize="small")
        if key == "rmse":
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize="x-small", loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2, frameon=False)
    title = (f"E4 (linn-convex, law (19)) against V at {c.pn(c.period(TJ, 'linn-convex'))}, seeds "
             f"{', '.join(map(str, c.plan.seeds))} (dots: seeds; bars: ± one std)\nours: {facts.v_sweep(c)}; "
             f"{facts.v_sweep(c, 'bfr1')}; paper: “increasing V can improve the accuracy” (no number)")
    fig.suptitle(title, fontsize="small")
    fig.tight_layout()
    return save(fig, fig_dir / facts.FIG_V, title).name


def figures(c: Ctx, fig_dir: Path, gains: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """Draw every figure whose runs and files exist into ``fig_dir``: (file name, caption), in the report's order."""
    import matplotlib

    matplotlib.use("Agg")
    written: list[tuple[str, str]] = []
    for name, task, label, paper in ((facts.FIG3, TJ, "Fig. 3 analogue: E1 (two_joint, linn)", "→ 0 (no number)"),
                                     (facts.FIG5, TH, "Fig. 5 analogue: three_joint, linn (paper preset)",
                                      "“acceptable control” (no number)")):
        drawn = _tracking_figure(c, fig_dir, name, task, label, paper)
        if drawn is not None:
            written.append((drawn[0], f"{FIGURE_CAPTIONS[name]}; {drawn[1]}"))
    names = fig4(c, fig_dir) + [n for n in (fig6(c, fig_dir), _horizon_figure(c, fig_dir)) if n is not None]
    if gains:
        names.append(_frontier_figure(c, gains, fig_dir))
    vs = v_rows(c)
    if any(np.isfinite(r["bfr_mean"]) for r in vs):
        names.append(_v_figure(c, vs, fig_dir))
    return written + [(n, FIGURE_CAPTIONS.get(n, "")) for n in names]


def make_figures(plan: Plan, res: Results, refits: list[dict], heldout: dict, fig_dir: Path,
                 horizons: dict | None = None) -> list[tuple[str, str]]:
    """Draw the figures into ``fig_dir``: (file name, caption) of each."""
    c = Ctx(plan, res, refits, heldout, horizons)
    return figures(c, fig_dir, gain_rows(c))
