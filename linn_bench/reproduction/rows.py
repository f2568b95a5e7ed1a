"""One row of the claim table, and the small helpers the claims share."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.results import finite_mean
from linn_bench.reproduction.verdicts import T, Verdict

TJ, TH = "two_joint", "three_joint"


def row(c: Ctx, n: int, short: str, claim: str, paper: str, ours: str, verdict: Verdict, command: str,
        need: Sequence[tuple] = (), figures: Sequence[tuple[str, str]] = ()) -> dict[str, Any]:
    """One row of the claim table.

    Args:
        c: the context.
        n: the claim's number.
        short: the claim in a few words (the summary line).
        claim, paper, ours, command: the row's cells.
        verdict: the checks and how they were read (:class:`~linn_bench.reproduction.verdicts.Verdict`).
        need: the runs the claim reads, as ``(prefix, task, method[, period])`` for :meth:`Ctx.get`; if
            one has no result the verdict is "not testable".
        figures: the claim's figures: (file name, the number its title quotes, as in ``ours``).

    Returns:
        ``n``, ``short``, ``claim``, ``paper``, ``ours``, ``verdict`` (the word), ``verdict_cell``, ``why``,
        ``command``, ``figures`` and ``readings`` (the :class:`~linn_bench.reproduction.verdicts.Reading` s).
    """
    missing = [f"{x[1]} {x[2]}" for x in need if not c.get(*x)]
    if missing:
        verdict = Verdict((), missing=f"its runs ({', '.join(missing)}) have no finished result (not run: the time "
                                      "budget or --report-only; or failed)")
    return {"n": n, "short": short, "claim": claim, "paper": paper, "ours": ours, "verdict": verdict.word,
            "verdict_cell": verdict.cell(), "why": verdict.why(), "command": command,
            "figures": [f for f in figures if f[1] != "—"] if verdict.word != T else [],
            "readings": verdict.readings}


def jm(x: np.ndarray) -> float:
    """The joint mean of the seed means (every finite entry counts once: seeds × joints)."""
    return finite_mean(x)


def pct(x: float) -> str:
    """A BFR as ``42.5 %`` (``—`` when unknown)."""
    return f"{x:.3g} %" if np.isfinite(x) else "—"
