"""The report's figures: analogues of the paper's Fig. 3–6, the E1 gain frontier and E4 against V.

matplotlib is imported when a figure is drawn (a heavy dependency the rest of the CLI does not need).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.experiment.run import EPISODE_FILE
from linn_bench.metrics import episode as metrics
from linn_bench.metrics import scores
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.plan import Plan
from linn_bench.reproduction.results import Results, finite_mean
from linn_bench.reproduction.studies import gain_rows, v_rows
from linn_bench.sim.actuation import command_torque
from linn_bench.sim.recording import read_episode
from linn_bench.training import checkpoint, warmstart

#: Each figure's file name and its caption in the report's list of figures.
FIGURE_CAPTIONS = {
    "fig3_two_joint_E1_tracking.png": "Fig. 3 analogue, E1 tracking and control inputs (seed 0)",
    "fig4_two_joint_onestep.png": "Fig. 4 analogue, one-step q̇ predictions of the fine-tuned E1–E4 models (seed 0)",
    "fig5_three_joint_tracking.png": "Fig. 5 analogue, three_joint tracking and control inputs (seed 0)",
    "fig6_three_joint_windows.png": "Fig. 6 analogue, windowed simulation of q̇2, q̇3 by the fine-tuned three_joint LINN (seed 0)",
    "fig_e1_gain_frontier.png": "E1 gain study: final tracking RMSE against torque chattering, the frontier and the oracle",
    "fig_e4_v_sweep.png": "E4 against V: windowed and one-step BFR of the final model, and tracking RMSE",
}


def _fig_save(fig: Any, path: Path) -> Path:
    """Write a figure as PNG (atomically) and close it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_bytes_atomically(path, buf.getvalue())


def _episode(result: dict) -> Any:
    """A run's recorded episode, or None if it has none."""
    path = Path(result.get("_run_dir", "")) / EPISODE_FILE
    return read_episode(path) if path.is_file() else None


def _final_control_model(result: dict) -> Any:
    """The control model of a run's final (fine-tuned) weights, or None if it saved none."""
    final = Path(result.get("_run_dir", "")) / warmstart.FINAL_MODEL_DIR
    return checkpoint.load(final).control_model() if final.is_dir() else None


def _tracking_figures(c: Ctx, fig_dir: Path) -> list[str]:
    """Fig. 3 / Fig. 5 analogues: tracking and control inputs of linn on each arm, seed 0."""
    import matplotlib.pyplot as plt

    written = []
    for name, task, title in (("fig3_two_joint_E1_tracking.png", "two_joint", "E1 (two_joint, linn)"),
                              ("fig5_three_joint_tracking.png", "three_joint", "three_joint, linn (paper preset)")):
        r = c.get("paper", task, "linn").get(0)
        ep = _episode(r) if r else None
        if ep is None:
            continue
        js, ref, cmd = ep.channel("/joint_state"), ep.channel("/reference"), ep.channel("/command")
        applied = command_torque(ep).applied  # the torque the arm got
        n = js["q"].shape[1]
        fig, axes = plt.subplots(n, 2, figsize=(10, 2.2 * n + 0.8), sharex=True, squeeze=False)
        for j in range(n):
            axes[j, 0].plot(js["t"], js["q"][:, j], label=f"q{j + 1}")
            axes[j, 0].plot(ref["t"], ref["q"][:, j], "--", label=f"q{j + 1},d")
            axes[j, 0].legend(fontsize="small", loc="upper right")
            axes[j, 0].set_ylabel("rad")
            axes[j, 1].plot(cmd["t"], applied[:, j], color="tab:green", linewidth=0.8)
            axes[j, 1].set_ylabel(f"τ{j + 1} (N m)")
        axes[-1, 0].set_xlabel("t (s)")
        axes[-1, 1].set_xlabel("t (s)")
        fig.suptitle(f"{title}, seed 0, control period {c.pn(c.period(task, 'linn'))}: {r.get('status')}")
        fig.tight_layout()
        written.append(_fig_save(fig, fig_dir / name).name)
    return written


def _onestep_figure(c: Ctx, fig_dir: Path) -> str | None:
    """Fig. 4 analogue: one-step predictions of q̇ of the fine-tuned models E1–E4 (None if none has its files)."""
    import matplotlib.pyplot as plt

    exps = [("E1 linn", "linn"), ("E2 linn-mlp", "linn-mlp"), ("E3 linn-aug", "linn-aug"), ("E4 linn-convex", "linn-convex")]
    fig, axes = plt.subplots(2, 4, figsize=(16, 6), sharex=True, squeeze=False)
    any_panel = False
    for col, (label, method) in enumerate(exps):
        r = c.get("paper", "two_joint", method).get(0)
        ep = _episode(r) if r else None
        cm = _final_control_model(r) if r else None
        if ep is None or cm is None:
            continue
        js = ep.channel("/joint_state")
        q, qd, tau, t = js["q"], js["qd"], command_torque(ep).applied, js["t"]
        dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
        q1, qd1 = metrics.onestep_predictions(cm, q[:-1], qd[:-1], tau[:-1], dt)
        score = scores.bfr(qd[1:], np.where(np.isfinite(qd1), qd1, qd[1:].mean(axis=0)))
        for j in range(2):
            ax = axes[j, col]
            ax.plot(t[1:], qd[1:, j], label="plant q̇")
            ax.plot(t[1:], qd1[:, j], "--", label=f"one step, final model (BFR {score[j]:.1f} %)")
            ax.legend(fontsize="x-small", loc="upper right")
            ax.set_title(f"{label}, q̇{j + 1}", fontsize="small")
        any_panel = True
    if not any_panel:
        plt.close(fig)
        return None
    fig.suptitle("Fig. 4 analogue: one-step predictions of the fine-tuned models along the closed-loop episode (seed 0)")
    fig.tight_layout()
    return _fig_save(fig, fig_dir / "fig4_two_joint_onestep.png").name


