"""The two_joint claims (rows 0–9): the metric check, E1, E2 and E3, E4.

Every claim returns its row (:func:`linn_bench.reproduction.rows.row`) with a
:class:`~linn_bench.reproduction.verdicts.Verdict` made of checks against the thresholds of
:data:`~linn_bench.reproduction.verdicts.THRESHOLDS`; a claim whose paper statement is a BFR is
checked on both readings (:func:`~linn_bench.reproduction.verdicts.bfr_verdict`), simulated first.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from linn_bench.experiment import config
from linn_bench.methods.registry import get_method
from linn_bench.reproduction import facts
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.results import finite_mean, metric, ms, per_joint_mean, read_train_json, train_json_metric
from linn_bench.reproduction.rows import TH, TJ, jm, pct, row
from linn_bench.reproduction.studies import gain_best, gain_rows, v_rows
from linn_bench.reproduction.verdicts import FIG4, MACHINE, SEC31, Check, bfr_verdict, single, th

HEADLINE = ("bfr_q_onestep_final", "bfr_qd_onestep_final", "bfr_q_window", "bfr_qd_window")


def metric_check(c: Ctx) -> dict[str, Any]:
    """Row 0: the true model's headline BFRs, which a sound metric puts at ≥ 99 %."""
    lows = []
    for task in (TJ, TH):
        for period in c.plan.periods:
            for key in HEADLINE:
                x = metric(c.get("paper", task, "oracle", period), key)
                if x.size and np.isfinite(x).any():
                    lows.append(float(np.nanmin(x)))
    low = min(lows) if lows else float("nan")
    h2, t2 = facts.horizon(c, TJ, "linn")
    h3, t3 = facts.horizon(c, TH, "linn", cols=facts.J23)
    verdict = single(Check(f"the lowest oracle headline BFR ≥ {th('oracle_min'):g} % (every arm, period, BFR)",
                           bool(lows) and low >= th("oracle_min"), f"{low:.3f} % over {len(lows)} cells"),
                     note="a BFR the true model fails measures the arm, not the model")
    ours = (f"lowest oracle headline BFR {low:.3f} % over {len(lows)} (arm, period, BFR) cells; along the adaptive "
            f"runs' episodes, two_joint E1: {t2}; three_joint (joints 2, 3): {t3}")
    return row(c, 0, "the metric check (the true model ≥ 99 %)",
               "(metric check) the true model scores ≥ 99 % on every headline BFR, both arms, every period", "—",
               ours, verdict, "linn-bench run two_joint --method oracle", need=[("paper", TJ, "oracle")],
               figures=[(facts.FIG_H, t3)])


# --- E1 (two_joint, linear eq. (21) LINN) -------------------------------------------------------


def e1_tracking(c: Ctx) -> dict[str, Any]:
    """Claim 1: E1's tracking error converges to 0."""
    rmse = c.m("paper", TJ, "linn", "tracking_rmse_final")
    worst = float(np.nanmax(per_joint_mean(rmse))) if np.isfinite(rmse).any() else float("nan")
    best = gain_best(gain_rows(c))
    note = (f"the E1 gain study's {facts.gain(c)}, so the residual error is the paper's slow adaptation gain, not the "
            "model class" if best is not None and best["rmse_mean"] < finite_mean(rmse) / 3 else "")
    verdict = single(Check(f"every joint's final-half RMSE < {th('track_loose'):g} rad (10 % of the reference)",
                           worst < th("track_loose"), f"worst joint {worst:.3g} rad"),
                     Check(f"every joint's final-half RMSE < {th('track_tight'):g} rad (1 % of the reference)",
                           worst < th("track_tight"), f"worst joint {worst:.3g} rad"), note=note)
    return row(c, 1, "E1's tracking error → 0",
               "E1 (two_joint, linear eq. (21) LINN): tracking error converges to 0 after a few steps", "Fig. 3: → 0",
               f"{facts.tracking(c, TJ)} at {c.pn(c.period(TJ, 'linn'))} ({c.div('paper', TJ, 'linn')}); initial "
               "error 0.09 rad", verdict, c.cmd("paper", TJ, "linn"), need=[("paper", TJ, "linn")],
               figures=[(facts.FIG3, facts.tracking(c, TJ)), (facts.FIG_GAIN, facts.gain(c))])


