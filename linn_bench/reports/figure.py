"""The leaderboard's figure: the tracking score of every method on every arm, with its interval.

One panel per arm (in the registry's order), the methods on the y axis in the headline's order (best
mean tracking score on top), each a point with its bootstrap interval; pd and the oracle are marked
by lines at 0 and 100. A method with one seed is an open point, a seed-independent one a diamond;
a method with diverged seeds is drawn in red with the count beside it.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

from linn_bench.reports.scores import FLOOR, LEVEL, LOWER, UPPER, MethodScores, arm_order, method_order

DPI = 110


def _pyplot():
    """matplotlib's pyplot on the Agg backend, imported on first use (it costs about 0.25 s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def render_png(scores: Sequence[MethodScores]) -> bytes:
    """The figure as PNG bytes (an empty figure saying so when no row has a tracking score)."""
    plt = _pyplot()
    arms = arm_order(s.task for s in scores)
    order = method_order(scores)
    fig, axes = plt.subplots(1, max(1, len(arms)), figsize=(2.6 * max(1, len(arms)) + 1.2, 0.32 * len(order) + 1.6),
                             sharey=True, squeeze=False)
    at = {(s.label, s.task): s for s in scores}
    finite = [v for s in scores for v in (s.tracking.lo, s.tracking.hi) if math.isfinite(v)]
    left, right = min([FLOOR, *finite]) - 8, max([100.0, *finite]) + 8
    ys = {label: i for i, label in enumerate(reversed(order))}
    for ax, arm in zip(axes[0], arms):
        ax.axvline(0, color="0.45", linestyle="--", linewidth=1.0)
        ax.axvline(100, color="tab:green", linestyle="--", linewidth=1.0)
        ax.text(0, len(order) - 0.35, f" {LOWER}", fontsize=7, color="0.35", va="bottom")
        ax.text(100, len(order) - 0.35, f"{UPPER} ", fontsize=7, color="tab:green", va="bottom", ha="right")
        for label in order:
            s = at.get((label, arm))
            if s is None or not math.isfinite(s.tracking.mean):
                continue
            e, y = s.tracking, ys[label]
            color = "tab:red" if e.diverged else "tab:blue"
            marker, face = ("D", color) if e.fixed else ("o", "white" if e.n == 1 else color)
            ax.errorbar(e.mean, y, xerr=[[e.mean - e.lo], [e.hi - e.mean]], fmt=marker, color=color,
                        markerfacecolor=face, markersize=5, capsize=2.5, linewidth=1.2)
            if e.diverged:
                ax.annotate(f"{e.diverged}/{e.n} div.", (e.mean, y), xytext=(6, -3), textcoords="offset points",
                            fontsize=7, color="tab:red")
        ax.set_title(arm, fontsize=10)
        ax.set_xlim(left, right)
        ax.grid(axis="x", color="0.9")
        ax.set_xlabel("tracking score")
    axes[0][0].set_yticks(list(ys.values()), list(ys.keys()), fontsize=8)
    axes[0][0].set_ylim(-0.7, len(order) + 0.2)
    fig.suptitle(f"Tracking score (0 = {LOWER}, 100 = {UPPER}); bars: {LEVEL:.0%} bootstrap interval over seeds; "
                 "open: 1 seed; diamond: seed-independent", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    return buf.getvalue()
