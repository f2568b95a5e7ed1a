"""The report's sections beyond the claim table, as Markdown lines.

Every paper experiment at both control periods, the three_joint fits, E4 against V, the E1 gain
study (its text and its table), and how the report was made (the per-group timings).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.horizons import HORIZONS_S, SCANNED, by_horizon, longest_horizon
from linn_bench.reproduction.plan import THREE_JOINT_METHODS, TWO_JOINT_METHODS, period_name
from linn_bench.reproduction.results import chaotic, diverged_text, finite_mean, metric, ms, msr, train_json_metric
from linn_bench.reproduction.verdicts import MACHINE, th
from linn_bench.reproduction.studies import gain_best, v_rows


def period_table(c: Ctx) -> list[str]:
    """Every paper experiment at every control period."""
    lines = ["| task | method | period | diverged | final RMSE (rad) | BFR q̇ one step, final (%) | BFR q̇ 0.25 s windows (%) | chattering (N m/step) |",
             "| --- | --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for task, methods in (("two_joint", TWO_JOINT_METHODS), ("three_joint", THREE_JOINT_METHODS)):
        for method in methods:
            for period in c.plan.periods:
                d = c.get("paper", task, method, period)
                if not d:
                    continue
                default = " (default)" if period == c.period(task, method) and len(c.plan.periods) > 1 else ""
                lines.append(f"| {task} | {method} | {c.pn(period)}{default} | {diverged_text(d)} | "
                             f"{msr(d, 'tracking_rmse_final')} | {msr(d, 'bfr_qd_onestep_final')} | "
                             f"{msr(d, 'bfr_qd_window')} | {msr(d, 'chattering')} |")
    return lines


def lstsq_table(c: Ctx) -> list[str]:
    """Exact least squares on the paper's undithered three_joint data, and the identifiable preset."""
    lines = ["| three_joint data / fit | method | period | training MSE | Ĥ relative error (test) | Ĉq̇ rel. err. | Ĝ rel. err. | diverged | final RMSE (rad) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | ---: |"]
    for prefix, label in (("paper", "paper (undithered), Adam on (9)"), ("lstsq", "paper (undithered), exact least squares"),
                          ("identifiable", "identifiable (dithered), exact least squares")):
        for method in ("linn-offline", "linn"):
            for period in c.plan.periods:
                d = c.res.get(f"{prefix}-{period_name(period)}", "three_joint", method)
                if not d:
                    continue
                fit = {k: ms(train_json_metric(d, "three_joint", "linn", "metrics", k))
                       for k in ("train_tau_mse", "H_rel_err", "Cqd_rel_err", "G_rel_err")}
                lines.append(f"| {label} | {method} | {c.pn(period)} | {fit['train_tau_mse']} | {fit['H_rel_err']} | "
                             f"{fit['Cqd_rel_err']} | {fit['G_rel_err']} | {diverged_text(d)} | "
                             f"{msr(d, 'tracking_rmse_final')} |")
    return lines


def v_table(c: Ctx) -> list[str]:
    """E4 at V = 1, 2, 4, 8: runs, divergence, BFRs and tracking."""
    lines = ["| V | runs | diverged | BFR q̇ windows (%) | BFR q̇ one step (%) | final RMSE (rad) |",
             "| ---: | ---: | --- | ---: | ---: | ---: |"]
    lines += [f"| {r['V']}{' (paper)' if r['V'] == 4 else ''} | {r['n']} | {r['div']} | {msr(r['runs'], 'bfr_qd_window')} | "
              f"{msr(r['runs'], 'bfr_qd_onestep_final')} | {msr(r['runs'], 'tracking_rmse_final')} |" for r in v_rows(c)]
    return lines


