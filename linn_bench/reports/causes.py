"""The leaderboard's notes on the rows that track some joint worse than ``pd`` (no model), and the causes.

A row is *worse than pd* when its mean final tracking RMSE exceeds pd's on some joint (pd's row as the
scores use it: :func:`linn_bench.reports.scores.bound_rows`). The causes live as data in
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
from linn_bench.reports.scores import LOWER, UPPER, bound_rows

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
    pd = {task: row.stats["tracking_rmse_final"] for (task, method), row in bound_rows(rows).items()
          if method == LOWER}
    out = []
    for r in rows:
        if r.method in (LOWER, UPPER) or r.task not in pd:
            continue
        worse = [j + 1 for j, ((m, _, n), (p, _, k)) in enumerate(zip(r.stats["tracking_rmse_final"], pd[r.task]))
                 if n and k and m > p]
        if worse:
            out.append((r, worse))
    return out


def cause_of(row: Row) -> str | None:
    """The id of the cause that explains ``row`` (a default configuration's), or None."""
    return explanations.WORSE_THAN_PD.get((row.task, row.method)) if row.default else None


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
        cause = cause_of(r)
        why = (MISSING if r.default else OTHER_CONFIGURATION) if cause is None else (
            f"[{'cause' if explanations.CAUSES[cause].measured else 'not explained; what was measured'}: "
            f"{explanations.CAUSES[cause].title}](#{anchor(cause)})")
        lines.append(f"- **{r.label}** tracks joint {', '.join(map(str, joints))} worse than pd (final RMSE): {why}.")
    return ["", "Worse than no model on some joint:", "", *lines] if lines else []


def section(rows: Sequence[Row]) -> list[str]:
    """The "Causes" section: each cause some row of ``rows`` links to, written once, in the table's order."""
    used = {cause_of(r) for r, _ in worse_joints(rows)} - {None}
    if not used:
        return []
    lines = ["## Causes", "",
             "Why a row above tracks some joint worse than pd (no model at all). Each cause is written once and "
             "the rows it explains link to it; the texts live in `baselines/explanations.py`. A cause marked "
             "*not explained* has no measured cause yet: its text says what was measured and tried.", ""]
    for cause_id, cause in explanations.CAUSES.items():
        if cause_id not in used:
            continue
        rows_here = ", ".join(f"{r.label} on {r.task}" for r, _ in worse_joints(rows) if cause_of(r) == cause_id)
        kind = "" if cause.measured else " (not explained)"
        lines += [f'<a id="{anchor(cause_id)}"></a>', "", f"### {cause.title}{kind}", "", f"Rows: {rows_here}.", "",
                  cause.text, ""]
    return lines
