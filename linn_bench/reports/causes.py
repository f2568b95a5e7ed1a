"""The leaderboard's notes on the rows that track some joint worse than ``pd`` (no model), and the causes.

A row is *worse than pd* when its mean final tracking RMSE exceeds pd's on some joint (pd's row as the
scores use it: :func:`linn_bench.reports.scores.bound_for`, the pd of the row's family of overrides). The causes live as data in
:mod:`baselines.explanations` (a table of cause id → title and text, and ``(task, method)`` → cause
id); each cause is written once, in the "Causes" section, under an anchor (``#cause-<id>``), and every
note links to it. A cause that is not a measured one says so and says what was measured and tried.
The causes were measured on the default configurations: a row of another configuration gets a note
that says none was measured for it.
"""

from __future__ import annotations

from collections.abc import Sequence

from baselines import explanations
from linn_bench.reports.board import Row
from linn_bench.reports.scores import LOWER, UPPER, arm_order, bound_for, bound_rows

#: The note of a row of another configuration than the default (the causes were measured on those).
OTHER_CONFIGURATION = ("not examined: the causes in `baselines/explanations.py` were measured on the default "
                       "configurations, and this row has another")
#: The note of a default configuration's row that the cause table lacks.
MISSING = "no cause recorded in `baselines/explanations.py` (nothing measured yet)"


def anchor(cause_id: str) -> str:
    """The Markdown anchor of a cause (``cause-<id>``)."""
    return f"cause-{cause_id}"


def worse_joints(rows: Sequence[Row]) -> list[tuple[Row, list[int]]]:
    """Each row (besides the bounds) that tracks some joint worse than its arm's pd, with those joints (1-based)."""
    bounds = bound_rows(rows)
    out = []
    for r in rows:
        pd = bound_for(bounds, r.task, r.overrides, LOWER, pair=False)  # the pd of the same change if it ran
        if r.method in (LOWER, UPPER) or pd is None:
            continue
        pairs = zip(r.stats["tracking_rmse_final"], pd.stats["tracking_rmse_final"])
        worse = [j + 1 for j, ((m, _, n), (p, _, k)) in enumerate(pairs) if n and k and m > p]
        if worse:
            out.append((r, worse))
    return out


def causes_of(row: Row) -> tuple[str, ...]:
    """The ids of the causes that explain ``row`` (a default configuration's); empty without one."""
    return tuple(explanations.WORSE_THAN_PD.get((row.task, row.method), ())) if row.default else ()


def _link(cause_id: str) -> str:
    cause = explanations.CAUSES[cause_id]
    return f"[{'cause' if cause.measured else 'not explained; what was measured'}: {cause.title}](#{anchor(cause_id)})"


def notes(rows: Sequence[Row], task_rows: Sequence[Row]) -> list[str]:
    """The notes under one arm's table: every row of ``task_rows`` worse than pd, with a link to its cause.

    Args:
        rows: every row of the view (pd's row is looked up there).
        task_rows: the arm's rows.
    """
    keep = {id(r) for r in task_rows}
    lines = []
    for r, joints in worse_joints(rows):
        if id(r) not in keep:
            continue
        ids = causes_of(r)
        why = "; ".join(_link(c) for c in ids) if ids else (MISSING if r.default else OTHER_CONFIGURATION)
        lines.append(f"- **{r.label}** tracks joint {', '.join(map(str, joints))} worse than pd (final RMSE): {why}.")
    return ["", "Worse than no model on some joint:", "", *lines] if lines else []


def section(rows: Sequence[Row]) -> list[str]:
    """The "Causes" section: each cause some row of ``rows`` links to, written once, in the table's order."""
    order = arm_order(r.task for r in rows)
    worse = sorted(worse_joints(rows), key=lambda item: order.index(item[0].task))
    used = {c for r, _ in worse for c in causes_of(r)}
    if not used:
        return []
    lines = ["## Causes", "",
             "Why a row above tracks some joint worse than pd (no model at all). Each cause is written once and "
             "the rows it explains link to it; the texts live in `baselines/explanations.py`. A cause marked "
             "*not explained* has no measured cause yet: its text says what was measured and tried.", ""]
    for cause_id, cause in explanations.CAUSES.items():
        if cause_id not in used:
            continue
        rows_here = ", ".join(f"{r.label} on {r.task}" for r, _ in worse if cause_id in causes_of(r))
        kind = "" if cause.measured else " (not explained)"
        lines += [f'<a id="{anchor(cause_id)}"></a>', "", f"### {cause.title}{kind}", "", f"Rows: {rows_here}.", "",
                  cause.text, ""]
    return lines
