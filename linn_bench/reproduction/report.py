"""The reproduction report: claim table, control-period table, gain study, and the figures.

Every verdict is computed from the numbers with the threshold stated in its line, so a rerun that
gives other numbers gives its own verdicts.
"""

from __future__ import annotations

import datetime
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.fileio import write_bytes_atomically

R, P, N, T = "reproduced", "partly", "not reproduced", "not testable"
FIG = "reproduction"  # the figures' folder beside the report (reproduce.FIG_DIR)


def _rp():
    from linn_bench.reproduction import run as reproduce

    return reproduce


def _train_json(result: dict, task: str, model_method: str) -> dict | None:
    """The train.json of the model a run used (the model cache entry of its configuration)."""
    from linn_bench.core import paths

    folder, cfg = result.get("_folder"), result.get("config")
    if not folder or not isinstance(cfg, dict):
        return None
    path = paths.model_dir(Path(folder), task, model_method, int(result.get("seed", 0)), cfg) / "train.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _tj_metric(by_seed: dict[int, dict], task: str, model_method: str, *keys: str) -> np.ndarray:
    rows = []
    for seed in sorted(by_seed):
        tj = _train_json(by_seed[seed], task, model_method)
        value: Any = tj
        for k in keys:
            value = value.get(k) if isinstance(value, dict) else None
        rows.append(np.atleast_1d(np.asarray(value, dtype=float)) if value is not None else None)
    width = max((len(r) for r in rows if r is not None), default=1)
    return np.array([r if r is not None else np.full(width, np.nan) for r in rows]) if rows else np.full((0, 1), np.nan)


