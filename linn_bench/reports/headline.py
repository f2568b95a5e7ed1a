"""The leaderboard's tables for people: the headline (methods × arms) and one section per arm.

Renders the scores of :mod:`linn_bench.reports.scores` as Markdown: four headline tables (tracking
score, identification score, offline test τ nMSE in dB, cost) of the default configurations, then one
section per arm with the aggregate scores of every row, its paired comparison with the arm's best
(:mod:`linn_bench.reports.paired`), the sentence saying which method leads there and whether the
paired seeds separate it from the next one, and the notes on the rows that track some joint worse
than pd (:mod:`linn_bench.reports.causes`). Every sentence that states a ranking is written here,
from the paired comparison of the rows it names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from linn_bench.core.text import DASH
from linn_bench.core.text import fmt_number as _fmt
from linn_bench.reports import causes, paired
from linn_bench.reports.board import Row
from linn_bench.reports.provenance import in_words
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


def machine_tags(scores: Sequence[MethodScores]) -> dict[str, str]:
    """``M1``, ``M2``, … for each machine the rows' timings were measured on, the reference's first;
    empty when there is only one machine (it is then named once)."""
    seen: list[str] = []
    for s in sorted(scores, key=lambda s: s.origin != "reference"):
        seen += [m for m in s.machines if m not in seen]
    return {m: f"M{i}" for i, m in enumerate(seen, start=1)} if len(seen) > 1 else {}


def _tag(s: MethodScores, tags: dict[str, str]) -> str:
    return f" ({', '.join(tags[m] for m in s.machines if m in tags)})" if tags and s.machines else ""


def machine_lines(scores: Sequence[MethodScores]) -> list[str]:
    """The header lines naming the machine of every timing (train s, control µs per step)."""
    tags = machine_tags(scores)
    by_origin: dict[str, list[str]] = {}
    for s in sorted(scores, key=lambda s: s.origin != "reference"):
        names = by_origin.setdefault(s.origin, [])
        names += [m for m in s.machines if m not in names]
    if not tags:
        machine = next((m for ms in by_origin.values() for m in ms), "not recorded")
        return [f"- Timings (train s, controller µs per step) were measured on one machine: {machine}."]
    lines = ["- Timings (train s, controller µs per step) were measured on more than one machine; each timing "
             "cell names its machine:"]
    for origin, names in by_origin.items():
        who = "the reference's runs" if origin == "reference" else "your runs"
        lines += [f"  - {tags[m]} ({who}): {m}" for m in names]
    return lines


def cost_cell(s: MethodScores, tags: dict[str, str] | None = None) -> str:
    """``train s · control µs`` of one row (with its machine's tag when the view has several)."""
    if not (math.isfinite(s.train_s) or math.isfinite(s.control_us)):
        return DASH
    train = f"{_short(s.train_s)} s" if math.isfinite(s.train_s) else DASH
    return f"{train} · {_short(s.control_us)} µs{_tag(s, tags or {})}"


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
        "- **Paired comparisons** (the per-arm tables' *vs best* column and every sentence that ranks two methods): "
        "seed k of two methods runs on the same dataset from the same initial state, so two rows are compared "
        "seed by seed, by the differences of their tracking scores (a seed-independent method's one value pairs "
        "with every seed; a diverged seed scores the floor). *vs best* gives the mean difference to the arm's "
        "best row besides pd and the oracle, its paired bootstrap interval, and on how many of the paired seeds "
        "the best is ahead. `≈` before a method marks a difference **within the seed spread**: the interval "
        "includes 0, so the seeds do not order the two rows. A difference outside it says the ordering held "
        "on (nearly) every seed; the exact one-sided sign test says how surprising that is: with 3 seeds even "
        "3 of 3 has p = 0.125, so no ordering of 3 seeds is significant at 5 %; with 5 seeds, 5 of 5 has "
        "p = 0.031.",
    ]


def _finding(scores: Sequence[MethodScores]) -> str:
    """Which row leads on the tracking score (besides the bounds), and whether the paired seeds separate
    it from the next one (:func:`linn_bench.reports.paired.compare`)."""
    ranked = sorted((s for s in scores if s.method not in (LOWER, UPPER) and math.isfinite(s.tracking.mean)),
                    key=lambda s: -s.tracking.mean)
    if len(ranked) < 2:
        return ""
    first, second = ranked[0], ranked[1]
    head = (f"Highest tracking score besides the bounds: {first.label} ({_interval(first.tracking)}), "
            f"then {second.label} ({_interval(second.tracking)})")
    p = paired.compare(first, second)
    if p is None or not p.testable:
        return f"{head}; one of them has a single seed, so the order is not tested."
    if p.exact:
        return f"{head}; both are seed-independent, so the difference ({_int(p.mean)}) is exact."
    sign = f"one-sided sign test p = {p.p_sign:.2g}"
    if not p.separated:
        verdict = f"within the seed spread: the seeds do not order them ({sign})"
    elif p.p_sign <= 0.05:
        verdict = f"ahead beyond the seed spread ({sign})"
    else:
        verdict = f"ahead beyond the seed spread, but with {p.n} seeds not significant at 5 % ({sign})"
    return (f"{head}. Paired over {p.n} seeds, {first.label} is ahead on {p.ahead} of {p.n}, by "
            f"{_int(p.mean)} [{_int(p.lo)}, {_int(p.hi)}]: {verdict}.")


