"""The claims on both arms and on three_joint (rows 4, 10–13): fine-tuning against the offline model,
three_joint control, identification and refit, and the cost of LINN against LNN and DeLaN."""

from __future__ import annotations

from typing import Any

import numpy as np

from linn_bench.reproduction import facts
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.results import diverged_text, finite_mean, metric, ms, msr, per_joint_mean, train_json_metric
from linn_bench.reproduction.rows import TH, TJ, jm, pct, row
from linn_bench.reproduction.verdicts import FIG6, MACHINE, READING_KEYS, Check, SourceOf, bfr_verdict, single, th

PAPER_BFR = np.array([91.40, 89.40])  # Fig. 6: BFR_q̇ of joints 2 and 3 after fine-tuning
TRACKS_BETTER = ("“tracks better”: a lower mean final RMSE with every seed tracking, or every seed tracking where the "
                 "other diverges")
SEC42: SourceOf = (False, "Sec. 4.2: the adaptive SMC “improved the identification results” (those of Fig. 6: “Simulated "
                          "q̂”, a BFR of the solution to (2))")
SEC42_REFIT: SourceOf = (False, "Sec. 4.2: fine-tuning offline on the closed-loop data “can improve the control and "
                                "identification results” (identification: Fig. 6, “Simulated q̂”)")


def _tracks_better(c: Ctx, prefix_a: str, prefix_o: str, task: str, ma: str, mo: str) -> tuple[bool, np.ndarray, np.ndarray]:
    """Whether runs ``a`` track better than runs ``o``: they track where ``o`` diverges, or both track and ``a``'s
    final RMSE is lower; and both RMSE arrays."""
    a, o = c.m(prefix_a, task, ma, "tracking_rmse_final"), c.m(prefix_o, task, mo, "tracking_rmse_final")
    ok_a, ok_o = c.all_ok(prefix_a, task, ma), c.all_ok(prefix_o, task, mo)
    return (ok_a and not ok_o) or (ok_a and ok_o and finite_mean(a) < finite_mean(o)), a, o


def fine_tuning(c: Ctx) -> dict[str, Any]:
    """Claim 4: online fine-tuning beats the same offline model in the same SMC, on both arms."""
    common, parts = [], []
    for task in (TJ, TH):
        better, a, o = _tracks_better(c, "paper", "paper", task, "linn", "linn-offline")
        divs = f"{c.div('paper', task, 'linn')} vs {c.div('paper', task, 'linn-offline')}"
        common.append(Check(f"{task}: the fine-tuned model tracks better", better, f"RMSE {ms(a)} vs {ms(o)} rad; {divs}"))
        parts.append(f"{task} at {c.pn(c.period(task, 'linn'))}: RMSE {ms(a)} vs {ms(o)} rad ({divs})")
    vname = c.v("paper", TH, "linn")

    def bfrs(task: str, key: str) -> tuple[np.ndarray, np.ndarray, str]:
        if task == TJ:  # both track: each run's own episode
            return (c.m("paper", TJ, "linn", key, ok_only=False), c.m("paper", TJ, "linn-offline", key, ok_only=False),
                    "along each run's episode")
        # the offline runs diverge within a second: both models on the held-out trajectory
        return (c.ho(vname, "linn", f"{key}_heldout"), c.ho(vname, "linn-offline", f"{key}_heldout"),
                "on the held-out T = 12 s trajectory")

    def checks(key: str) -> list[Check]:
        out = []
        for task in (TJ, TH):
            a, o, where = bfrs(task, key)
            out.append(Check(f"{task}: the fine-tuned model's BFR q̇ {where} more than {th('bfr_better'):g} point above "
                             "the offline model's (mean over seeds and joints)", jm(a) > jm(o) + th("bfr_better"),
                             f"{pct(jm(a))} vs {pct(jm(o))}"))
        return out

    for name, key in READING_KEYS.items():
        parts.append(f"{name}: " + "; ".join(f"{t} {w} {ms(a)} vs {ms(o)} %" for t in (TJ, TH)
                                             for a, o, w in [bfrs(t, key)]))
    return row(c, 4, "online fine-tuning beats the offline model",
               "Online fine-tuning (linn) beats the same offline model in the same SMC (linn-offline)",
               "Sec. 4 (qualitative)", "; ".join(parts), bfr_verdict(checks, SEC42, common=common, note=TRACKS_BETTER),
               c.cmd("paper", TJ, "linn") + " ; … --method linn-offline",
               need=[("paper", t, m) for t in (TJ, TH) for m in ("linn", "linn-offline")])


