"""The claim table: one row per claim of the paper, its number, ours, and a verdict computed from ours.

Every verdict is computed from the numbers with the threshold stated in its row, so a rerun that
gives other numbers gives its own verdicts. One function per claim, grouped by experiment (E1, E2 and
E3, E4, three_joint, cost); :func:`claims` concatenates them in the report's order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from linn_bench.experiment import config
from linn_bench.methods.registry import get_method
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.results import (
    diverged_text,
    finite_mean,
    metric,
    ms,
    per_joint_mean,
    read_train_json,
    train_json_metric,
)
from linn_bench.reproduction.studies import gain_best, gain_rows, v_rows

R, P, N, T = "reproduced", "partly", "not reproduced", "not testable"
TJ, TH = "two_joint", "three_joint"


def _row(c: Ctx, claim: str, paper: str, ours: str, verdict: str, why: str, command: str,
         need: Sequence[tuple] = ()) -> dict[str, str]:
    """One row of the claim table.

    Args:
        c: the context.
        claim, paper, ours, verdict, why, command: the row's cells.
        need: the runs the claim reads, as ``(prefix, task, method[, period])`` for :meth:`Ctx.get`; if
            one has no result the verdict is "not testable".
    """
    missing = [f"{n[1]} {n[2]}" for n in need if not c.get(*n)]
    if missing:
        verdict, why = T, (f"its runs ({', '.join(missing)}) have no finished result (not run: the time budget "
                           "or --report-only; or failed)")
    return {"claim": claim, "paper": paper, "ours": ours, "verdict": verdict, "why": why, "command": command}


def _paper_tracking_and_bfrs(c: Ctx, task: str, method: str,
                             period: float | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A paper run's final tracking RMSE (tracking runs only), windowed and one-step BFR q̇ (every run)."""
    return (c.m("paper", task, method, "tracking_rmse_final", period),
            c.m("paper", task, method, "bfr_qd_window", period, ok_only=False),
            c.m("paper", task, method, "bfr_qd_onestep_final", period, ok_only=False))


# --- E1 (two_joint, linear eq. (21) LINN) -------------------------------------------------------


def e1_tracking(c: Ctx) -> dict[str, str]:
    """Claim 1: E1's tracking error converges to 0."""
    p = c.period(TJ, "linn")
    rmse = c.m("paper", TJ, "linn", "tracking_rmse_final")
    worst = np.nanmax(per_joint_mean(rmse)) if rmse.size else np.nan
    v = R if worst < 1e-3 else P if worst < 1e-2 else N
    best = gain_best(gain_rows(c))
    residual = (f"; the gain study tracks to {ms(best['rmse'])} rad with f = {best['f']:g}, κ = {best['kappa']:g} at "
                f"{c.pn(best['period'])}, so the residual error is the paper's slow adaptation gain, not the model class"
                if best is not None and best["rmse_mean"] < finite_mean(rmse) / 3 else "")
    return _row(c, "E1 (two_joint, linear eq. (21) LINN): tracking error converges to 0 after a few steps", "Fig. 3: → 0",
                f"final-half RMSE {ms(rmse)} rad at {c.pn(p)} ({c.div('paper', TJ, 'linn')}); initial error 0.09 rad",
                v, "threshold: worst joint < 1e-3 rad (1 % of the 0.1 rad reference) reproduced, < 1e-2 partly; "
                + (f"the error shrinks but does not reach 1 % of the reference in {c.plan.duration:g} s" if v != R
                   else "below 1 % of the reference")
                + residual, c.cmd("paper", TJ, "linn"), need=[("paper", TJ, "linn")])


def e1_onestep(c: Ctx) -> dict[str, str]:
    """Claim 2: E1's one-step prediction error converges to 0."""
    b1 = c.m("paper", TJ, "linn", "bfr_qd_onestep_final")
    bo = c.m("paper", TJ, "linn", "bfr_qd_onestep")
    low = np.nanmin(per_joint_mean(b1)) if b1.size else np.nan
    v = R if low >= 95 else P if low >= 80 else N
    return _row(c, "E1: one-step predictions of the fine-tuned LINN converge to the plant (Fig. 4(a))",
                "Fig. 4(a): error → 0",
                f"BFR q̇ one step, final model {ms(b1)} %; online (weights of each moment) {ms(bo)} %",
                v, "threshold: ≥ 95 % on every joint reproduced, ≥ 80 % partly (the true model scores ≥ 99 %)",
                c.cmd("paper", TJ, "linn"), need=[("paper", TJ, "linn")])


