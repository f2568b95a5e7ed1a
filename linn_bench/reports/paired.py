"""Paired comparisons of two leaderboard rows over the same seeds: what "A tracks better than B" rests on.

Seed ``k`` of two methods on one arm runs on the same dataset (the seed draws it) from the same
initial state, so the fair comparison is seed by seed: the differences ``d_k = s_A(k) − s_B(k)`` of
their tracking scores (:mod:`linn_bench.reports.scores`; a diverged seed scores the floor, so a
divergence counts against its method; on one arm the score is an affine function of the log of the
joint-aggregated final RMSE, so ``d_k`` is a scaled difference of log RMSEs). A seed-independent
method (pd, oracle, slotine-li) has one value, which pairs with every seed.

For each pair: the seeds both have (``n``), on how many ``A`` is ahead, the mean difference with
its paired percentile bootstrap interval (the seeds resampled together, :func:`scores.bootstrap`), and
the exact one-sided sign test ``P(at least that many seeds ahead | no difference)``. ``A`` is
*separated* from ``B`` when the bootstrap interval of the mean difference excludes 0, or, for two
seed-independent methods, when their one exact difference is not 0. What this can show with few
seeds: a separation says the ordering held on (nearly) every seed; the sign test puts a number on
how surprising that is: with 3 seeds even 3 of 3 has p = 0.125, so no ordering of 3 seeds is
significant at 5 %; with 5 seeds, 5 of 5 has p = 0.031. "Within the seed spread" (not separated)
says the seeds do not order the two methods consistently.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from linn_bench.reports.scores import LOWER, UPPER, MethodScores, bootstrap


@dataclasses.dataclass(frozen=True)
class Paired:
    """The paired comparison of row ``a`` with row ``b`` (differences ``a − b``).

    Attributes:
        a, b: the rows' labels.
        n: seeds paired (1 for two seed-independent methods).
        ahead: seeds on which ``a`` scores higher.
        mean, lo, hi: the mean difference and its paired bootstrap interval.
        exact: both are seed-independent: one exact difference, no spread.
        p_sign: the one-sided exact sign test of ``ahead`` of ``n`` (ties count against).
    """

    a: str
    b: str
    n: int
    ahead: int
    mean: float
    lo: float
    hi: float
    exact: bool
    p_sign: float

    @property
    def separated(self) -> bool:
        """Whether ``a`` is ahead of ``b`` beyond the seed spread (see the module docstring)."""
        if self.exact:
            return self.mean > 0
        return self.n >= 2 and self.lo > 0

    @property
    def testable(self) -> bool:
        """Whether there is anything to compare: two seeds or more, or an exact difference."""
        return self.exact or self.n >= 2


def sign_test(ahead: int, n: int) -> float:
    """``P(X >= ahead)`` for ``X ~ Binomial(n, 1/2)``: the exact one-sided sign test."""
    if n <= 0:
        return math.nan
    return sum(math.comb(n, k) for k in range(ahead, n + 1)) / 2 ** n


def per_seed(s: MethodScores, seeds: Sequence[int]) -> list[float]:
    """Row ``s``'s tracking score on each of ``seeds`` (a seed-independent row's one value on all)."""
    if s.seed_independent:
        return [s.tracking.mean] * len(seeds)
    return [s.tracking_by_seed[k] for k in seeds]


def common_seeds(a: MethodScores, b: MethodScores) -> list[int]:
    """The seeds both rows have a tracking score on (a seed-independent row has every seed)."""
    if a.seed_independent and b.seed_independent:
        return [0]
    if a.seed_independent:
        return sorted(b.tracking_by_seed)
    if b.seed_independent:
        return sorted(a.tracking_by_seed)
    return sorted(set(a.tracking_by_seed) & set(b.tracking_by_seed))


def compare(a: MethodScores, b: MethodScores) -> Paired | None:
    """The paired comparison of ``a`` with ``b``; None when either has no tracking score."""
    if not (math.isfinite(a.tracking.mean) and math.isfinite(b.tracking.mean)):
        return None
    seeds = common_seeds(a, b)
    if not seeds:
        return None
    d = np.asarray(per_seed(a, seeds)) - np.asarray(per_seed(b, seeds))
    exact = a.seed_independent and b.seed_independent
    lo, hi = (float(d[0]), float(d[0])) if exact else bootstrap(d)
    ahead = int((d > 0).sum())
    return Paired(a.label, b.label, len(seeds), ahead, float(d.mean()), lo, hi, exact, sign_test(ahead, len(seeds)))


def best_row(scores: Sequence[MethodScores]) -> MethodScores | None:
    """The row with the highest mean tracking score besides the bounds (pd, oracle); None without one."""
    ranked = [s for s in scores if s.method not in (LOWER, UPPER) and math.isfinite(s.tracking.mean)]
    return max(ranked, key=lambda s: s.tracking.mean) if ranked else None


def versus_best(scores: Sequence[MethodScores]) -> dict[str, Paired]:
    """Every row besides the bounds and the best, compared with the best row (label → comparison)."""
    best = best_row(scores)
    out: dict[str, Paired] = {}
    if best is None:
        return out
    for s in scores:
        if s.label == best.label or s.method in (LOWER, UPPER):
            continue
        paired = compare(best, s)
        if paired is not None:
            out[s.label] = paired
    return out