def three_joint_control(c: Ctx) -> dict[str, Any]:
    """Claim 10: three_joint is controlled acceptably despite the poor offline model."""
    p3 = c.period(TH, "linn")
    mse3 = train_json_metric(c.get("paper", TH, "linn"), TH, "linn", "metrics", "train_tau_mse")
    r3 = c.m("paper", TH, "linn", "tracking_rmse_final")
    worst = float(np.nanmax(per_joint_mean(r3))) if np.isfinite(r3).any() else float("nan")
    verdict = single(Check(f"no seed diverges in {c.plan.duration:g} s", c.all_ok("paper", TH, "linn"),
                           c.div("paper", TH, "linn")),
                     Check(f"every joint's final-half RMSE < {th('track_acceptable'):g} rad", worst < th("track_acceptable"),
                           f"worst joint {worst:.3g} rad"))
    others = [f"{c.pn(q)}: linn {c.div('paper', TH, 'linn', q)}, linn-offline {c.div('paper', TH, 'linn-offline', q)}"
              for q in c.plan.periods]
    return row(c, 10, "three_joint controlled acceptably",
               "three_joint: acceptable control despite the poor offline model (insufficient closed-loop data)",
               "MSE 66.83; Fig. 5", f"paper preset (5 undithered closed-loop periods, Adam on (9)): training MSE "
               f"{ms(mse3)}; linn at {c.pn(p3)} {facts.tracking(c, TH)}; " + "; ".join(others), verdict,
               c.cmd("paper", TH, "linn"), need=[("paper", TH, "linn")], figures=[(facts.FIG5, facts.tracking(c, TH))])


def _j23(x: np.ndarray) -> np.ndarray:
    """Joints 2 and 3 of a (seeds, joints) array (all of it if it has fewer than three joints)."""
    x = np.atleast_2d(x)
    return x[:, facts.J23] if x.shape[1] >= 3 else x


def three_joint_identification(c: Ctx) -> dict[str, Any]:
    """Claim 11: three_joint identification improves with fine-tuning; BFR q̇ of joints 2, 3 against the paper's."""
    vname = c.v("paper", TH, "linn")

    def held(method: str, key: str) -> np.ndarray:
        return _j23(c.ho(vname, method, f"{key}_heldout"))

    def checks(key: str) -> list[Check]:
        fa, fo = jm(held("linn", key)), jm(held("linn-offline", key))
        ep = per_joint_mean(_j23(c.m("paper", TH, "linn", key, ok_only=False)))
        near = ep.size == 2 and bool(np.all(ep >= PAPER_BFR - th("bfr_close")))
        return [Check(f"fine-tuning improves: the final model more than {th('bfr_better'):g} point above the offline "
                      "one on the held-out T = 12 s trajectory (joints 2, 3)", fa > fo + th("bfr_better"),
                      f"{pct(fa)} vs {pct(fo)}"),
                Check(f"joints 2, 3 along the tracking episode no more than {th('bfr_close'):g} points below the paper's",
                      near, f"{' / '.join(f'{v:.3g}' for v in ep)} vs 91.40 / 89.40 %")]

    _, horizon = facts.horizon(c, TH, "linn", cols=facts.J23)
    ours = (f"joints 2/3 along the tracking episode, final model: {facts.fig6(c)}, {facts.fig6_one_step(c)} (the "
            f"offline model's own runs diverge, {c.div('paper', TH, 'linn-offline')}); on the held-out T = 12 s "
            f"trajectory, final vs offline model: simulated {ms(held('linn', 'bfr_qd_window'))} vs "
            f"{ms(held('linn-offline', 'bfr_qd_window'))} %, one step {ms(held('linn', 'bfr_qd_onestep_final'))} vs "
            f"{ms(held('linn-offline', 'bfr_qd_onestep_final'))} %; horizon scan (joints 2, 3): {horizon}")
    return row(c, 11, "three_joint BFR_q̇ 91.40 / 89.40 % after fine-tuning",
               "three_joint: online fine-tuning improves identification; BFR_q̇ of joints 2, 3 after fine-tuning",
               "BFR_q̇ = [91.40, 89.40] % (Fig. 6)", ours, bfr_verdict(checks, FIG6), c.cmd("paper", TH, "linn"),
               need=[("paper", TH, "linn"), ("paper", TH, "linn-offline")],
               figures=[(facts.FIG6, facts.fig6(c)), (facts.FIG_H, horizon)])