def e1_mismatch(c: Ctx) -> dict[str, str]:
    """Claim 3: E1's mismatch bound ε_max and the offline model's training MSE."""
    eps = c.m("paper", TJ, "linn-offline", "eps_max", ok_only=False)
    mse = train_json_metric(c.get("paper", TJ, "linn-offline"), TJ, "linn", "metrics", "train_tau_mse")
    eps_mean = per_joint_mean(eps)
    ratio = np.array([eps_mean[0] / 40.41, eps_mean[-1] / 5.82]) if eps.size else np.array([np.nan])
    mse_ratio = finite_mean(mse) / 1187.87
    v = R if np.all((ratio > 0.5) & (ratio < 2)) and 0.5 < mse_ratio < 2 else N
    return _row(c, "E1: mismatch bound ε_max = p − p̂ and training MSE of the offline model",
                "ε_max = [40.41, 5.82] N m; MSE 1187.87",
                f"ε_max {ms(eps)} N m (offline model in the loop); training MSE {ms(mse)}",
                v, f"within a factor 2 of both numbers counts as reproduced; ours are {ms(ratio.reshape(1, -1), '.2g')} × and "
                f"{mse_ratio:.2g} × the paper's: our PRBS data restart the arm (DESIGN §3), so both depend on data the paper "
                "does not specify", c.cmd("paper", TJ, "linn-offline"), need=[("paper", TJ, "linn-offline")])


def fine_tuning(c: Ctx) -> dict[str, str]:
    """Claim 4: online fine-tuning beats the same offline model in the same SMC, on both arms."""
    parts, better = [], []
    for task in (TJ, TH):
        a = c.m("paper", task, "linn", "tracking_rmse_final")
        o = c.m("paper", task, "linn-offline", "tracking_rmse_final")
        ok_a, ok_o = c.all_ok("paper", task, "linn"), c.all_ok("paper", task, "linn-offline")
        track_better = (ok_a and not ok_o) or (ok_a and ok_o and finite_mean(a) < finite_mean(o))
        if task == TJ:  # both track: their own episodes
            ba = c.m("paper", task, "linn", "bfr_qd_window", ok_only=False)
            bo_ = c.m("paper", task, "linn-offline", "bfr_qd_window", ok_only=False)
            where = "BFR q̇ 0.25 s windows along each run's episode"
        else:  # the offline runs diverge within a second: score both models on the held-out trajectory
            vname = c.v("paper", TH, "linn")
            ba = c.ho(vname, "linn", "bfr_qd_window_heldout")
            bo_ = c.ho(vname, "linn-offline", "bfr_qd_window_heldout")
            where = "held-out BFR q̇ 0.25 s windows"
        bfr_better = finite_mean(ba) > finite_mean(bo_) + 1
        better.append((track_better, bfr_better))
        parts.append(f"{task} at {c.pn(c.period(task, 'linn'))}: RMSE {ms(a)} vs {ms(o)} rad "
                     f"({c.div('paper', task, 'linn')} vs {c.div('paper', task, 'linn-offline')}); "
                     f"{where} {ms(ba, '.3g')} vs {ms(bo_, '.3g')} %")
    n_t, n_b = sum(t for t, _ in better), sum(b for _, b in better)
    v = R if n_t == 2 and n_b == 2 else P if n_t + n_b >= 2 else N
    return _row(c, "Online fine-tuning (linn) beats the same offline model in the same SMC (linn-offline)",
                "Sec. 4 (qualitative)",
                "; ".join(parts), v, f"fine-tuned better on tracking (lower final RMSE, or tracks where the offline model "
                f"diverges) on {n_t}/2 arms and on identification (mean BFR more than 1 point higher) on {n_b}/2 arms",
                c.cmd("paper", TJ, "linn") + " ; … --method linn-offline",
                need=[("paper", t, m) for t in (TJ, TH) for m in ("linn", "linn-offline")])


