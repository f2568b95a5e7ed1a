"""``REPRODUCTION.md``: the claim table, the tables beyond it, the figures and how the report was made."""

from __future__ import annotations

import datetime
from typing import Any

from linn_bench.reports.render import machine_description
from linn_bench.reproduction.claims import claims, summary_lines
from linn_bench.reproduction.claims_two import metric_check
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.plan import Plan
from linn_bench.reproduction.results import Results
from linn_bench.reproduction.studies import gain_rows
from linn_bench.reproduction.tables import gain_table, gain_text, groups_table, horizon_lines, lstsq_table, period_table, \
    v_table
from linn_bench.reproduction.verdicts import BREAK, MACHINE_NOTE, thresholds_lines

REPORT = "REPRODUCTION.md"
FIG_DIR = "reproduction"  # the figures' folder beside the report (and summary.json)


def _header(c: Ctx, groups: list[dict[str, Any]], elapsed: float) -> list[str]:
    """The lines above the claim table: how, when and where the report was made, and how to read it."""
    plan, res = c.plan, c.res
    when = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    n_runs = res.n_runs()
    reused = sum(g.get("reused_before", 0) for g in groups)
    lines = [
        f"- Made by: `linn-bench reproduce{' --quick' if plan.quick else ''}` ({n_runs} runs, seeds "
        f"{', '.join(map(str, plan.seeds))}, {plan.duration:g} s episodes, {elapsed / 60:.1f} min wall on "
        f"{groups[0].get('workers', 2) if groups else 2} workers; {reused} runs read back from earlier commands, "
        "e.g. the benchmark sweep, see “How this report was made”)",
        f"- Date: {when}; machine: {machine_description()}",
        f"- Runs finished: {n_runs} of {res.planned} planned"
        + ("" if n_runs >= res.planned else
           " — `--report-only` ran nothing; a claim without its runs says so (`linn-bench reproduce` without "
           "--report-only runs the rest)" if any(g.get("report_only") for g in groups) else
           " — the time budget ran out; a claim without its runs says so "
           "(rerun the same command to finish: finished runs are read back from their run directories)"),
        f"- Control periods: {', '.join(c.pn(p) for p in plan.periods)}; each claim is judged at its experiment's "
        "default period (`linn_bench/hyperparams/control.toml`), the other period is in the tables below.",
        "- Ours: mean ± sample std over seeds (joints separated by “/”); a diverged run is left out of the means of "
        "tracking and counted (its BFRs count, marked). BFR = 100 % · max(1 − ‖x − x̂‖ / ‖x − x̄‖, 0), of the "
        "*final* (fine-tuned) model along the recorded closed-loop episode: the **simulated BFR** (0.25 s open-loop "
        "windows restarted from the plant's state) and the **one-step BFR** (one step ahead from every recorded "
        "state); the true model scores ≥ 99 % on both (row 0).",
        f"- {MACHINE_NOTE}",
    ]
    if plan.quick:
        lines += ["- **Quick mode**: one seed, 3 s episodes, 3-epoch training of E2/E4, 30 epochs for the three_joint LINN, no LNN/DeLaN. "
                  "The numbers and verdicts below test the machinery, not the paper."]
    return lines


def _figure_cell(r: dict[str, Any]) -> str:
    """A claim's figures: each a link and the number its title quotes."""
    return BREAK.join(f"[{name}]({FIG_DIR}/{name}): {text}" for name, text in r["figures"]) or "—"


def _claim_table(c: Ctx, rows: list[dict[str, Any]]) -> list[str]:
    """The claim table: the metric check (row 0) and one row per claim."""
    lines = ["| # | claim | paper | ours | verdict | why | figure | command |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in [metric_check(c), *rows]:
        cells = [str(r["n"]), r["claim"], r["paper"], r["ours"], r["verdict_cell"], r["why"], _figure_cell(r),
                 f"`{r['command']}`"]
        lines.append("| " + " | ".join(x.replace("|", "\\|").replace("\n", " ") for x in cells) + " |")
    return lines


def render_report(plan: Plan, res: Results, refits: list[dict], heldout: dict, groups: list[dict[str, Any]],
                  elapsed: float, figs: list[tuple[str, str]], horizons: dict | None = None) -> str:
    """The Markdown report (figures already drawn, see :func:`linn_bench.reproduction.figures.make_figures`).

    Args:
        plan: the plan.
        res: the results.
        refits: the refits (see :func:`linn_bench.reproduction.stages.refit_stage`).
        heldout: the held-out scores (see :func:`linn_bench.reproduction.stages.heldout_scores`).
        groups: the per-group timing entries (see :class:`linn_bench.reproduction.runner.Runner`).
        elapsed: wall time of the whole command (s).
        figs: the figures' file names (in :data:`FIG_DIR`) and captions.
        horizons: the horizon scan (see :func:`linn_bench.reproduction.horizons.horizon_scan`).

    Returns:
        The report's text.
    """
    c = Ctx(plan, res, refits, heldout, horizons)
    gains = gain_rows(c)
    rows = claims(c)
    lines = ["# Reproduction of “Physics-guided and Neural Network Learning-based Sliding Mode Control”", ""]
    lines += summary_lines(rows)
    lines += [""] + _header(c, groups, elapsed)
    lines += ["", "## How the verdicts are reached", ""]
    lines += thresholds_lines()
    lines += ["", "## Claims", ""]
    lines += _claim_table(c, rows)
    lines += ["", "## Every experiment at both control periods", "",
              "The paper's controller is continuous-time; here the controller and the update law are a zero-order "
              "hold with an explicit Euler step at `control.period` over a 1 ms MuJoCo plant.", ""]
    lines += period_table(c)
    lines += ["", "## The simulated BFR against the horizon", ""]
    lines += horizon_lines(c)
    lines += ["", "## three_joint: the paper regime, exact least squares, and the identifiable preset", ""]
    lines += lstsq_table(c)
    lines += ["", "## E4 against V", ""]
    lines += v_table(c)
    lines += ["", "## E1 gain study (beyond the paper)", ""]
    lines += gain_text(c, gains)
    lines += gain_table(c, gains)
    lines += ["", "## Figures", ""]
    lines += [f"- [{name}]({FIG_DIR}/{name}): {caption}" for name, caption in figs]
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
              "- Held-out scores (claims 4, 11, 12) are on the sixth closed-loop trajectory (T = 12 s), not a training period.",
              "- Raw numbers of every run and the per-group timings: `reproduction/summary.json`."]
    return "\n".join(lines) + "\n"