def three_joint_refit(c: Ctx) -> dict[str, Any]:
    """Claim 12: refitting offline on the closed-loop data improves control and identification."""
    claim, short = "Refitting the LINN offline on the closed-loop data improves control and identification", \
        "refitting offline improves control and identification"
    vname, rv, wv = c.v("paper", TH, "linn"), c.v("refit", TH, "linn"), c.v("warm", TH, "linn")
    ref_off, ref_ad = c.res.get(rv, TH, "linn-offline"), c.res.get(rv, TH, "linn")
    if not ref_off:
        return row(c, 12, short, claim, "Sec. 4.2 (qualitative)", "—", single(), "—", need=[("refit", TH, "linn-offline")])
    better, t_ref, t_off = _tracks_better(c, "refit", "paper", TH, "linn-offline", "linn-offline")
    control = Check("control: the refit offline model tracks better than the original", better,
                    f"RMSE {ms(t_ref)} vs {ms(t_off)} rad; {diverged_text(ref_off)} vs {c.div('paper', TH, 'linn-offline')}")

    def checks(key: str) -> list[Check]:
        a, o = jm(c.ho(rv, "linn-offline", f"{key}_heldout")), jm(c.ho(vname, "linn-offline", f"{key}_heldout"))
        return [Check(f"identification: the refit model's held-out BFR q̇ more than {th('bfr_better'):g} point above the "
                      "original's (mean over seeds and joints)", a > o + th("bfr_better"), f"{pct(a)} vs {pct(o)}")]

    warm = c.res.get(wv, TH, "linn-offline")
    mse_rec = [r["train_json"]["metrics"].get("recorded_tau_mse") for r in c.refits if r.get("ok")]
    ho = {(v, m, k): ms(c.ho(v, m, f"{k}_heldout")) for v in (rv, vname, wv) for m in ("linn", "linn-offline")
          for k in READING_KEYS.values()}
    ours = (f"offline model refitted on preset data + the adaptive run's episode: in the SMC without adaptation "
            f"RMSE {msr(ref_off, 'tracking_rmse_final')} rad ({diverged_text(ref_off)}) vs the original {ms(t_off)} "
            f"({c.div('paper', TH, 'linn-offline')}); held-out BFR q̇ simulated {ho[(rv, 'linn-offline', 'bfr_qd_window')]} "
            f"vs {ho[(vname, 'linn-offline', 'bfr_qd_window')]} %, one step "
            f"{ho[(rv, 'linn-offline', 'bfr_qd_onestep_final')]} "
            f"vs {ho[(vname, 'linn-offline', 'bfr_qd_onestep_final')]} %; with adaptation RMSE "
            f"{msr(ref_ad, 'tracking_rmse_final')} ({diverged_text(ref_ad)}) vs "
            f"{c.f('paper', TH, 'linn', 'tracking_rmse_final')}, "
            f"held-out simulated BFR {ho[(rv, 'linn', 'bfr_qd_window')]} %; warm start from the final weights, no "
            f"adaptation: {diverged_text(warm)}, held-out simulated BFR {ho[(wv, 'linn-offline', 'bfr_qd_window')]} %; "
            f"refit τ MSE on the recorded episode {ms(np.array(mse_rec, dtype=float).reshape(-1, 1))}")
    return row(c, 12, short, claim, "Sec. 4.2, last sentence (qualitative)", ours,
               bfr_verdict(checks, SEC42_REFIT, common=[control], note=TRACKS_BETTER),
               "linn-bench train three_joint --method linn --episodes <linn run dir> ; linn-bench run three_joint "
               "--method linn-offline --set control.init_from=<refit folder>")