def e1_unsolvable_ode(c: Ctx) -> dict[str, str]:
    """Claim 5: the learned ODE of E1 cannot be solved at some states."""
    fails = []
    for seed, r in sorted(c.get("paper", TJ, "linn-offline").items()):
        tjs = read_train_json(r, TJ, "linn") or {}
        met = tjs.get("metrics", {})
        fails.append((met.get("onestep_failed", 0) or 0, met.get("sim_failed_at_s"),
                      r.get("metrics", {}).get("sim_failed_at_s")))
    n_fail = sum(1 for a, b, d in fails if a or b is not None or d is not None)
    v = R if n_fail > 0 else N
    detail = ", ".join(f"seed {i}: one-step failures {a}, test simulation fails at {b} s, episode simulation fails at {d} s"
                       for i, (a, b, d) in enumerate(fails))
    return _row(c, "E1: the learned ODE (10) cannot be solved at some states and inputs", "Sec. 4.1 (qualitative)",
                detail or "—", v, f"the offline E1 model's forward simulation fails (singular Ĥ or blow-up) for "
                f"{n_fail}/{len(fails)} seeds, where the true model's does not",
                "linn-bench train two_joint --method linn --seed 0", need=[("paper", TJ, "linn-offline")])


# --- E2 (4×64 tanh LINN) and E3 (augmented features) ---------------------------------------------


def e2_like_e3(c: Ctx) -> dict[str, str]:
    """Claim 6: E2 reaches an accuracy similar to E3 (Fig. 4(b), 4(c): the fine-tuned models' predictions)."""
    parts, verdicts = [], []
    for period in c.plan.periods:
        e2, b2, o2 = _paper_tracking_and_bfrs(c, TJ, "linn-mlp", period)
        e3, b3, o3 = _paper_tracking_and_bfrs(c, TJ, "linn-aug", period)
        ok2 = c.all_ok("paper", TJ, "linn-mlp", period)
        close = ok2 and finite_mean(b2) > finite_mean(b3) - 5 and finite_mean(o2) > finite_mean(o3) - 5
        verdicts.append(R if close else P if ok2 else N)
        parts.append(f"{c.pn(period)}: E2 BFR q̇ windows {ms(b2)} %, one step {ms(o2)} %, RMSE {ms(e2)} rad "
                     f"({c.div('paper', TJ, 'linn-mlp', period)}); E3 BFR windows {ms(b3)} %, one step {ms(o3)} %, "
                     f"RMSE {ms(e3)} rad")
    dp = c.period(TJ, "linn-mlp")
    v = verdicts[list(c.plan.periods).index(dp)] if dp in c.plan.periods else verdicts[0]
    return _row(c, "E2 (4×64 tanh LINN) reaches an accuracy similar to E3 (augmented features)", "Fig. 4(b) ≈ 4(c)",
                "; ".join(parts), v, "similar: E2 tracks on every seed and its mean windowed and one-step BFR q̇ (final "
                "model) are within 5 points of E3's (partly: E2 tracks but is further); verdict at E2's default period "
                f"({c.pn(dp)}); at 10 ms E2 diverges", c.cmd("paper", TJ, "linn-mlp", dp),
                need=[("paper", TJ, "linn-mlp"), ("paper", TJ, "linn-aug")])


