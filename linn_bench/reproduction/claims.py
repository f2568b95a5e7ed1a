"""The claim table: one row per claim of the paper, its number, ours, and a verdict computed from ours.

Every verdict is computed from the numbers by the rule and thresholds of
:mod:`linn_bench.reproduction.verdicts` (stated once, at the top of the report), so a rerun that
gives other numbers gives its own verdicts, and a row's "why" is rendered from the very checks that
gave its verdict. The claims are in :mod:`~linn_bench.reproduction.claims_two` (the metric check,
E1–E4) and :mod:`~linn_bench.reproduction.claims_three` (both arms, three_joint, cost);
:func:`claims` gives them in the report's order, :func:`summary_lines` the line that opens the report.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from linn_bench.reproduction.claims_three import cost, fine_tuning, three_joint_control, three_joint_identification, \
    three_joint_refit
from linn_bench.reproduction.claims_two import e1_mismatch, e1_predictions, e1_tracking, e1_unsolvable_ode, e2_like_e3, \
    e3_below_oracle, e4_larger_v, e4_like_e2, metric_check
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.verdicts import VERDICTS

#: The claims in the report's order (row 1 to 13); row 0 is :func:`metric_check`.
CLAIMS: tuple[Callable[[Ctx], dict[str, Any]], ...] = (
    e1_tracking, e1_predictions, e1_mismatch, fine_tuning, e1_unsolvable_ode,
    e2_like_e3, e3_below_oracle,
    e4_like_e2, e4_larger_v,
    three_joint_control, three_joint_identification, three_joint_refit,
    cost,
)


def claims(c: Ctx) -> list[dict[str, Any]]:
    """Every claim's row (see :func:`linn_bench.reproduction.rows.row`), in order; the metric check not included."""
    return [claim(c) for claim in CLAIMS]


def summary_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The summary that opens the report: the count of each verdict, then one line per verdict naming its claims."""
    groups = {v: [r for r in rows if r["verdict"] == v] for v in VERDICTS}
    counts = ", ".join(f"{len(g)} {v}" for v, g in groups.items())
    lines = [f"**Summary: of the paper's {len(rows)} claims, {counts}** (a claim that is a BFR judged on the paper's "
             "own metric, the simulated BFR).", ""]
    for v, g in groups.items():
        if g:
            lines.append(f"- **{v}** ({len(g)}): " + "; ".join(f"{r['n']} {r['short']}" for r in g) + ".")
    return lines
