"""The leaderboard's tables for people: the headline (methods × arms) and one section per arm.

Renders the scores of :mod:`linn_bench.reports.scores` as Markdown: four headline tables (tracking
score, identification score, offline test τ nMSE in dB, cost), then one section per arm with the
aggregate scores of each method, the sentence saying which method leads there and whether its interval
separates it from the next one, and the notes on the methods that track some joint worse than pd.
Every sentence that states a finding is written here, from the numbers of the table it sits under.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from baselines import explanations
from linn_bench.core.text import DASH
from linn_bench.core.text import fmt_number as _fmt
from linn_bench.reports.board import Row
from linn_bench.reports.scores import (
    FLOOR,
    LEVEL,
    LOWER,
    N_RESAMPLES,
    RNG_SEED,
    UPPER,
    Estimate,
    MethodScores,
    arm_order,
    mean_over_arms,
    method_order,
)

#: The widest a headline table row should be (characters).
WIDTH = 120


def _int(x: float) -> str:
    text = f"{x:.0f}"
    return "0" if text == "-0" else text


def _db(x: float) -> float:
    return 10.0 * math.log10(x) if x > 0 else math.nan


def _spread(e: Estimate, fmt, tag: bool = True) -> str:
    """``mean [lo, hi]``, ``mean (1 seed)`` (without the tag when not ``tag``) or the one value of a
    seed-independent method."""
    if not math.isfinite(e.mean):
        return DASH
    if e.fixed:
        return fmt(e.mean)
    if e.n == 1:
        return f"{fmt(e.mean)} (1 seed)" if tag else fmt(e.mean)
    return f"{fmt(e.mean)} [{fmt(e.lo)}, {fmt(e.hi)}]"


def tracking_cell(e: Estimate) -> str:
    """A tracking-score cell: the score and its interval, with the diverged seeds counted."""
    if e.n == 0:
        return DASH
    if e.diverged == e.n:
        return f"{_int(FLOOR)} ({e.diverged}/{e.n} div.)"
    text = _spread(e, _int)
    return f"{text} ({e.diverged}/{e.n} div.)" if e.diverged else text


def bfr_cell(e: Estimate) -> str:
    """An identification-score cell (%, one decimal)."""
    return _spread(e, lambda x: f"{x:.1f}")


def nmse_db_cell(e: Estimate) -> str:
    """An nMSE cell in dB (10 · log10; the interval's ends transformed the same way)."""
    if not math.isfinite(e.mean) or e.mean <= 0:
        return DASH
    db = Estimate(_db(e.mean), _db(e.lo), _db(e.hi), e.n, e.diverged, e.fixed)
    return _spread(db, lambda x: _int(x) if math.isfinite(x) else "-inf")


def _short(x: float) -> str:
    if not math.isfinite(x):
        return DASH
    return f"{x:.0f}" if x >= 10 else f"{x:.1f}" if x >= 1 else f"{x:.2g}"


def cost_cell(s: MethodScores) -> str:
    """``train s · control µs`` of one row."""
    if not (math.isfinite(s.train_s) or math.isfinite(s.control_us)):
        return DASH
    train = f"{_short(s.train_s)} s" if math.isfinite(s.train_s) else DASH
    return f"{train} · {_short(s.control_us)} µs"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "| --- | " + " | ".join(["---:"] * (len(header) - 1)) + " |"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _grid(scores: Sequence[MethodScores], order: list[str], arms: list[str], cell, mean: str | None) -> list[str]:
    """A methods × arms table of ``cell(score)``, with a column of the mean over arms of ``mean``."""
    at = {(s.label, s.task): s for s in scores}
    header = ["method"] + (["mean"] if mean else []) + arms
    rows = []
    for label in order:
        row = [label]
        if mean:
            value, k = mean_over_arms(scores, label, mean)
            row.append(DASH if not k else _int(value) + (f" ({k} arm{'s' if k > 1 else ''})" if k < len(arms) else ""))
        row += [cell(at[(label, arm)]) if (label, arm) in at else DASH for arm in arms]
        rows.append(row)
    return _table(header, rows)


def score_definitions() -> list[str]:
    """The header lines that define the scores and their intervals."""
    level = f"{LEVEL:.0%}"
    return [
        f"- **Tracking score**: 0 = {LOWER} (no model), 100 = {UPPER} (the true model), on a log scale of the "
        "final tracking RMSE (`tracking_rmse_final`, last half of the episode) aggregated over joints by "
        "the geometric mean r: score = 100 · (log r_pd − log r) / (log r_pd − log r_oracle), per seed, then "
        f"the mean over seeds. A diverged seed scores {_int(FLOOR)} and is counted (`(1/3 div.)`: 1 of 3 "
        f"seeds diverged); a finite score below {_int(FLOOR)} is clipped to it. Comparable across arms and "
        "joint counts; above 100 would be better than the true model with the same controller.",
        "- **Identification score**: the joint mean of the final model's one-step BFR q̇ "
        "(`bfr_qd_onestep_final`, %; 100 = exact), over the seeds that did not diverge.",
        "- **τ nMSE, offline test**: the joint mean of the trained model's inverse-dynamics MSE on its held-out "
        "test data divided by the test torques' variance (`identification.test_tau_nmse`), over the seeds "
        "that did not diverge, shown in dB (10 · log10: 0 dB = a constant predictor, -30 dB = 0.001); "
        "the per-arm tables give the value itself.",
        f"- Intervals: `mean [lo, hi]` is the mean over seeds and its {level} percentile bootstrap interval "
        f"({N_RESAMPLES} resamples of the seeds with replacement, RNG seed {RNG_SEED}: the file is reproducible). "
        "`(1 seed)`: one seed, no spread to show; a value alone: a seed-independent method (one value). "
        "With 3 seeds an interval is coarse (at most 10 distinct resample means).",
    ]


def _finding(scores: Sequence[MethodScores], what: str) -> str:
    """Which method leads on ``what`` (besides the bounds) and whether its interval clears the next one's."""
    ranked = sorted((s for s in scores if s.method not in (LOWER, UPPER) and math.isfinite(getattr(s, what).mean)),
                    key=lambda s: -getattr(s, what).mean)
    if len(ranked) < 2:
        return ""
    first, second = ranked[0], ranked[1]
    a, b = getattr(first, what), getattr(second, what)
    if not all(e.has_interval or e.fixed for e in (a, b)):  # a seed-independent value is exact
        return (f"Highest tracking score besides the bounds: {first.label} ({_int(a.mean)}), then {second.label} "
                f"({_int(b.mean)}); at least one of them has a single seed, so the gap is not tested.")
    verb = "is clear of" if a.lo > b.hi else "overlaps"
    return (f"Highest tracking score besides the bounds: {first.label} ({_interval(a)}); "
            f"{'its interval' if a.has_interval else 'its value'} {verb} "
            f"{'the interval' if b.has_interval else 'the value'} of the next one, {second.label} ({_interval(b)}).")


def _interval(e: Estimate) -> str:
    return _int(e.mean) + (", seed-independent" if e.fixed else f" [{_int(e.lo)}, {_int(e.hi)}]")


def render_headline(scores: Sequence[MethodScores], machine: str) -> list[str]:
    """The headline tables: methods × arms, sorted by the mean tracking score over arms."""
    if not scores:
        return []
    arms, order = arm_order(s.task for s in scores), method_order(scores)
    lines = ["## Headline", "", f"### Tracking score (0 = {LOWER}, 100 = {UPPER}; higher is better)", "",
             "Methods sorted by their mean tracking score over the arms they ran on. "
             "![tracking score per arm](leaderboard.png)", ""]
    lines += _grid(scores, order, arms, lambda s: tracking_cell(s.tracking), "tracking")
    lines += ["", "### Identification score (one-step BFR q̇ of the final model, %, joint mean; higher is better)", ""]
    lines += _grid(scores, order, arms, lambda s: bfr_cell(s.bfr), None)
    lines += ["", "### τ nMSE, offline test (dB, joint mean; lower is better)", ""]
    lines += _grid(scores, order, arms, lambda s: nmse_db_cell(s.nmse), None)
    lines += ["", "### Cost (training time · controller time per control step, median)", "",
              f"Machine: {machine}.", ""]
    lines += _grid(scores, order, arms, cost_cell, None)
    return lines + [""]


def _joints(rows: Sequence[Row], task: str) -> int:
    return max((len(r.stats.get("tracking_rmse_final", [])) for r in rows if r.task == task), default=0)


def render_arms(scores: Sequence[MethodScores], rows: Sequence[Row]) -> list[str]:
    """One section per arm: each method's aggregate scores, best tracking score first, and the notes."""
    lines: list[str] = []
    for arm in arm_order(s.task for s in scores):
        here = sorted((s for s in scores if s.task == arm),
                      key=lambda s: (not math.isfinite(s.tracking.mean), -s.tracking.mean if
                                     math.isfinite(s.tracking.mean) else 0.0, s.label))
        n = _joints(rows, arm)
        lines += [f"## {arm} ({n} joint{'s' if n != 1 else ''})", ""]
        header = ["method", "seeds", "tracking score", "RMSE, geometric mean over joints (rad)",
                  "BFR q̇, one step (%)", "τ nMSE, offline test", "train (s)", "control (µs/step)"]
        table = []
        for s in here:
            seeds = f"{s.n_seeds}, seed-independent" if s.seed_independent else str(s.n_seeds)
            if s.diverged:
                seeds += f" ({s.diverged} diverged)"
            table.append([s.label, seeds, tracking_cell(s.tracking), _spread(s.rmse, _fmt, False),
                          _spread(s.bfr, lambda x: f"{x:.1f}", False), _spread(s.nmse, _fmt, False),
                          _fmt(s.train_s), _fmt(s.control_us)])
        lines += _table(header, table)
        finding = _finding(here, "tracking")
        lines += ["", finding] if finding else []
        lines += worse_than_pd_notes([r for r in rows if r.task == arm])
        lines.append("")
    return lines


def worse_than_pd_notes(rows: Sequence[Row]) -> list[str]:
    """Footnotes for every learned method that tracks some joint worse than ``pd`` on its task, with
    the explanation :data:`baselines.explanations.WORSE_THAN_PD` holds (or a note that there is none)."""
    pd = {r.task: r.stats["tracking_rmse_final"] for r in rows if r.method == LOWER}
    notes = []
    for r in rows:
        if r.method in (LOWER, UPPER) or r.task not in pd:
            continue
        worse = [j + 1 for j, ((m, _, n), (p, _, k)) in enumerate(zip(r.stats["tracking_rmse_final"], pd[r.task]))
                 if n and k and m > p]
        if worse:
            why = explanations.WORSE_THAN_PD.get((r.task, r.method), "not explained yet.")
            joints = ", ".join(map(str, worse))
            notes.append(f"- **{r.method} on {r.task} tracks joint {joints} worse than pd** (final RMSE): {why}")
    return ["", "Baselines worse than no model:", ""] + notes if notes else []