def e3_below_oracle(c: Ctx) -> dict[str, str]:
    """Claim 7: E3's BFR stays below 100 % although its features span the true model."""
    b3 = c.m("paper", TJ, "linn-aug", "bfr_qd_window")
    bor = c.m("paper", TJ, "oracle", "bfr_qd_window")
    h_err = train_json_metric(c.get("paper", TJ, "linn-aug"), TJ, "linn-aug", "metrics", "H_rel_err")
    gap = np.nanmax(per_joint_mean(bor) - per_joint_mean(b3)) if b3.size and bor.size else np.nan
    v = R if gap > 1 else N
    return _row(c, "E3: BFR below 100 % although the augmented features span eq. (20) (effect of data and optimisation)",
                "Fig. 4(c) < 100 %",
                f"E3 BFR q̇ windows {ms(b3)} %, oracle {ms(bor)} %; offline H relative error {ms(h_err)}",
                v, "reproduced if the fine-tuned E3 is more than 1 point below the true model on some joint; the gap is "
                + (f"{gap:.2g} points" if np.isfinite(gap) else "unknown")
                + ("; the offline least-squares fit is nearly exact (Ĥ error < 1 %), so here the gap comes from the online "
                   "adaptation moving the weights, not from the data or the optimisation the paper names"
                   if np.isfinite(finite_mean(h_err)) and finite_mean(h_err) < 0.01 else ""),
                c.cmd("paper", TJ, "linn-aug"), need=[("paper", TJ, "linn-aug"), ("paper", TJ, "oracle")])


# --- E4 (convex H, law (19)) --------------------------------------------------------------------


def _adapted_weights(task: str, method: str) -> int:
    """How many weights the update law adapts for this method's model."""
    cfg = config.resolve(task, method)
    spec = get_method(method)
    n = 2 if task == "two_joint" else 3
    model = spec.build_model(task, n, cfg["model"])
    return int(sum(np.size(w) for w in model.control_model().weights.values()))


def e4_like_e2(c: Ctx) -> dict[str, str]:
    """Claim 8: E4 is comparable to E2 while adapting fewer weights; judged at E2's period (E2 diverges at 10 ms)."""
    n_e2, n_e4 = _adapted_weights(TJ, "linn-mlp"), _adapted_weights(TJ, "linn-convex")
    dp = c.period(TJ, "linn-mlp")
    parts, verdicts = [], {}
    for period in c.plan.periods:
        e4, b4, o4 = _paper_tracking_and_bfrs(c, TJ, "linn-convex", period)
        e2, b2, o2 = _paper_tracking_and_bfrs(c, TJ, "linn-mlp", period)
        ok4, ok2 = c.all_ok("paper", TJ, "linn-convex", period), c.all_ok("paper", TJ, "linn-mlp", period)
        comparable = ok4 and ok2 and finite_mean(b4) > finite_mean(b2) - 10 and finite_mean(o4) > finite_mean(o2) - 10
        verdicts[period] = R if comparable and n_e4 < n_e2 else P if ok4 and n_e4 < n_e2 else N
        parts.append(f"{c.pn(period)}: E4 BFR q̇ windows {ms(b4)} %, one step {ms(o4)} %, RMSE {ms(e4)} rad "
                     f"({c.div('paper', TJ, 'linn-convex', period)}); E2 BFR windows {ms(b2)} %, one step {ms(o2)} %, "
                     f"RMSE {ms(e2)} rad ({c.div('paper', TJ, 'linn-mlp', period)})")
    v = verdicts.get(dp, N)
    return _row(c, "E4 (convex H, V = 4, law (19)) is comparable to E2 while fine-tuning fewer weights", "Fig. 4(d) ≈ 4(b)",
                f"adapted weights E4 {n_e4} vs E2 {n_e2}; " + "; ".join(parts),
                v, "comparable: both track on every seed and E4's mean windowed and one-step BFR q̇ are within 10 points of "
                f"E2's (partly: E4 tracks but is further); judged at E2's default period ({c.pn(dp)}), where both run "
                f"(E4's own default is {c.pn(c.period(TJ, 'linn-convex'))})", c.cmd("paper", TJ, "linn-convex", dp),
                need=[("paper", TJ, "linn-convex", dp), ("paper", TJ, "linn-mlp", dp)])