def _mean(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _per_joint_mean(x: np.ndarray) -> np.ndarray:
    x = np.atleast_2d(np.asarray(x, dtype=float))
    with np.errstate(all="ignore"):
        return np.array([np.nanmean(c) if np.isfinite(c).any() else np.nan for c in x.T])


class Ctx:
    """What the claim functions need: the results, the plan and the helpers."""

    def __init__(self, plan, res, refits, heldout):
        self.plan, self.res, self.refits, self.heldout_scores = plan, res, refits, heldout
        self.rp = _rp()

    def period(self, task: str, method: str):
        return self.rp.default_period_of(task, method, self.plan.periods)

    def v(self, prefix: str, task: str, method: str, period=None) -> str:
        p = self.period(task, method) if period is None else period
        return f"{prefix}-{self.rp._pname(p)}"

    def get(self, prefix: str, task: str, method: str, period=None) -> dict[int, dict]:
        return self.res.get(self.v(prefix, task, method, period), task, method)

    def m(self, prefix: str, task: str, method: str, key: str, period=None, ok_only: bool = True) -> np.ndarray:
        return self.rp.metric(self.get(prefix, task, method, period), key, ok_only=ok_only)

    def cmd(self, prefix: str, task: str, method: str, period=None) -> str:
        return self.res.command(self.v(prefix, task, method, period), task, method)

    def div(self, prefix: str, task: str, method: str, period=None) -> str:
        return self.rp.diverged_text(self.get(prefix, task, method, period))

    def all_ok(self, prefix: str, task: str, method: str, period=None) -> bool:
        d = self.get(prefix, task, method, period)
        return bool(d) and all(r.get("status") == "ok" for r in d.values())

    def ho(self, variant: str, method: str, key: str) -> np.ndarray:
        return self.rp.heldout(self.heldout_scores, variant, method, key)

    def pn(self, period) -> str:
        return "10 ms" if period == 0.01 else "1 ms" if period == 0.001 else "the task default"


def ms(x, fmt=".3g"):
    return _rp().ms(x, fmt)


# ---------------------------------------------------------------------------------------------
# The claims


def _paper_tracking_and_bfrs(c: Ctx, task: str, method: str, period) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A paper run's final tracking RMSE (tracking runs only), windowed and one-step BFR q̇ (every run)."""
    return (c.m("paper", task, method, "tracking_rmse_final", period),
            c.m("paper", task, method, "bfr_qd_window", period, ok_only=False),
            c.m("paper", task, method, "bfr_qd_onestep_final", period, ok_only=False))


def claims(c: Ctx) -> list[dict[str, str]]:
    rows = []

    def row(claim, paper, ours, verdict, why, command, need=()):
        missing = [f"{n[1]} {n[2]}" for n in need if not c.get(*n)]
        if missing:
            verdict, why = T, f"its runs ({', '.join(missing)}) did not finish within the time budget"
        rows.append({"claim": claim, "paper": paper, "ours": ours, "verdict": verdict, "why": why, "command": command})

    tj, th = "two_joint", "three_joint"
    # C1: E1 tracking error -> 0
    p = c.period(tj, "linn")
    rmse = c.m("paper", tj, "linn", "tracking_rmse_final")
    worst = np.nanmax(_per_joint_mean(rmse)) if rmse.size else np.nan
    v = R if worst < 1e-3 else P if worst < 1e-2 else N
    best = gain_best(gain_rows(c))
    residual = (f"; the gain study tracks to {ms(best['rmse'])} rad with f = {best['f']:g}, κ = {best['kappa']:g} at "
                f"{c.pn(best['period'])}, so the residual error is the paper's slow adaptation gain, not the model class"
                if best is not None and best["rmse_mean"] < _mean(rmse) / 3 else "")
    row("E1 (two_joint, linear eq. (21) LINN): tracking error converges to 0 after a few steps", "Fig. 3: → 0",
        f"final-half RMSE {ms(rmse)} rad at {c.pn(p)} ({c.div('paper', tj, 'linn')}); initial error 0.09 rad",
        v, "threshold: worst joint < 1e-3 rad (1 % of the 0.1 rad reference) reproduced, < 1e-2 partly; "
        + (f"the error shrinks but does not reach 1 % of the reference in {c.plan.duration:g} s" if v != R else "below 1 % of the reference")
        + residual, c.cmd("paper", tj, "linn"), need=[("paper", tj, "linn")])
    # C2: E1 one-step prediction error -> 0
    b1 = c.m("paper", tj, "linn", "bfr_qd_onestep_final")
    bo = c.m("paper", tj, "linn", "bfr_qd_onestep")
    low = np.nanmin(_per_joint_mean(b1)) if b1.size else np.nan
    v = R if low >= 95 else P if low >= 80 else N
    row("E1: one-step predictions of the fine-tuned LINN converge to the plant (Fig. 4(a))", "Fig. 4(a): error → 0",
        f"BFR q̇ one step, final model {ms(b1)} %; online (weights of each moment) {ms(bo)} %",
        v, "threshold: ≥ 95 % on every joint reproduced, ≥ 80 % partly (the true model scores ≥ 99 %)", c.cmd("paper", tj, "linn"), need=[("paper", tj, "linn")])
    # C3: eps_max and training MSE
    eps = c.m("paper", tj, "linn-offline", "eps_max", ok_only=False)
    mse = _tj_metric(c.get("paper", tj, "linn-offline"), tj, "linn", "metrics", "train_tau_mse")
    eps_mean = _per_joint_mean(eps)
    ratio = np.array([eps_mean[0] / 40.41, eps_mean[-1] / 5.82]) if eps.size else np.array([np.nan])
    mse_ratio = _mean(mse) / 1187.87
    v = R if np.all((ratio > 0.5) & (ratio < 2)) and 0.5 < mse_ratio < 2 else N
    row("E1: mismatch bound ε_max = p − p̂ and training MSE of the offline model", "ε_max = [40.41, 5.82] N m; MSE 1187.87",
        f"ε_max {ms(eps)} N m (offline model in the loop); training MSE {ms(mse)}",
        v, f"within a factor 2 of both numbers counts as reproduced; ours are {ms(ratio.reshape(1, -1), '.2g')} × and "
        f"{mse_ratio:.2g} × the paper's: our PRBS data restart the arm (DESIGN §3), so both depend on data the paper "
        "does not specify", c.cmd("paper", tj, "linn-offline"), need=[("paper", tj, "linn-offline")])
    # C4: online fine-tuning beats the same model without it
    parts, better = [], []
    for task in (tj, th):
        a = c.m("paper", task, "linn", "tracking_rmse_final")
        o = c.m("paper", task, "linn-offline", "tracking_rmse_final")
        ok_a, ok_o = c.all_ok("paper", task, "linn"), c.all_ok("paper", task, "linn-offline")
        track_better = (ok_a and not ok_o) or (ok_a and ok_o and _mean(a) < _mean(o))
        if task == tj:  # both track: their own episodes
            ba = c.m("paper", task, "linn", "bfr_qd_window", ok_only=False)
            bo_ = c.m("paper", task, "linn-offline", "bfr_qd_window", ok_only=False)
            where = "BFR q̇ 0.25 s windows along each run's episode"
        else:  # the offline runs diverge within a second: score both models on the held-out trajectory
            vname = c.v("paper", th, "linn")
            ba = c.ho(vname, "linn", "bfr_qd_window_heldout")
            bo_ = c.ho(vname, "linn-offline", "bfr_qd_window_heldout")
            where = "held-out BFR q̇ 0.25 s windows"
        bfr_better = _mean(ba) > _mean(bo_) + 1
        better.append((track_better, bfr_better))
        parts.append(f"{task} at {c.pn(c.period(task, 'linn'))}: RMSE {ms(a)} vs {ms(o)} rad "
                     f"({c.div('paper', task, 'linn')} vs {c.div('paper', task, 'linn-offline')}); "
                     f"{where} {ms(ba, '.3g')} vs {ms(bo_, '.3g')} %")
    n_t, n_b = sum(t for t, _ in better), sum(b for _, b in better)
    v = R if n_t == 2 and n_b == 2 else P if n_t + n_b >= 2 else N
    row("Online fine-tuning (linn) beats the same offline model in the same SMC (linn-offline)", "Sec. 4 (qualitative)",
        "; ".join(parts), v, f"fine-tuned better on tracking (lower final RMSE, or tracks where the offline model "
        f"diverges) on {n_t}/2 arms and on identification (mean BFR more than 1 point higher) on {n_b}/2 arms",
        c.cmd("paper", tj, "linn") + " ; … --method linn-offline",
        need=[("paper", t, m) for t in (tj, th) for m in ("linn", "linn-offline")])
    # C5: the learned ODE of E1 cannot be solved at some states
    fails = []
    for seed, r in sorted(c.get("paper", tj, "linn-offline").items()):
        tjs = _train_json(r, tj, "linn") or {}
        met = tjs.get("metrics", {})
        fails.append((met.get("onestep_failed", 0) or 0, met.get("sim_failed_at_s"), r.get("metrics", {}).get("sim_failed_at_s")))
    n_fail = sum(1 for a, b, d in fails if a or b is not None or d is not None)
    v = R if n_fail > 0 else N
    detail = ", ".join(f"seed {i}: one-step failures {a}, test simulation fails at {b} s, episode simulation fails at {d} s"
                       for i, (a, b, d) in enumerate(fails))
    row("E1: the learned ODE (10) cannot be solved at some states and inputs", "Sec. 4.1 (qualitative)",
        detail or "—", v, f"the offline E1 model's forward simulation fails (singular Ĥ or blow-up) for {n_fail}/{len(fails)} "
        "seeds, where the true model's does not", "linn-bench train two_joint --method linn --seed 0",
        need=[("paper", tj, "linn-offline")])
    # C6: E2 similar to E3 (Fig. 4(b), 4(c): the fine-tuned models' predictions)
    parts, verdicts = [], []
    for period in c.plan.periods:
        e2, b2, o2 = _paper_tracking_and_bfrs(c, tj, "linn-mlp", period)
        e3, b3, o3 = _paper_tracking_and_bfrs(c, tj, "linn-aug", period)
        ok2 = c.all_ok("paper", tj, "linn-mlp", period)
        close = ok2 and _mean(b2) > _mean(b3) - 5 and _mean(o2) > _mean(o3) - 5
        verdicts.append(R if close else P if ok2 else N)
        parts.append(f"{c.pn(period)}: E2 BFR q̇ windows {ms(b2)} %, one step {ms(o2)} %, RMSE {ms(e2)} rad "
                     f"({c.div('paper', tj, 'linn-mlp', period)}); E3 BFR windows {ms(b3)} %, one step {ms(o3)} %, "
                     f"RMSE {ms(e3)} rad")
    dp = c.period(tj, "linn-mlp")
    v = verdicts[list(c.plan.periods).index(dp)] if dp in c.plan.periods else verdicts[0]
    row("E2 (4×64 tanh LINN) reaches an accuracy similar to E3 (augmented features)", "Fig. 4(b) ≈ 4(c)",
        "; ".join(parts), v, "similar: E2 tracks on every seed and its mean windowed and one-step BFR q̇ (final model) are "
        "within 5 points of E3's (partly: E2 tracks but is further); verdict at E2's default period "
        f"({c.pn(dp)}); at 10 ms E2 diverges", c.cmd("paper", tj, "linn-mlp", dp),
        need=[("paper", tj, "linn-mlp"), ("paper", tj, "linn-aug")])
    # C7: E3 BFR below 100 %
    b3 = c.m("paper", tj, "linn-aug", "bfr_qd_window")
    bor = c.m("paper", tj, "oracle", "bfr_qd_window")
    h_err = _tj_metric(c.get("paper", tj, "linn-aug"), tj, "linn-aug", "metrics", "H_rel_err")
    gap = np.nanmax(_per_joint_mean(bor) - _per_joint_mean(b3)) if b3.size and bor.size else np.nan
    v = R if gap > 1 else N
    row("E3: BFR below 100 % although the augmented features span eq. (20) (effect of data and optimisation)",
        "Fig. 4(c) < 100 %", f"E3 BFR q̇ windows {ms(b3)} %, oracle {ms(bor)} %; offline H relative error {ms(h_err)}",
        v, "reproduced if the fine-tuned E3 is more than 1 point below the true model on some joint; the gap is "
        + (f"{gap:.2g} points" if np.isfinite(gap) else "unknown")
        + ("; the offline least-squares fit is nearly exact (Ĥ error < 1 %), so here the gap comes from the online "
           "adaptation moving the weights, not from the data or the optimisation the paper names"
           if np.isfinite(_mean(h_err)) and _mean(h_err) < 0.01 else ""),
        c.cmd("paper", tj, "linn-aug"), need=[("paper", tj, "linn-aug"), ("paper", tj, "oracle")])
    # C8: E4 comparable to E2 while adapting fewer weights; judged at E2's period (E2 diverges at 10 ms)
    n_e2, n_e4 = _adapted_weights(tj, "linn-mlp"), _adapted_weights(tj, "linn-convex")
    parts, verdicts = [], {}
    for period in c.plan.periods:
        e4, b4, o4 = _paper_tracking_and_bfrs(c, tj, "linn-convex", period)
        e2, b2, o2 = _paper_tracking_and_bfrs(c, tj, "linn-mlp", period)
        ok4, ok2 = c.all_ok("paper", tj, "linn-convex", period), c.all_ok("paper", tj, "linn-mlp", period)
        comparable = ok4 and ok2 and _mean(b4) > _mean(b2) - 10 and _mean(o4) > _mean(o2) - 10
        verdicts[period] = R if comparable and n_e4 < n_e2 else P if ok4 and n_e4 < n_e2 else N
        parts.append(f"{c.pn(period)}: E4 BFR q̇ windows {ms(b4)} %, one step {ms(o4)} %, RMSE {ms(e4)} rad "
                     f"({c.div('paper', tj, 'linn-convex', period)}); E2 BFR windows {ms(b2)} %, one step {ms(o2)} %, "
                     f"RMSE {ms(e2)} rad ({c.div('paper', tj, 'linn-mlp', period)})")
    v = verdicts.get(dp, N)
    row("E4 (convex H, V = 4, law (19)) is comparable to E2 while fine-tuning fewer weights", "Fig. 4(d) ≈ 4(b)",
        f"adapted weights E4 {n_e4} vs E2 {n_e2}; " + "; ".join(parts),
        v, "comparable: both track on every seed and E4's mean windowed and one-step BFR q̇ are within 10 points of "
        f"E2's (partly: E4 tracks but is further); judged at E2's default period ({c.pn(dp)}), where both run "
        f"(E4's own default is {c.pn(c.period(tj, 'linn-convex'))})", c.cmd("paper", tj, "linn-convex", dp),
        need=[("paper", tj, "linn-convex", dp), ("paper", tj, "linn-mlp", dp)])
    # C9: larger V improves E4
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
    row("A larger V improves the fine-tuned E4 model (V = 1, 2, 4, 8)", "Sec. 4.1 (qualitative)",
        "; ".join(f"V={r['V']}: BFR q̇ windows {ms(r['bfr'])} %, one step {ms(r['bfr1'])} %, RMSE {ms(r['rmse'])} rad "
                  f"({r['div']})" for r in vs),
        v, why, f"linn-bench run two_joint --method linn-convex --seed {{{','.join(map(str, c.plan.seeds))}}} "
        "--set model.V={1,2,4,8}", need=[("paper", tj, "linn-convex")])
    # C10: three_joint acceptable control despite the poor model
    p3 = c.period(th, "linn")
    mse3 = _tj_metric(c.get("paper", th, "linn"), th, "linn", "metrics", "train_tau_mse")
    r3 = c.m("paper", th, "linn", "tracking_rmse_final")
    ok3 = c.all_ok("paper", th, "linn")
    worst = np.nanmax(_per_joint_mean(r3)) if r3.size else np.nan
    v = R if ok3 and worst < 0.05 else P if ok3 else N
    others = [f"{c.pn(q)}: linn {c.div('paper', th, 'linn', q)}, linn-offline {c.div('paper', th, 'linn-offline', q)}"
              for q in c.plan.periods]
    row("three_joint: acceptable control despite the poor offline model (insufficient closed-loop data)",
        "MSE 66.83; Fig. 5", f"paper preset (5 undithered closed-loop periods, Adam on (9)): training MSE {ms(mse3)}; "
        f"linn at {c.pn(p3)} final RMSE {ms(r3)} rad ({c.div('paper', th, 'linn')}); " + "; ".join(others),
        v, "acceptable: no seed diverges in 20 s and final RMSE < 0.05 rad on every joint", c.cmd("paper", th, "linn"), need=[("paper", th, "linn")])
    # C11: three_joint identification improves with fine-tuning
    vname = c.v("paper", th, "linn")
    j23 = lambda x: np.atleast_2d(x)[:, 1:3] if np.atleast_2d(x).shape[1] >= 3 else np.atleast_2d(x)  # noqa: E731
    ho = {(m, k): j23(c.ho(vname, m, f"{k}_heldout")) for m in ("linn", "linn-offline")
          for k in ("bfr_qd_onestep_final", "bfr_qd_window")}
    ep1 = j23(c.m("paper", th, "linn", "bfr_qd_onestep_final"))
    epw = j23(c.m("paper", th, "linn", "bfr_qd_window"))
    improves = (_mean(ho[("linn", "bfr_qd_onestep_final")]) > _mean(ho[("linn-offline", "bfr_qd_onestep_final")])
                and _mean(ho[("linn", "bfr_qd_window")]) >= _mean(ho[("linn-offline", "bfr_qd_window")]))
    paper = np.array([91.40, 89.40])
    near = bool(ep1.size) and bool(np.all(np.abs(_per_joint_mean(ep1) - paper) < 5))
    v = R if improves and near else P if improves or near else N
    row("three_joint: online fine-tuning improves identification; BFR_q̇ of joints 2, 3 after fine-tuning",
        "BFR_q̇ = [91.40, 89.40] %",
        f"joints 2/3 along the tracking episode, final model: one step {ms(ep1)} %, 0.25 s windows {ms(epw)} % "
        f"(the offline model's own runs diverge, {c.div('paper', th, 'linn-offline')}); on the held-out T = 12 s "
        f"trajectory, final vs offline model: one step {ms(ho[('linn', 'bfr_qd_onestep_final')])} vs "
        f"{ms(ho[('linn-offline', 'bfr_qd_onestep_final')])} %, windows {ms(ho[('linn', 'bfr_qd_window')])} vs "
        f"{ms(ho[('linn-offline', 'bfr_qd_window')])} %",
        v, "reproduced: the final model beats the offline one on the held-out trajectory (one step and windows) "
        "and its one-step BFR on the episode is within 5 points of the paper's; the 0.25 s windowed BFR stays "
        "far below (the fine-tuned model is good one step ahead, not over many steps)",
        c.cmd("paper", th, "linn"), need=[("paper", th, "linn"), ("paper", th, "linn-offline")])
    # C12: refit offline on closed-loop data
    rv = c.v("refit", th, "linn")
    ref_off = c.res.get(rv, th, "linn-offline")
    ref_ad = c.res.get(rv, th, "linn")
    warm = c.res.get(c.v("warm", th, "linn"), th, "linn-offline")
    if ref_off:
        t_ref = c.rp.metric(ref_off, "tracking_rmse_final")
        t_off = c.m("paper", th, "linn-offline", "tracking_rmse_final")
        t_ad = c.m("paper", th, "linn", "tracking_rmse_final")
        t_rad = c.rp.metric(ref_ad, "tracking_rmse_final")
        h_ref = c.ho(rv, "linn-offline", "bfr_qd_window_heldout")
        h_off = c.ho(vname, "linn-offline", "bfr_qd_window_heldout")
        o_ref = c.ho(rv, "linn-offline", "bfr_qd_onestep_final_heldout")
        o_off = c.ho(vname, "linn-offline", "bfr_qd_onestep_final_heldout")
        h_rad = c.ho(rv, "linn", "bfr_qd_window_heldout")
        h_warm = c.ho(c.v("warm", th, "linn"), "linn-offline", "bfr_qd_window_heldout")
        ok_ref = all(r.get("status") == "ok" for r in ref_off.values())
        ok_off = c.all_ok("paper", th, "linn-offline")
        control_better = (ok_ref and not ok_off) or (ok_ref and ok_off and _mean(t_ref) < _mean(t_off))
        id_better = _mean(o_ref) > _mean(o_off) and _mean(h_ref) >= _mean(h_off)
        v = R if control_better and id_better else P if control_better or id_better else N
        mse_rec = [r["train_json"]["metrics"].get("recorded_tau_mse") for r in c.refits if r.get("ok")]
        row("Refitting the LINN offline on the closed-loop data improves control and identification",
            "Sec. 4.2, last sentence (qualitative)",
            f"offline model refitted on preset data + the adaptive run's episode: in the SMC without adaptation "
            f"RMSE {ms(t_ref)} rad ({c.rp.diverged_text(ref_off)}) vs the original {ms(t_off)} "
            f"({c.div('paper', th, 'linn-offline')}); held-out BFR q̇ one step {ms(o_ref)} vs {ms(o_off)} %, windows "
            f"{ms(h_ref)} vs {ms(h_off)} %; with adaptation "
            f"RMSE {ms(t_rad)} ({c.rp.diverged_text(ref_ad)}) vs {ms(t_ad)}, held-out BFR {ms(h_rad)} %; "
            f"warm start from the final weights, no adaptation: {c.rp.diverged_text(warm)}, held-out BFR {ms(h_warm)} %; "
            f"refit τ MSE on the recorded episode {ms(np.array(mse_rec, dtype=float).reshape(-1, 1))}",
            v, "control better: the refit offline model tracks (or tracks better) where the original diverges; "
            "identification better: higher held-out one-step BFR and windowed BFR not lower",
            "linn-bench train three_joint --method linn --episodes <linn run dir> ; linn-bench run three_joint "
            "--method linn-offline --set control.init_from=<refit folder>")
    else:
        row("Refitting the LINN offline on the closed-loop data improves control and identification",
            "Sec. 4.2 (qualitative)", "—", T, "no refit run finished (no recorded adaptive three_joint episode, or "
            "the time budget ran out)", "—")
    # C13: cost
    cost = _cost_rows(c)
    others = [(m, t) for m in ("lnn", "delan") for t in (tj, th)]
    train_cheaper = all(cost["linn"][t]["train_s"] < cost[m][t]["train_s"] for m, t in others)
    step_cheaper = all(cost["linn"][t]["step_us"] < cost[m][t]["step_us"] for m, t in others)
    v = R if train_cheaper and step_cheaper else P if train_cheaper or step_cheaper else N
    text = "; ".join(f"{m} {t}: train {cost[m][t]['train_s']:.3g} s{cost[m][t]['note']}, control "
                     f"{cost[m][t]['step_us']:.3g} µs/step at {cost[m][t]['period']}" for m in ("linn", "lnn", "delan")
                     for t in (tj, th))
    row("LINN is cheaper to train and to run than LNN (Cranmer) and DeLaN (Lutter)", "Sec. 3.1 (qualitative)", text,
        v, "per arm, the same arm, period and machine: LINN's training time and median controller time per control "
        f"step below both LNN's and DeLaN's (train: {'yes' if train_cheaper else 'no'}, run: "
        f"{'yes' if step_cheaper else 'no'}); each model trained by its own protocol (the benchmark's runs)",
        "linn-bench sweep benchmark", need=[("paper", t, m) for t in (tj, th) for m in ("linn", "lnn", "delan")])
    return rows


def _adapted_weights(task: str, method: str) -> int:
    """How many weights the update law adapts for this method's model."""
    from linn_bench.experiment import config
    from linn_bench.methods.registry import get_method

    cfg = config.resolve(task, method)
    spec = get_method(method)
    n = 2 if task == "two_joint" else 3
    model = spec.build_model(task, n, cfg["model"])
    return int(sum(np.size(w) for w in model.control_model().weights.values()))


def _cost_rows(c: Ctx) -> dict[str, dict[str, dict[str, Any]]]:
    """Training time and median controller time per control step of the paper runs (each method's
    own training protocol; the benchmark sweep's runs)."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for method in ("linn", "lnn", "delan"):
        out[method] = {}
        for task in ("two_joint", "three_joint"):
            d = c.get("paper", task, method)
            train = _mean(c.rp.metric(d, "train_s", "timing", ok_only=False))
            step = _mean(c.rp.metric(d, "control_step_us_median", "timing", ok_only=False))
            spe = _mean(_tj_metric(d, task, method, "timing", "seconds_per_epoch"))
            epochs = _mean(_tj_metric(d, task, method, "training", "epochs"))
            note = f" ({spe:.3g} s/epoch × {epochs:.0f})" if np.isfinite(spe) and np.isfinite(epochs) and method != "linn" else ""
            out[method][task] = {"train_s": train, "step_us": step, "note": note,
                                 "period": c.pn(c.period(task, method))}
    return out


# ---------------------------------------------------------------------------------------------
# Tables beyond the claims


def period_table(c: Ctx) -> list[str]:
    """Every paper experiment at every control period."""
    lines = ["| task | method | period | diverged | final RMSE (rad) | BFR q̇ one step, final (%) | BFR q̇ 0.25 s windows (%) | chattering (N m/step) |",
             "| --- | --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for task, methods in (("two_joint", c.rp.TWO_JOINT_METHODS), ("three_joint", c.rp.THREE_JOINT_METHODS)):
        for method in methods:
            for period in c.plan.periods:
                d = c.get("paper", task, method, period)
                if not d:
                    continue
                default = " (default)" if period == c.period(task, method) and len(c.plan.periods) > 1 else ""
                lines.append(f"| {task} | {method} | {c.pn(period)}{default} | {c.rp.diverged_text(d)} | "
                             f"{ms(c.rp.metric(d, 'tracking_rmse_final'))} | {ms(c.rp.metric(d, 'bfr_qd_onestep_final'))} | "
                             f"{ms(c.rp.metric(d, 'bfr_qd_window'))} | {ms(c.rp.metric(d, 'chattering'))} |")
    return lines


def lstsq_table(c: Ctx) -> list[str]:
    """Exact least squares on the paper's undithered three_joint data, and the identifiable preset."""
    lines = ["| three_joint data / fit | method | period | training MSE | Ĥ relative error (test) | Ĉq̇ rel. err. | Ĝ rel. err. | diverged | final RMSE (rad) |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | ---: |"]
    for prefix, label in (("paper", "paper (undithered), Adam on (9)"), ("lstsq", "paper (undithered), exact least squares"),
                          ("identifiable", "identifiable (dithered), exact least squares")):
        for method in ("linn-offline", "linn"):
            for period in c.plan.periods:
                d = c.res.get(f"{prefix}-{c.rp._pname(period)}", "three_joint", method)
                if not d:
                    continue
                tjm = lambda k: _tj_metric(d, "three_joint", "linn", "metrics", k)  # noqa: E731
                lines.append(f"| {label} | {method} | {c.pn(period)} | {ms(tjm('train_tau_mse'))} | {ms(tjm('H_rel_err'))} | "
                             f"{ms(tjm('Cqd_rel_err'))} | {ms(tjm('G_rel_err'))} | {c.rp.diverged_text(d)} | "
                             f"{ms(c.rp.metric(d, 'tracking_rmse_final'))} |")
    return lines


#: A gain point whose final RMSE exceeds this (rad) has lost the reference (0.1 rad amplitude): the
#: update law's discrete loop is unstable there, whatever the runner's status says.
LOST = 0.1


def gain_rows(c: Ctx) -> list[dict[str, Any]]:
    """One row per gain point and period: RMSE, chattering (per step and per second), BFR, divergence."""
    out = []
    for period, grid in c.plan.gain_grid.items():
        for f, kappa, leak in grid:
            d = c.res.get(c.rp.gain_variant(f, kappa, leak, period), "two_joint", "linn")
            if not d:
                continue
            rm = c.rp.metric(d, "tracking_rmse_final")
            ch = c.rp.metric(d, "chattering")
            bw = c.rp.metric(d, "bfr_qd_window")
            rmse_mean = _mean(rm)
            out.append({"period": period, "f": f, "kappa": kappa, "leak": leak, "rmse": rm, "chat": ch,
                        "chat_rate": ch / period, "bfr": bw, "div": c.rp.diverged_text(d), "rmse_mean": rmse_mean,
                        "chat_mean": _mean(ch), "chat_rate_mean": _mean(ch) / period,
                        "lost": bool(np.isfinite(rmse_mean) and rmse_mean > LOST),
                        "paper": (f, kappa, leak, period) == (1.0, 0.1, "zero", c.period("two_joint", "linn"))})
    return out


def gain_best(rows: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The gain point with the lowest mean final RMSE among those that track on every seed."""
    ok = [r for r in rows if r["div"].startswith("0/") and not r["lost"] and np.isfinite(r["rmse_mean"])]
    return min(ok, key=lambda r: r["rmse_mean"]) if ok else None


def gain_table(c: Ctx, rows: list[dict[str, Any]]) -> list[str]:
    lines = ["| period | f | κ | leak | diverged | final RMSE (rad) | chattering (N m/step) | chattering rate (N m/s) | BFR q̇ windows (%) |",
             "| --- | ---: | ---: | --- | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        mark = " (paper)" if r["paper"] else ""
        div = r["div"] + ("; reference lost (RMSE > 0.1 rad): unstable discrete update loop" if r["lost"] else "")
        lines.append(f"| {c.pn(r['period'])} | {r['f']:g}{mark} | {r['kappa']:g} | {r['leak']} | {div} | {ms(r['rmse'])} | "
                     f"{ms(r['chat'])} | {ms(r['chat_rate'])} | {ms(r['bfr'])} |")
    return lines


# ---------------------------------------------------------------------------------------------
# Figures


def _fig_save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_bytes_atomically(path, buf.getvalue())


def _episode(result: dict):
    from linn_bench.sim.recording import read_episode

    path = Path(result.get("_run_dir", "")) / "episode.mcap"
    return read_episode(path) if path.is_file() else None


def _final_control_model(result: dict):
    from linn_bench.training import checkpoint

    final = Path(result.get("_run_dir", "")) / "final_model"
    return checkpoint.load(final).control_model() if final.is_dir() else None


def figures(c: Ctx, fig_dir: Path, gains: list[dict[str, Any]]) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from linn_bench.metrics import episode as metrics
    from linn_bench.metrics import scores

    written = []
    # Fig. 3 / Fig. 5 analogues: tracking and control inputs, seed 0
    for name, task, title in (("fig3_two_joint_E1_tracking.png", "two_joint", "E1 (two_joint, linn)"),
                              ("fig5_three_joint_tracking.png", "three_joint", "three_joint, linn (paper preset)")):
        r = c.get("paper", task, "linn").get(0)
        ep = _episode(r) if r else None
        if ep is None:
            continue
        js, ref, cmd = ep.channel("/joint_state"), ep.channel("/reference"), ep.channel("/command")
        n = js["q"].shape[1]
        fig, axes = plt.subplots(n, 2, figsize=(10, 2.2 * n + 0.8), sharex=True, squeeze=False)
        for j in range(n):
            axes[j, 0].plot(js["t"], js["q"][:, j], label=f"q{j + 1}")
            axes[j, 0].plot(ref["t"], ref["q"][:, j], "--", label=f"q{j + 1},d")
            axes[j, 0].legend(fontsize="small", loc="upper right")
            axes[j, 0].set_ylabel("rad")
            axes[j, 1].plot(cmd["t"], cmd["tau"][:, j], color="tab:green", linewidth=0.8)
            axes[j, 1].set_ylabel(f"τ{j + 1} (N m)")
        axes[-1, 0].set_xlabel("t (s)")
        axes[-1, 1].set_xlabel("t (s)")
        fig.suptitle(f"{title}, seed 0, control period {c.pn(c.period(task, 'linn'))}: {r.get('status')}")
        fig.tight_layout()
        written.append(_fig_save(fig, fig_dir / name).name)
    # Fig. 4 analogue: one-step predictions of q̇ of the fine-tuned models E1-E4
    exps = [("E1 linn", "linn"), ("E2 linn-mlp", "linn-mlp"), ("E3 linn-aug", "linn-aug"), ("E4 linn-convex", "linn-convex")]
    fig, axes = plt.subplots(2, 4, figsize=(16, 6), sharex=True, squeeze=False)
    any_panel = False
    for col, (label, method) in enumerate(exps):
        r = c.get("paper", "two_joint", method).get(0)
        ep = _episode(r) if r else None
        cm = _final_control_model(r) if r else None
        if ep is None or cm is None:
            continue
        js, cmd = ep.channel("/joint_state"), ep.channel("/command")
        q, qd, tau, t = js["q"], js["qd"], cmd["tau"], js["t"]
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
    if any_panel:
        fig.suptitle("Fig. 4 analogue: one-step predictions of the fine-tuned models along the closed-loop episode (seed 0)")
        fig.tight_layout()
        written.append(_fig_save(fig, fig_dir / "fig4_two_joint_onestep.png").name)
    else:
        plt.close(fig)
    # Fig. 6 analogue: windowed simulation of q̇2, q̇3 of the fine-tuned and the offline three_joint model
    r = c.get("paper", "three_joint", "linn").get(0)
    ep = _episode(r) if r else None
    cm = _final_control_model(r) if r else None
    if ep is not None and cm is not None:
        js, cmd = ep.channel("/joint_state"), ep.channel("/command")
        q, qd, tau, t = js["q"], js["qd"], cmd["tau"], js["t"]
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
        written.append(_fig_save(fig, fig_dir / "fig6_three_joint_windows.png").name)
    # The E1 gain frontier: tracking against torque chattering
    if gains:
        written.append(_frontier_figure(c, gains, fig_dir))
    # The V sweep of E4
    vs = v_rows(c)
    if any(np.isfinite(r["bfr_mean"]) for r in vs):
        written.append(_v_figure(c, vs, fig_dir))
    return written


def _frontier_figure(c: Ctx, gains: list[dict[str, Any]], fig_dir: Path) -> str:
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
        oracle = _mean(c.m("paper", "two_joint", "oracle", "tracking_rmse_final", period))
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


def v_rows(c: Ctx) -> list[dict[str, Any]]:
    """E4 at V = 1, 2, 4, 8 (V = 4: the paper run), at E4's default period."""
    pV = c.period("two_joint", "linn-convex")
    out = []
    for V in c.rp.V_VALUES:
        d = (c.get("paper", "two_joint", "linn-convex", pV) if V == 4
             else c.res.get(f"V{V}-{c.rp._pname(pV)}", "two_joint", "linn-convex"))
        b, r = c.rp.metric(d, "bfr_qd_window"), c.rp.metric(d, "tracking_rmse_final")
        b1 = c.rp.metric(d, "bfr_qd_onestep_final")
        out.append({"V": V, "bfr": b, "rmse": r, "bfr1": b1, "bfr_mean": _mean(b), "rmse_mean": _mean(r),
                    "bfr1_mean": _mean(b1), "div": c.rp.diverged_text(d) if d else "not run", "n": len(d)})
    return out


def _v_figure(c: Ctx, rows: list[dict[str, Any]], fig_dir: Path) -> str:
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


def _frontier(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    pts = sorted(points)
    front, best = [], float("inf")
    for x, y in pts:
        if y < best:
            front.append((x, y))
            best = y
    return front


# ---------------------------------------------------------------------------------------------


def make_figures(plan, res, refits, heldout, fig_dir: Path) -> list[str]:
    """Draw the figures into ``fig_dir``; their file names."""
    c = Ctx(plan, res, refits, heldout)
    return figures(c, fig_dir, gain_rows(c))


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
        if g.get("skipped_budget"):
            extra.append("nothing started (report only, or past the budget)")
        what = g.get("description", "") + (f" ({'; '.join(extra)})" if extra else "")
        load = lambda x: "/".join(f"{v:.1f}" for v in x) if x else "—"  # noqa: E731
        cells = [g["group"], what, g.get("runs", "—"), g.get("reused_before", "—"), g.get("reused_within", "—"),
                 g.get("run_now", "—"), g.get("failed", "—"), g.get("models_trained", "—"),
                 f"{g.get('wall_s', float('nan')) / 60:.2f}", f"{load(g.get('load_before'))} → {load(g.get('load_after'))}"]
        lines.append("| " + " | ".join(str(x) for x in cells) + " |")
    return lines


def render_report(plan, res, refits, heldout, groups: list[dict[str, Any]], elapsed: float, figs: list[str]) -> str:
    """The Markdown report (figures already drawn, see :func:`make_figures`)."""
    c = Ctx(plan, res, refits, heldout)
    rows = claims(c)
    gains = gain_rows(c)
    when = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    from linn_bench.reports.render import machine_description

    n_runs = res.n_runs()
    rel = lambda name: f"{FIG}/{name}"  # noqa: E731
    reused = sum(g.get("reused_before", 0) for g in groups)
    lines = [
        "# Reproduction of “Physics-guided and Neural Network Learning-based Sliding Mode Control”",
        "",
        f"- Made by: `linn-bench reproduce{' --quick' if plan.quick else ''}` ({n_runs} runs, seeds "
        f"{', '.join(map(str, plan.seeds))}, {plan.duration:g} s episodes, {elapsed / 60:.1f} min wall on "
        f"{groups[0].get('workers', 2) if groups else 2} workers; {reused} runs read back from earlier commands, "
        "e.g. the benchmark sweep, see “How this report was made”)",
        f"- Date: {when}; machine: {machine_description()}",
        f"- Runs finished: {n_runs} of {res.planned} planned"
        + ("" if n_runs >= res.planned else " — the time budget ran out; a claim without its runs says so "
           "(rerun the same command to finish: finished runs are read back from their run directories)"),
        f"- Control periods: {', '.join(c.pn(p) for p in plan.periods)}; each claim is judged at its experiment's "
        "default period (`linn_bench/hyperparams/control.toml`), the other period is in the tables below.",
        "- Ours: mean ± sample std over seeds (joints separated by “/”); a diverged run is left out of the means and "
        "counted. BFR = 100 % · max(1 − ‖x − x̂‖ / ‖x − x̄‖, 0). Headline BFRs are of the *final* (fine-tuned) "
        "model along the recorded closed-loop episode: one step ahead from every recorded state, and 0.25 s "
        "open-loop windows restarted from the plant's state; the true model scores ≥ 99 % on both (row 0).",
    ]
    if plan.quick:
        lines += ["- **Quick mode**: one seed, 3 s episodes, 3-epoch training of E2/E4, 30 epochs for the three_joint LINN, no LNN/DeLaN. "
                  "The numbers and verdicts below test the machinery, not the paper."]
    lines += ["", "## Claims", "",
              "| # | claim | paper | ours | verdict | why | command |", "| --- | --- | --- | --- | --- | --- | --- |"]
    oracle_rows = []
    for task in ("two_joint", "three_joint"):
        for period in plan.periods:
            d = c.get("paper", task, "oracle", period)
            for key in ("bfr_q_onestep_final", "bfr_qd_onestep_final", "bfr_q_window", "bfr_qd_window"):
                x = c.rp.metric(d, key)
                if x.size:
                    oracle_rows.append(np.nanmin(x))
    low = min(oracle_rows) if oracle_rows else float("nan")
    lines.append(f"| 0 | (metric check) the true model scores ≥ 99 % on every headline BFR, both arms, every period | — | "
                 f"lowest oracle headline BFR {low:.3f} % over {len(oracle_rows)} (arm, period, BFR) cells | "
                 f"**{T if not oracle_rows else R if low >= 99 else N}** | a BFR the true model fails measures "
                 f"the arm, not the model | `linn-bench run two_joint --method oracle` |")
    for i, r in enumerate(rows, start=1):
        cells = [str(i), r["claim"], r["paper"], r["ours"], f"**{r['verdict']}**", r["why"], f"`{r['command']}`"]
        lines.append("| " + " | ".join(x.replace("|", "\\|").replace("\n", " ") for x in cells) + " |")
    lines += ["", "## Every experiment at both control periods", "",
              "The paper's controller is continuous-time; here the controller and the update law are a zero-order "
              "hold with an explicit Euler step at `control.period` over a 1 ms MuJoCo plant.", ""]
    lines += period_table(c)
    lines += ["", "## three_joint: the paper regime, exact least squares, and the identifiable preset", ""]
    lines += lstsq_table(c)
    lines += ["", "## E4 against V", ""]
    lines += ["| V | runs | diverged | BFR q̇ windows (%) | BFR q̇ one step (%) | final RMSE (rad) |",
              "| ---: | ---: | --- | ---: | ---: | ---: |"]
    lines += [f"| {r['V']}{' (paper)' if r['V'] == 4 else ''} | {r['n']} | {r['div']} | {ms(r['bfr'])} | {ms(r['bfr1'])} | "
              f"{ms(r['rmse'])} |" for r in v_rows(c)]
    lines += ["", "## E1 gain study (beyond the paper)", ""]
    lines += gain_text(c, gains)
    lines += gain_table(c, gains)
    lines += ["", "## Figures", ""]
    lines += [f"- [{name}]({rel(name)}): {FIGURE_CAPTIONS.get(name, '')}" for name in figs]
    lines += ["", "## How this report was made", "",
              "Every run is an ordinary run directory (`runs/<task>/<method>/<config hash>/seed<k>/`) and every model "
              "an entry of the model cache, so a run whose configuration the benchmark sweep (`linn-bench sweep "
              "benchmark`) or an earlier reproduction already ran is read back, not run again (“reused from before "
              "this command”), and a run that two groups need is run once (“shared with an earlier group”). The "
              "groups run one after the other through the sweep executor (`linn_bench/sweep.py`, a local pool); the "
              "wall time of each is measured on this machine, with the load average beside it (the machine is shared).",
              ""]
    lines += groups_table(groups)
    lines += ["", "## Notes", "",
              "- Refit (claim 12): `linn-bench train three_joint --method linn --episodes <run dir>` fits eq. (9) on "
              "the preset's training data plus the adaptive run's recorded `/joint_state` and `/command`; the runs "
              "then start from it with `--set control.init_from=<folder>` (the checkpoint's SHA-256 is part of the "
              "run's config). `warm` = the adaptive run's own final weights (`<run dir>/final_model/`).",
              "- Held-out scores (claims 11, 12) are on the sixth closed-loop trajectory (T = 12 s), not a training period.",
              "- Raw numbers of every run and the per-group timings: `reproduction/summary.json`."]
    return "\n".join(lines) + "\n"


FIGURE_CAPTIONS = {
    "fig3_two_joint_E1_tracking.png": "Fig. 3 analogue, E1 tracking and control inputs (seed 0)",
    "fig4_two_joint_onestep.png": "Fig. 4 analogue, one-step q̇ predictions of the fine-tuned E1–E4 models (seed 0)",
    "fig5_three_joint_tracking.png": "Fig. 5 analogue, three_joint tracking and control inputs (seed 0)",
    "fig6_three_joint_windows.png": "Fig. 6 analogue, windowed simulation of q̇2, q̇3 by the fine-tuned three_joint LINN (seed 0)",
    "fig_e1_gain_frontier.png": "E1 gain study: final tracking RMSE against torque chattering, the frontier and the oracle",
    "fig_e4_v_sweep.png": "E4 against V: windowed and one-step BFR of the final model, and tracking RMSE",
}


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
                     f"so the best adaptive E1 tracks {pb['rmse_mean'] / _mean(oracle):.3g}× the oracle's error."
                     if np.isfinite(_mean(oracle)) else f"- {c.pn(period)}: best f = {pb['f']:g}, κ = {pb['kappa']:g}: "
                     f"{ms(pb['rmse'])} rad")
    if best is not None:
        lines.append(f"- Overall best: f = {best['f']:g}, κ = {best['kappa']:g}, leak {best['leak']} at "
                     f"{c.pn(best['period'])}, final RMSE {ms(best['rmse'])} rad.")
    lines.append("")
    return lines