def _windows_figure(c: Ctx, fig_dir: Path) -> str | None:
    """Fig. 6 analogue: windowed simulation of q̇2, q̇3 by the fine-tuned three_joint model (None without its files)."""
    import matplotlib.pyplot as plt

    r = c.get("paper", "three_joint", "linn").get(0)
    ep = _episode(r) if r else None
    cm = _final_control_model(r) if r else None
    if ep is None or cm is None:
        return None
    js = ep.channel("/joint_state")
    q, qd, tau, t = js["q"], js["qd"], command_torque(ep).applied, js["t"]
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.01
    window = (r.get("config") or {}).get("episode", {}).get("sim_window_s", 0.25)
    qw, qdw = metrics.windowed_predictions(cm, q[:-1], qd[:-1], tau[:-1], dt, window)
    score = scores.bfr(qd[1:], np.where(np.isfinite(qdw), qdw, qd[1:].mean(axis=0)))
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    for ax, j in zip(axes, (1, 2)):
        ax.plot(t[1:], qd[1:, j], label=f"plant q̇{j + 1}")
        ax.plot(t[1:], qdw[:, j], "--", label=f"final model, {window:g} s windows (BFR {score[j]:.1f} %)")
        ax.legend(fontsize="small", loc="upper right")
        ax.set_ylabel("rad/s")
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 6 analogue: three_joint, simulated q̇2,3 of the fine-tuned LINN (paper: BFR 91.40 / 89.40 %)")
    fig.tight_layout()
    return _fig_save(fig, fig_dir / "fig6_three_joint_windows.png").name


def _frontier(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other point beats in both coordinates (lower is better), by increasing x."""
    pts = sorted(points)
    front, best = [], float("inf")
    for x, y in pts:
        if y < best:
            front.append((x, y))
            best = y
    return front


def _frontier_figure(c: Ctx, gains: list[dict[str, Any]], fig_dir: Path) -> str:
    """The E1 gain study: tracking RMSE against torque chattering, with the frontier and the oracle."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8.5, 6))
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
        oracle = finite_mean(c.m("paper", "two_joint", "oracle", "tracking_rmse_final", period))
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
    ax.set_title(f"E1 gain study (two_joint linn, seeds {', '.join(map(str, c.plan.seeds))} averaged; o = leak toward the offline weights)",
                 fontsize="small")
    ax.legend(fontsize="small")
    fig.tight_layout()
    return _fig_save(fig, fig_dir / "fig_e1_gain_frontier.png").name


def _v_figure(c: Ctx, rows: list[dict[str, Any]], fig_dir: Path) -> str:
    """E4 against V: windowed and one-step BFR of the final model, and tracking RMSE, per joint."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    Vs = [r["V"] for r in rows]
    for ax, key, label in zip(axes, ("bfr", "bfr1", "rmse"),
                              ("BFR q̇, 0.25 s windows, final model (%)", "BFR q̇ one step, final model (%)",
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
        ax.set_title(label, fontsize="small")
        if key == "rmse":
            ax.set_yscale("log")
        ax.legend(fontsize="x-small")
    fig.suptitle(f"E4 (linn-convex, law (19)) against V, seeds {', '.join(map(str, c.plan.seeds))} "
                 f"(dots: seeds; bars: ± one std), control period {c.pn(c.period('two_joint', 'linn-convex'))}",
                 fontsize="small")
    fig.tight_layout()
    return _fig_save(fig, fig_dir / "fig_e4_v_sweep.png").name


def figures(c: Ctx, fig_dir: Path, gains: list[dict[str, Any]]) -> list[str]:
    """Draw every figure whose runs and files exist into ``fig_dir``; their file names, in the report's order."""
    import matplotlib

    matplotlib.use("Agg")
    written = _tracking_figures(c, fig_dir)
    for name in (_onestep_figure(c, fig_dir), _windows_figure(c, fig_dir)):
        if name is not None:
            written.append(name)
    if gains:
        written.append(_frontier_figure(c, gains, fig_dir))
    vs = v_rows(c)
    if any(np.isfinite(r["bfr_mean"]) for r in vs):
        written.append(_v_figure(c, vs, fig_dir))
    return written


def make_figures(plan: Plan, res: Results, refits: list[dict], heldout: dict, fig_dir: Path) -> list[str]:
    """Draw the figures into ``fig_dir``; their file names."""
    c = Ctx(plan, res, refits, heldout)
    return figures(c, fig_dir, gain_rows(c))