def e4_larger_v(c: Ctx) -> dict[str, str]:
    """Claim 9: a larger V improves E4."""
    vs = v_rows(c)
    finite = [r for r in vs if np.isfinite(r["bfr_mean"])]
    if len(finite) == len(vs):
        bfrs = [r["bfr_mean"] for r in vs]
        mono = all(b2_ >= b1_ - 1 for b1_, b2_ in zip(bfrs, bfrs[1:]))
        v = R if mono and bfrs[-1] > bfrs[0] + 1 else P if bfrs[-1] > bfrs[0] + 1 else N
        why = (f"mean windowed BFR q̇ {' → '.join(f'{b:.1f}' for b in bfrs)} % for V = "
               f"{', '.join(str(r['V']) for r in vs)}; reproduced if it never drops by more than 1 point as V grows "
               "and V = 8 beats V = 1 by more than 1 point, partly if only the latter")
    else:
        v, why = T, f"runs missing for V = {', '.join(str(r['V']) for r in vs if not np.isfinite(r['bfr_mean']))}"
    return _row(c, "A larger V improves the fine-tuned E4 model (V = 1, 2, 4, 8)", "Sec. 4.1 (qualitative)",
                "; ".join(f"V={r['V']}: BFR q̇ windows {ms(r['bfr'])} %, one step {ms(r['bfr1'])} %, RMSE {ms(r['rmse'])} rad "
                          f"({r['div']})" for r in vs),
                v, why, f"linn-bench run two_joint --method linn-convex --seed {{{','.join(map(str, c.plan.seeds))}}} "
                "--set model.V={1,2,4,8}", need=[("paper", TJ, "linn-convex")])


# --- three_joint --------------------------------------------------------------------------------


def three_joint_control(c: Ctx) -> dict[str, str]:
    """Claim 10: three_joint is controlled acceptably despite the poor offline model."""
    p3 = c.period(TH, "linn")
    mse3 = train_json_metric(c.get("paper", TH, "linn"), TH, "linn", "metrics", "train_tau_mse")
    r3 = c.m("paper", TH, "linn", "tracking_rmse_final")
    ok3 = c.all_ok("paper", TH, "linn")
    worst = np.nanmax(per_joint_mean(r3)) if r3.size else np.nan
    v = R if ok3 and worst < 0.05 else P if ok3 else N
    others = [f"{c.pn(q)}: linn {c.div('paper', TH, 'linn', q)}, linn-offline {c.div('paper', TH, 'linn-offline', q)}"
              for q in c.plan.periods]
    return _row(c, "three_joint: acceptable control despite the poor offline model (insufficient closed-loop data)",
                "MSE 66.83; Fig. 5", f"paper preset (5 undithered closed-loop periods, Adam on (9)): training MSE "
                f"{ms(mse3)}; linn at {c.pn(p3)} final RMSE {ms(r3)} rad ({c.div('paper', TH, 'linn')}); "
                + "; ".join(others),
                v, "acceptable: no seed diverges in 20 s and final RMSE < 0.05 rad on every joint",
                c.cmd("paper", TH, "linn"), need=[("paper", TH, "linn")])


def _joints_2_3(x: np.ndarray) -> np.ndarray:
    """Joints 2 and 3 of a (seeds, joints) array (all of it if it has fewer than three joints)."""
    return np.atleast_2d(x)[:, 1:3] if np.atleast_2d(x).shape[1] >= 3 else np.atleast_2d(x)