# --- cost ---------------------------------------------------------------------------------------


def _train_seconds(d: dict[int, dict], task: str, method: str) -> tuple[float, str]:
    """The mean training time of runs' models: CPU seconds from their train.json where the model cache has
    them (a load-independent measure), else the wall seconds their result.json recorded; and which."""
    cpu = train_json_metric(d, task, method, "timing", "train_cpu_s")
    if np.isfinite(cpu).all() and cpu.size:
        return finite_mean(cpu), "CPU s"
    return finite_mean(metric(d, "train_s", "timing", ok_only=False)), "s wall"


def _cost_rows(c: Ctx) -> dict[str, dict[str, dict[str, Any]]]:
    """Training time and median controller time per control step of the paper runs (each method's
    own training protocol; the benchmark sweep's runs)."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for method in ("linn", "lnn", "delan"):
        out[method] = {}
        for task in (TJ, TH):
            d = c.get("paper", task, method)
            train, unit = _train_seconds(d, task, method)
            step = finite_mean(metric(d, "control_step_us_median", "timing", ok_only=False))
            spe = finite_mean(train_json_metric(d, task, method, "timing", "seconds_per_epoch"))
            epochs = finite_mean(train_json_metric(d, task, method, "training", "epochs"))
            note = (f" ({spe:.3g} s/epoch × {epochs:.0f})" if np.isfinite(spe) and np.isfinite(epochs) and method != "linn"
                    else "")
            out[method][task] = {"train_s": train, "unit": unit, "step_us": step, "note": note,
                                 "period": c.pn(c.period(task, method)),
                                 "read_back": sum(bool(r.get("_reused")) for r in d.values()), "runs": len(d)}
    return out


def cost(c: Ctx) -> dict[str, Any]:
    """Claim 13: LINN is cheaper to train and to run than LNN and DeLaN (by more than the ``cost_ratio``)."""
    rows_ = _cost_rows(c)
    others = [(m, t) for m in ("lnn", "delan") for t in (TJ, TH)]
    k = th("cost_ratio")
    train_ratio = min(rows_[m][t]["train_s"] / rows_["linn"][t]["train_s"] for m, t in others)
    step_ratio = min(rows_[m][t]["step_us"] / rows_["linn"][t]["step_us"] for m, t in others)
    text = "; ".join(f"{m} {t}: train {rows_[m][t]['train_s']:.3g} {rows_[m][t]['unit']}{MACHINE}{rows_[m][t]['note']}, "
                     f"control {rows_[m][t]['step_us']:.3g} µs/step{MACHINE} at {rows_[m][t]['period']}"
                     for m in ("linn", "lnn", "delan") for t in (TJ, TH))
    read_back = sum(r["read_back"] for m in rows_.values() for r in m.values())
    runs = sum(r["runs"] for m in rows_.values() for r in m.values())
    verdict = single(Check(f"LINN trains at least {k:g}× faster than LNN and DeLaN on both arms", train_ratio >= k,
                           f"smallest ratio {train_ratio:.2g}×"),
                     Check(f"LINN's median controller time per control step at least {k:g}× below LNN's and DeLaN's on "
                           "both arms", step_ratio >= k, f"smallest ratio {step_ratio:.2g}×"),
                     note=f"each model trained by its own protocol (the benchmark's runs); of the {runs} runs timed, "
                     f"{read_back} were read back from earlier commands (perhaps another machine or load), "
                     f"{runs - read_back} timed by this one")
    return row(c, 13, "LINN cheaper than LNN and DeLaN",
               "LINN is cheaper to train and to run than LNN (Cranmer) and DeLaN (Lutter)", "Sec. 3.1 (qualitative)",
               text, verdict, "linn-bench sweep benchmark",
               need=[("paper", t, m) for t in (TJ, TH) for m in ("linn", "lnn", "delan")])