def vs_best_cell(s: MethodScores, comparison: dict[str, paired.Paired], best: MethodScores | None) -> str:
    """A row's *vs best* cell: ``best``, the bounds' name, or the paired difference to the best."""
    if best is not None and s.label == best.label:
        return "best"
    if s.method in (LOWER, UPPER):
        return "bound"
    p = comparison.get(s.label)
    if p is None:
        return DASH
    if p.exact:
        return f"{_int(-p.mean)} (exact)"
    if not p.testable:
        return f"{_int(-p.mean)} (1 seed)"
    return f"{_int(-p.mean)} [{_int(-p.hi)}, {_int(-p.lo)}], best ahead on {p.ahead}/{p.n}"


def _marked(s: MethodScores, comparison: dict[str, paired.Paired]) -> str:
    """The row's label, after ``≈`` when its paired difference to the best is within the seed spread,
    and with what its configuration overrides, in words."""
    p = comparison.get(s.label)
    label = ("≈ " if p is not None and p.testable and not p.separated else "") + s.label
    if s.overrides:
        label += f": {in_words(s.overrides)}"
    return label


def _interval(e: Estimate) -> str:
    return _int(e.mean) + (", seed-independent" if e.fixed else f" [{_int(e.lo)}, {_int(e.hi)}]")


def render_headline(scores: Sequence[MethodScores]) -> list[str]:
    """The headline tables: methods × arms, sorted by the mean tracking score over arms. They hold the
    default configurations (every row when the view has none); the per-arm sections hold every row."""
    scores = [s for s in scores if s.default] or list(scores)
    if not scores:
        return []
    arms, order = arm_order(s.task for s in scores), method_order(scores)
    tags = machine_tags(scores)
    lines = ["## Headline", "", f"### Tracking score (0 = {LOWER}, 100 = {UPPER}; higher is better)", "",
             "Methods sorted by their mean tracking score over the arms they ran on (a mean, not a paired "
             "comparison: the per-arm sections compare the rows seed by seed). "
             "![tracking score per arm](leaderboard.png)", ""]
    lines += _grid(scores, order, arms, lambda s: tracking_cell(s.tracking), "tracking")
    lines += ["", "### Identification score (one-step BFR q̇ of the final model, %, joint mean; higher is better)", ""]
    lines += _grid(scores, order, arms, lambda s: bfr_cell(s.bfr), None)
    lines += ["", "### τ nMSE, offline test (dB, joint mean; lower is better)", ""]
    lines += _grid(scores, order, arms, lambda s: nmse_db_cell(s.nmse), None)
    lines += ["", "### Cost (training time · controller time per control step, median)", "",
              *machine_lines(scores), ""]
    lines += _grid(scores, order, arms, lambda s: cost_cell(s, tags), None)
    return lines + [""]


def _joints(rows: Sequence[Row], task: str) -> int:
    return max((len(r.stats.get("tracking_rmse_final", [])) for r in rows if r.task == task), default=0)


def _families(scores: Sequence[MethodScores]) -> list[tuple[str, ...]]:
    """The configuration families of ``scores`` (their overrides in words), the defaults first."""
    return sorted({s.overrides for s in scores}, key=lambda f: (f != (), f))


def render_arms(scores: Sequence[MethodScores], rows: Sequence[Row]) -> list[str]:
    """One section per arm: every row's aggregate scores, each compared seed by seed with the best row
    of its configuration family (the same overrides), best first within each family, then the notes on
    the rows worse than pd."""
    lines: list[str] = []
    tags = machine_tags(scores)
    for arm in arm_order(s.task for s in scores):
        families = _families([s for s in scores if s.task == arm])
        n = _joints(rows, arm)
        lines += [f"## {arm} ({n} joint{'s' if n != 1 else ''})", ""]
        if len(families) > 1:
            lines += ["Rows are compared with the best row of their own configuration (the same overrides); "
                      "the reference's defaults come first.", ""]
        header = ["method", "seeds", "tracking score", "vs best (paired)", "RMSE, geometric mean over joints (rad)",
                  "BFR q̇, one step (%)", "τ nMSE, offline test", "train (s)", "control (µs/step)"]
        table, findings = [], []
        for family in families:
            here = sorted((s for s in scores if s.task == arm and s.overrides == family),
                          key=lambda s: (not math.isfinite(s.tracking.mean), -s.tracking.mean if
                                         math.isfinite(s.tracking.mean) else 0.0, s.label))
            best, comparison = paired.best_row(here), paired.versus_best(here)
            for s in here:
                seeds = f"{s.n_seeds}, seed-independent" if s.seed_independent else str(s.n_seeds)
                if s.diverged:
                    seeds += f" ({s.diverged} diverged)"
                tag = _tag(s, tags)
                table.append([_marked(s, comparison), seeds, tracking_cell(s.tracking),
                              vs_best_cell(s, comparison, best), _spread(s.rmse, _fmt, False),
                              _spread(s.bfr, lambda x: f"{x:.1f}", False), _spread(s.nmse, _fmt, False),
                              _fmt(s.train_s) + (tag if math.isfinite(s.train_s) else ""),
                              _fmt(s.control_us) + (tag if math.isfinite(s.control_us) else "")])
            finding = _finding(here)
            if finding:
                findings.append(finding if not family else f"With {in_words(family)}: {finding[0].lower()}{finding[1:]}")
        lines += _table(header, table)
        for finding in findings:
            lines += ["", finding]
        lines += causes.notes(rows, [r for r in rows if r.task == arm])
        lines.append("")
    return lines + causes.section(rows)