def three_joint_identification(c: Ctx) -> dict[str, str]:
    """Claim 11: three_joint identification improves with fine-tuning; BFR q̇ of joints 2, 3 against the paper's."""
    vname = c.v("paper", TH, "linn")
    ho = {(m, k): _joints_2_3(c.ho(vname, m, f"{k}_heldout")) for m in ("linn", "linn-offline")
          for k in ("bfr_qd_onestep_final", "bfr_qd_window")}
    ep1 = _joints_2_3(c.m("paper", TH, "linn", "bfr_qd_onestep_final"))
    epw = _joints_2_3(c.m("paper", TH, "linn", "bfr_qd_window"))
    improves = (finite_mean(ho[("linn", "bfr_qd_onestep_final")]) > finite_mean(ho[("linn-offline", "bfr_qd_onestep_final")])
                and finite_mean(ho[("linn", "bfr_qd_window")]) >= finite_mean(ho[("linn-offline", "bfr_qd_window")]))
    paper = np.array([91.40, 89.40])
    near = bool(ep1.size) and bool(np.all(np.abs(per_joint_mean(ep1) - paper) < 5))
    v = R if improves and near else P if improves or near else N
    return _row(c, "three_joint: online fine-tuning improves identification; BFR_q̇ of joints 2, 3 after fine-tuning",
                "BFR_q̇ = [91.40, 89.40] %",
                f"joints 2/3 along the tracking episode, final model: one step {ms(ep1)} %, 0.25 s windows {ms(epw)} % "
                f"(the offline model's own runs diverge, {c.div('paper', TH, 'linn-offline')}); on the held-out T = 12 s "
                f"trajectory, final vs offline model: one step {ms(ho[('linn', 'bfr_qd_onestep_final')])} vs "
                f"{ms(ho[('linn-offline', 'bfr_qd_onestep_final')])} %, windows {ms(ho[('linn', 'bfr_qd_window')])} vs "
                f"{ms(ho[('linn-offline', 'bfr_qd_window')])} %",
                v, "reproduced: the final model beats the offline one on the held-out trajectory (one step and windows) "
                "and its one-step BFR on the episode is within 5 points of the paper's; the 0.25 s windowed BFR stays "
                "far below (the fine-tuned model is good one step ahead, not over many steps)",
                c.cmd("paper", TH, "linn"), need=[("paper", TH, "linn"), ("paper", TH, "linn-offline")])


def three_joint_refit(c: Ctx) -> dict[str, str]:
    """Claim 12: refitting offline on the closed-loop data improves control and identification."""
    claim = "Refitting the LINN offline on the closed-loop data improves control and identification"
    vname = c.v("paper", TH, "linn")
    rv = c.v("refit", TH, "linn")
    ref_off = c.res.get(rv, TH, "linn-offline")
    if not ref_off:
        return _row(c, claim, "Sec. 4.2 (qualitative)", "—", T, "no refit run finished (no recorded adaptive "
                    "three_joint episode, or the time budget ran out)", "—")
    ref_ad = c.res.get(rv, TH, "linn")
    warm = c.res.get(c.v("warm", TH, "linn"), TH, "linn-offline")
    t_ref = metric(ref_off, "tracking_rmse_final")
    t_off = c.m("paper", TH, "linn-offline", "tracking_rmse_final")
    t_ad = c.m("paper", TH, "linn", "tracking_rmse_final")
    t_rad = metric(ref_ad, "tracking_rmse_final")
    h_ref = c.ho(rv, "linn-offline", "bfr_qd_window_heldout")
    h_off = c.ho(vname, "linn-offline", "bfr_qd_window_heldout")
    o_ref = c.ho(rv, "linn-offline", "bfr_qd_onestep_final_heldout")
    o_off = c.ho(vname, "linn-offline", "bfr_qd_onestep_final_heldout")
    h_rad = c.ho(rv, "linn", "bfr_qd_window_heldout")
    h_warm = c.ho(c.v("warm", TH, "linn"), "linn-offline", "bfr_qd_window_heldout")
    ok_ref = all(r.get("status") == "ok" for r in ref_off.values())
    ok_off = c.all_ok("paper", TH, "linn-offline")
    control_better = (ok_ref and not ok_off) or (ok_ref and ok_off and finite_mean(t_ref) < finite_mean(t_off))
    id_better = finite_mean(o_ref) > finite_mean(o_off) and finite_mean(h_ref) >= finite_mean(h_off)
    v = R if control_better and id_better else P if control_better or id_better else N
    mse_rec = [r["train_json"]["metrics"].get("recorded_tau_mse") for r in c.refits if r.get("ok")]
    return _row(c, claim, "Sec. 4.2, last sentence (qualitative)",
                f"offline model refitted on preset data + the adaptive run's episode: in the SMC without adaptation "
                f"RMSE {ms(t_ref)} rad ({diverged_text(ref_off)}) vs the original {ms(t_off)} "
                f"({c.div('paper', TH, 'linn-offline')}); held-out BFR q̇ one step {ms(o_ref)} vs {ms(o_off)} %, windows "
                f"{ms(h_ref)} vs {ms(h_off)} %; with adaptation "
                f"RMSE {ms(t_rad)} ({diverged_text(ref_ad)}) vs {ms(t_ad)}, held-out BFR {ms(h_rad)} %; "
                f"warm start from the final weights, no adaptation: {diverged_text(warm)}, held-out BFR {ms(h_warm)} %; "
                f"refit τ MSE on the recorded episode {ms(np.array(mse_rec, dtype=float).reshape(-1, 1))}",
                v, "control better: the refit offline model tracks (or tracks better) where the original diverges; "
                "identification better: higher held-out one-step BFR and windowed BFR not lower",
                "linn-bench train three_joint --method linn --episodes <linn run dir> ; linn-bench run three_joint "
                "--method linn-offline --set control.init_from=<refit folder>")