def e1_predictions(c: Ctx) -> dict[str, Any]:
    """Claim 2: the fine-tuned E1's predictions converge to the plant (Fig. 4(a))."""
    def checks(key: str) -> list[Check]:
        b = c.m("paper", TJ, "linn", key, ok_only=False)
        low = float(np.nanmin(per_joint_mean(b))) if np.isfinite(b).any() else float("nan")
        return [Check(f"every joint ≥ {th('bfr_fair'):g} %", low >= th("bfr_fair"), f"lowest joint {pct(low)}"),
                Check(f"every joint ≥ {th('bfr_good'):g} %", low >= th("bfr_good"), f"lowest joint {pct(low)}")]

    h, horizon = facts.horizon(c, TJ, "linn")
    ours = (f"final model along the episode: {facts.simulated(c, 'linn')}, {facts.one_step(c, 'linn')}; one step with "
            f"the weights of each moment {c.f('paper', TJ, 'linn', 'bfr_qd_onestep', ok_only=False)} %"
            + (f"; horizon scan (seed 0): {horizon}" if h is not None else ""))
    return row(c, 2, "E1's predictions converge to the plant",
               "E1: predictions of the fine-tuned LINN converge to the plant (Fig. 4(a))", "Fig. 4(a): error → 0", ours,
               bfr_verdict(checks, FIG4), c.cmd("paper", TJ, "linn"), need=[("paper", TJ, "linn")],
               figures=[(facts.FIG4, facts.simulated(c, "linn")), (facts.FIG_H, horizon)])


def e1_mismatch(c: Ctx) -> dict[str, Any]:
    """Claim 3: E1's mismatch bound ε_max and the offline model's training MSE."""
    eps = c.m("paper", TJ, "linn-offline", "eps_max", ok_only=False)
    mse = train_json_metric(c.get("paper", TJ, "linn-offline"), TJ, "linn", "metrics", "train_tau_mse")
    eps_mean = per_joint_mean(eps)
    ratio = np.array([eps_mean[0] / 40.41, eps_mean[-1] / 5.82]) if eps.size else np.array([np.nan])
    mse_ratio = finite_mean(mse) / 1187.87
    f = th("factor")
    verdict = single(Check(f"ε_max within a factor {f:g} of the paper's on both joints",
                           bool(np.all((ratio > 1 / f) & (ratio < f))), f"{ms(ratio.reshape(1, -1), '.2g')} × the paper's"),
                     Check(f"training MSE within a factor {f:g} of the paper's", 1 / f < mse_ratio < f,
                           f"{mse_ratio:.2g} × the paper's"),
                     note="our PRBS data restart the arm (DESIGN §3), so both depend on data the paper does not specify")
    return row(c, 3, "E1's ε_max and training MSE",
               "E1: mismatch bound ε_max = p − p̂ and training MSE of the offline model",
               "ε_max = [40.41, 5.82] N m; MSE 1187.87",
               f"ε_max {ms(eps)} N m (offline model in the loop); training MSE {ms(mse)}", verdict,
               c.cmd("paper", TJ, "linn-offline"), need=[("paper", TJ, "linn-offline")])


def e1_unsolvable_ode(c: Ctx) -> dict[str, Any]:
    """Claim 5: the learned ODE of E1 cannot be solved at some states."""
    fails = []
    for seed, r in sorted(c.get("paper", TJ, "linn-offline").items()):
        met = (read_train_json(r, TJ, "linn") or {}).get("metrics", {})
        fails.append((seed, met.get("onestep_failed", 0) or 0, met.get("sim_failed_at_s"),
                      r.get("metrics", {}).get("sim_failed_at_s")))
    n_fail = sum(1 for _, a, b, d in fails if a or b is not None or d is not None)
    def when(x: float | None) -> str:
        return "does not fail" if x is None else f"fails at {x} s{MACHINE}"

    detail = "; ".join(f"seed {i}: one-step failures {a}, test simulation {when(b)}, episode simulation {when(d)}"
                       for i, a, b, d in fails)
    verdict = single(Check("the offline E1 model's forward simulation fails (singular Ĥ or blow-up) for some seed, where "
                           "the true model's does not", n_fail > 0, f"{n_fail}/{len(fails)} seeds"))
    return row(c, 5, "E1's learned ODE cannot always be solved",
               "E1: the learned ODE (10) cannot be solved at some states and inputs", "Sec. 4.1 (qualitative)",
               detail or "—", verdict, "linn-bench train two_joint --method linn --seed 0",
               need=[("paper", TJ, "linn-offline")])


# --- E2 (4×64 tanh LINN) and E3 (augmented features) ---------------------------------------------