def gain_text(c: Ctx, gains: list[dict[str, Any]]) -> list[str]:
    """The gain study's question and its answer in numbers."""
    grid = "; ".join(f"{c.pn(p)}: " + ", ".join(f"(f={f:g}, κ={k:g}, {leak})" for f, k, leak in g)
                     for p, g in c.plan.gain_grid.items())
    lines = [f"two_joint `linn` (E1, eq. (21) features, adaptive), {c.plan.duration:g} s episodes, seeds "
             f"{', '.join(map(str, c.plan.seeds))}; grid {grid}. The grid was chosen from a seed-0 scan (20 s): at "
             "10 ms f ∈ {1, 3, 10, 20, 50, 100} × κ ∈ {0.1, 0.01, 0.001} × leak ∈ {zero, offline}, at 1 ms f from 1 to "
             "5000 at κ = 0.01 and f ∈ {200, 500} at κ = 0.1 with both leaks. κ = 0.001 tracks as κ = 0.01; the leak "
             "toward the offline weights matters only at κ = 0.1 (where the leak toward zero drags the weights away); "
             "the reference is lost (the explicit-Euler update loop is unstable) from f = 50 at 10 ms and at f = 5000 "
             "at 1 ms, one point each marks that edge. Question: how close can "
             "the eq. (21) model class get to the oracle with online adaptation?", ""]
    best = gain_best(gains)
    for period in c.plan.periods:
        oracle = c.m("paper", "two_joint", "oracle", "tracking_rmse_final", period)
        paper = [g for g in gains if g["period"] == period and (g["f"], g["kappa"], g["leak"]) == (1.0, 0.1, "zero")]
        pb = gain_best([g for g in gains if g["period"] == period])
        if pb is None:
            continue
        lines.append(f"- {c.pn(period)}: best f = {pb['f']:g}, κ = {pb['kappa']:g}, leak {pb['leak']}: final RMSE "
                     f"{ms(pb['rmse'])} rad (chattering {ms(pb['chat'])} N m/step); the paper's gains "
                     f"{ms(paper[0]['rmse']) if paper else '—'}; the oracle {ms(oracle)} rad, "
                     f"so the best adaptive E1 tracks {pb['rmse_mean'] / finite_mean(oracle):.3g}× the oracle's error."
                     if np.isfinite(finite_mean(oracle)) else f"- {c.pn(period)}: best f = {pb['f']:g}, κ = {pb['kappa']:g}: "
                     f"{ms(pb['rmse'])} rad")
    if best is not None:
        lines.append(f"- Overall best: f = {best['f']:g}, κ = {best['kappa']:g}, leak {best['leak']} at "
                     f"{c.pn(best['period'])}, final RMSE {ms(best['rmse'])} rad.")
    lines.append("")
    return lines