# --- cost ---------------------------------------------------------------------------------------


def _cost_rows(c: Ctx) -> dict[str, dict[str, dict[str, Any]]]:
    """Training time and median controller time per control step of the paper runs (each method's
    own training protocol; the benchmark sweep's runs)."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for method in ("linn", "lnn", "delan"):
        out[method] = {}
        for task in (TJ, TH):
            d = c.get("paper", task, method)
            train = finite_mean(metric(d, "train_s", "timing", ok_only=False))
            step = finite_mean(metric(d, "control_step_us_median", "timing", ok_only=False))
            spe = finite_mean(train_json_metric(d, task, method, "timing", "seconds_per_epoch"))
            epochs = finite_mean(train_json_metric(d, task, method, "training", "epochs"))
            note = (f" ({spe:.3g} s/epoch × {epochs:.0f})" if np.isfinite(spe) and np.isfinite(epochs) and method != "linn"
                    else "")
            out[method][task] = {"train_s": train, "step_us": step, "note": note,
                                 "period": c.pn(c.period(task, method))}
    return out


def cost(c: Ctx) -> dict[str, str]:
    """Claim 13: LINN is cheaper to train and to run than LNN and DeLaN."""
    rows = _cost_rows(c)
    others = [(m, t) for m in ("lnn", "delan") for t in (TJ, TH)]
    train_cheaper = all(rows["linn"][t]["train_s"] < rows[m][t]["train_s"] for m, t in others)
    step_cheaper = all(rows["linn"][t]["step_us"] < rows[m][t]["step_us"] for m, t in others)
    v = R if train_cheaper and step_cheaper else P if train_cheaper or step_cheaper else N
    text = "; ".join(f"{m} {t}: train {rows[m][t]['train_s']:.3g} s{rows[m][t]['note']}, control "
                     f"{rows[m][t]['step_us']:.3g} µs/step at {rows[m][t]['period']}" for m in ("linn", "lnn", "delan")
                     for t in (TJ, TH))
    return _row(c, "LINN is cheaper to train and to run than LNN (Cranmer) and DeLaN (Lutter)", "Sec. 3.1 (qualitative)",
                text, v, "per arm, the same arm, period and machine: LINN's training time and median controller time "
                f"per control step below both LNN's and DeLaN's (train: {'yes' if train_cheaper else 'no'}, run: "
                f"{'yes' if step_cheaper else 'no'}); each model trained by its own protocol (the benchmark's runs)",
                "linn-bench sweep benchmark", need=[("paper", t, m) for t in (TJ, TH) for m in ("linn", "lnn", "delan")])


#: The claims in the report's order (row 1 to 13).
CLAIMS: tuple[Callable[[Ctx], dict[str, str]], ...] = (
    e1_tracking, e1_onestep, e1_mismatch, fine_tuning, e1_unsolvable_ode,
    e2_like_e3, e3_below_oracle,
    e4_like_e2, e4_larger_v,
    three_joint_control, three_joint_identification, three_joint_refit,
    cost,
)


def claims(c: Ctx) -> list[dict[str, str]]:
    """Every claim's row: ``claim``, ``paper``, ``ours``, ``verdict``, ``why`` and ``command``."""
    return [claim(c) for claim in CLAIMS]