def _experiment_text(c: Ctx, label: str, method: str, period: float | None) -> str:
    """An experiment's readings and tracking at one period (the default period's texts are the figures')."""
    return (f"{label} {facts.simulated(c, method, period)}, {facts.one_step(c, method, period)}, RMSE "
            f"{c.f('paper', TJ, method, 'tracking_rmse_final', period)} rad ({c.div('paper', TJ, method, period)})")


def e2_like_e3(c: Ctx) -> dict[str, Any]:
    """Claim 6: E2 reaches an accuracy similar to E3 (Fig. 4(b), 4(c)), judged at E2's default period."""
    dp = c.period(TJ, "linn-mlp")
    ok2 = c.all_ok("paper", TJ, "linn-mlp", dp)

    def checks(key: str) -> list[Check]:
        b2 = jm(c.m("paper", TJ, "linn-mlp", key, dp, ok_only=False))
        b3 = jm(c.m("paper", TJ, "linn-aug", key, dp, ok_only=False))
        return [Check(f"E2 no more than {th('bfr_close'):g} points below E3 (mean over seeds and joints, {c.pn(dp)})",
                      b2 >= b3 - th("bfr_close"), f"{pct(b2)} vs {pct(b3)}")]

    others = [q for q in c.plan.periods if q != dp]
    verdict = bfr_verdict(checks, FIG4, common=[Check(f"E2 tracks on every seed at {c.pn(dp)}", ok2,
                                                      c.div("paper", TJ, "linn-mlp", dp))],
                          note=f"judged at E2's default period ({c.pn(dp)}); "
                          + "; ".join(f"at {c.pn(q)} E2 {c.div('paper', TJ, 'linn-mlp', q)}" for q in others))
    parts = [f"{c.pn(q)}: " + _experiment_text(c, "E2", "linn-mlp", q) + "; " + _experiment_text(c, "E3", "linn-aug", q)
             for q in c.plan.periods]
    return row(c, 6, "E2 as accurate as E3", "E2 (4×64 tanh LINN) reaches an accuracy similar to E3 (augmented features)",
               "Fig. 4(b) ≈ 4(c)", "; ".join(parts), verdict, c.cmd("paper", TJ, "linn-mlp", dp),
               need=[("paper", TJ, "linn-mlp", dp), ("paper", TJ, "linn-aug", dp)],
               figures=[(facts.FIG4_1MS if dp == 0.001 else facts.FIG4, facts.simulated(c, "linn-mlp", dp))])


def e3_below_oracle(c: Ctx) -> dict[str, Any]:
    """Claim 7: E3's BFR stays below 100 % although its features span the true model."""
    h_err = train_json_metric(c.get("paper", TJ, "linn-aug"), TJ, "linn-aug", "metrics", "H_rel_err")

    def checks(key: str) -> list[Check]:
        b3 = c.m("paper", TJ, "linn-aug", key, ok_only=False)
        bor = c.m("paper", TJ, "oracle", key)
        gap = float(np.nanmax(per_joint_mean(bor) - per_joint_mean(b3))) if b3.size and bor.size else float("nan")
        return [Check(f"E3 more than {th('bfr_better'):g} point below the true model on some joint", gap > th("bfr_better"),
                      f"largest gap {gap:.2g} points" if np.isfinite(gap) else "unknown")]

    note = ("the offline least-squares fit is nearly exact (Ĥ error < 1 %), so here the gap comes from the online "
            "adaptation moving the weights, not from the data or the optimisation the paper names"
            if np.isfinite(finite_mean(h_err)) and finite_mean(h_err) < 0.01 else "")
    return row(c, 7, "E3 below 100 %",
               "E3: BFR below 100 % although the augmented features span eq. (20) (effect of data and optimisation)",
               "Fig. 4(c) < 100 %",
               f"E3 {facts.simulated(c, 'linn-aug')}, {facts.one_step(c, 'linn-aug')}; oracle "
               f"{c.f('paper', TJ, 'oracle', 'bfr_qd_window')} %, one step "
               f"{c.f('paper', TJ, 'oracle', 'bfr_qd_onestep_final')} %; "
               f"offline H relative error {ms(h_err)}", bfr_verdict(checks, FIG4, note=note),
               c.cmd("paper", TJ, "linn-aug"), need=[("paper", TJ, "linn-aug"), ("paper", TJ, "oracle")],
               figures=[(facts.FIG4, facts.simulated(c, "linn-aug"))])