def gain_table(c: Ctx, rows: list[dict[str, Any]]) -> list[str]:
    """The gain study point by point (see :func:`linn_bench.reproduction.studies.gain_rows`)."""
    lines = ["| period | f | κ | leak | diverged | final RMSE (rad) | chattering (N m/step) | chattering rate (N m/s) | BFR q̇ windows (%) |",
             "| --- | ---: | ---: | --- | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        mark = " (paper)" if r["paper"] else ""
        div = r["div"] + ("; reference lost (RMSE > 0.1 rad): unstable discrete update loop" if r["lost"] else "")
        m = MACHINE if any(chaotic(x) for x in r["runs"].values() if x.get("status") == "ok") else ""
        lines.append(f"| {c.pn(r['period'])} | {r['f']:g}{mark} | {r['kappa']:g} | {r['leak']} | {div} | {ms(r['rmse'])}{m} | "
                     f"{ms(r['chat'])}{m} | {ms(r['chat_rate'])}{m} | {ms(r['bfr'])}{m} |")
    return lines


def _joint_means(x: np.ndarray) -> str:
    """Per-joint means over seeds as ``99.9 / 99.7`` (``—`` when empty)."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if not x.size or not np.isfinite(x).any():
        return "—"
    with np.errstate(all="ignore"):
        return " / ".join(f"{v:.3g}" for v in np.nanmean(x, axis=0))


def horizon_lines(c: Ctx) -> list[str]:
    """The simulated BFR q̇ against the window length, of the true model and the fine-tuned one along the
    adaptive runs' episodes (see :mod:`linn_bench.reproduction.horizons`)."""
    lines = ["How far the simulated BFR's horizon could go: along each adaptive run's recorded episode, the true model "
             "(MuJoCo's own mass matrix, bias and friction, as the oracle uses) and the run's final model simulated "
             "open loop in windows of each length, restarted from the plant's state; BFR q̇ per joint, mean over "
             "the seeds scanned. **Longest**: the longest window at which the true model still scores "
             f"≥ {th('oracle_min'):g} % on every joint and seed. The report's simulated BFR uses 0.25 s; the scan leaves "
             "out each episode's last step (its end state is not recorded), so its 0.25 s column can differ from the "
             "tables' in the last digits. A window whose simulation fails (singular Ĥ, blow-up) scores as the truth's "
             "mean, as in every headline BFR, so a model's BFR need not fall steadily with the horizon (the share of "
             "samples whose simulation failed is in `summary.json`). Two-joint experiments are scanned on seed 0 (the "
             "figures' episodes), three_joint on every seed.", ""]
    cols = " | ".join(f"{h:g} s" for h in HORIZONS_S)
    lines += [f"| arm | method | period | seeds | model | one step | {cols} | longest |",
              "| --- | --- | --- | ---: | --- | ---: | " + " | ".join("---:" for _ in HORIZONS_S) + " | ---: |"]
    for task, methods in SCANNED.items():
        for method in methods:
            entries = {s_: e for s_, e in c.horizons.get(f"{task}|{method}", {}).items() if "true" in e}
            if not entries:
                continue
            longest = longest_horizon(entries, th("oracle_min"))
            period = c.pn(next(iter(entries.values()))["period"])
            for model, label in (("true", "true model"), ("final", f"{method}, final")):
                one = np.array([e[model]["onestep"] for e in entries.values()])
                cells = [_joint_means(by_horizon(entries, model, h)) for h in HORIZONS_S]
                cells = [f"**{x}**" if longest is not None and h == longest else x for h, x in zip(HORIZONS_S, cells)]
                lines.append(f"| {task} | {method} | {period} | {len(entries)} | {label} | {_joint_means(one)} | "
                             + " | ".join(cells) + f" | {'—' if longest is None else f'{longest:g} s'} |")
    errors = [f"{k} seed {s_}: {e['error']}" for k, d in c.horizons.items() for s_, e in d.items() if "error" in e]
    if errors:
        lines += ["", "Not scanned: " + "; ".join(errors)]
    if len(lines) == 4 and not errors:
        lines += ["| — | no recorded adaptive episode to scan | | | | | " + " | ".join("" for _ in HORIZONS_S) + " | |"]
    return lines


def _load_text(x: list[float] | None) -> str:
    """Load averages as ``0.2/1.3/2.7`` (``—`` if unknown)."""
    return "/".join(f"{v:.1f}" for v in x) if x else "—"


def groups_table(groups: list[dict[str, Any]]) -> list[str]:
    """How the report was made: per group, its runs (reused or run now), models trained, wall time, load."""
    lines = ["| group | what | runs | reused from before this command | shared with an earlier group | run now | "
             "failed | models trained | wall (min) | load average (1/5/15 min) before → after |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for g in groups:
        extra = []
        if g.get("rerecorded"):
            extra.append(f"{g['rerecorded']} re-recorded (episode file missing)")
        if g.get("refits") is not None:
            extra.append(f"{g.get('refits_fitted_now', 0)} of {g['refits']} refits fitted now")
        if g.get("skipped_reason"):
            extra.append(f"nothing started: {g['skipped_reason']}")
        elif g.get("skipped_budget"):
            extra.append("nothing started (report only, or past the budget)")
        what = g.get("description", "") + (f" ({'; '.join(extra)})" if extra else "")
        cells = [g["group"], what, g.get("runs", "—"), g.get("reused_before", "—"), g.get("reused_within", "—"),
                 g.get("run_now", "—"), g.get("failed", "—"), g.get("models_trained", "—"),
                 f"{g.get('wall_s', float('nan')) / 60:.2f}",
                 f"{_load_text(g.get('load_before'))} → {_load_text(g.get('load_after'))}"]
        lines.append("| " + " | ".join(str(x) for x in cells) + " |")
    return lines