# --- E4 (convex H, law (19)) --------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _adapted_weights(task: str, method: str) -> int:
    """How many weights the update law adapts for this method's model."""
    cfg = config.resolve(task, method)
    model = get_method(method).build_model(task, 2 if task == TJ else 3, cfg["model"])
    return int(sum(np.size(w) for w in model.control_model().weights.values()))


def e4_like_e2(c: Ctx) -> dict[str, Any]:
    """Claim 8: E4 is comparable to E2 while adapting fewer weights; judged at E2's period (E2 diverges at 10 ms)."""
    n_e2, n_e4 = _adapted_weights(TJ, "linn-mlp"), _adapted_weights(TJ, "linn-convex")
    dp = c.period(TJ, "linn-mlp")
    ok4, ok2 = c.all_ok("paper", TJ, "linn-convex", dp), c.all_ok("paper", TJ, "linn-mlp", dp)

    def checks(key: str) -> list[Check]:
        b4 = jm(c.m("paper", TJ, "linn-convex", key, dp, ok_only=False))
        b2 = jm(c.m("paper", TJ, "linn-mlp", key, dp, ok_only=False))
        return [Check(f"E4 no more than {th('bfr_close'):g} points below E2 (mean over seeds and joints, {c.pn(dp)})",
                      b4 >= b2 - th("bfr_close"), f"{pct(b4)} vs {pct(b2)}")]

    common = [Check("E4 adapts fewer weights than E2", n_e4 < n_e2, f"{n_e4} vs {n_e2}"),
              Check(f"both track on every seed at {c.pn(dp)}", ok4 and ok2,
                    f"E4 {c.div('paper', TJ, 'linn-convex', dp)}, E2 {c.div('paper', TJ, 'linn-mlp', dp)}")]
    verdict = bfr_verdict(checks, FIG4, common=common,
                          note=f"judged at E2's default period ({c.pn(dp)}), where both run (E4's own default is "
                          f"{c.pn(c.period(TJ, 'linn-convex'))})")
    parts = [f"{c.pn(q)}: " + _experiment_text(c, "E4", "linn-convex", q) + "; " + _experiment_text(c, "E2", "linn-mlp", q)
             for q in c.plan.periods]
    return row(c, 8, "E4 comparable to E2 with fewer weights",
               "E4 (convex H, V = 4, law (19)) is comparable to E2 while fine-tuning fewer weights", "Fig. 4(d) ≈ 4(b)",
               f"adapted weights E4 {n_e4} vs E2 {n_e2}; " + "; ".join(parts), verdict,
               c.cmd("paper", TJ, "linn-convex", dp), need=[("paper", TJ, "linn-convex", dp), ("paper", TJ, "linn-mlp", dp)],
               figures=[(facts.FIG4_1MS if dp == 0.001 else facts.FIG4, facts.simulated(c, "linn-convex", dp))])


def e4_larger_v(c: Ctx) -> dict[str, Any]:
    """Claim 9: a larger V improves E4."""
    def checks(key: str) -> list[Check]:
        means = facts.v_means(c, "bfr" if key == "bfr_qd_window" else "bfr1")
        gain = means[-1] - means[0]
        steady = gain > th("bfr_better") and all(b >= a - th("bfr_better") for a, b in zip(means, means[1:]))
        seq = " → ".join(f"{b:.1f}" for b in means) + " %"
        return [Check(f"V = 8 more than {th('bfr_better'):g} point above V = 1", gain > th("bfr_better"), seq),
                Check(f"rises steadily: that, and no step up in V drops it by more than {th('bfr_better'):g} point",
                      steady, seq)]

    from_v = facts.v_sweep(c)
    rows_ = v_rows(c)
    need = [("paper", TJ, "linn-convex")] + [(f"V{r['V']}", TJ, "linn-convex") for r in rows_ if r["V"] != 4]
    ours = (f"{from_v}; {facts.v_sweep(c, 'bfr1')}; per V: "
            + "; ".join(f"V={r['V']}: RMSE {ms(r['rmse'])} rad ({r['div']})" for r in rows_))
    return row(c, 9, "a larger V improves E4", "A larger V improves the fine-tuned E4 model (V = 1, 2, 4, 8)",
               "Sec. 4.1 (qualitative)", ours, bfr_verdict(checks, SEC31),
               f"linn-bench run two_joint --method linn-convex --seed {{{','.join(map(str, c.plan.seeds))}}} "
               "--set model.V={1,2,4,8}", need=need, figures=[(facts.FIG_V, from_v)])
