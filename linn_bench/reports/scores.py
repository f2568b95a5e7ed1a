"""The leaderboard's scores: one number per task × method, comparable across arms, with a bootstrap interval.

Three scores, each computed per seed and then averaged over seeds (the intervals are over seeds):

* **tracking score** — 0 = ``pd`` (no model), 100 = ``oracle`` (the true model), on a log scale of
  the joint-aggregated final tracking RMSE. A seed's RMSE is the geometric mean over joints of
  ``tracking_rmse_final`` (so the log of it is the mean of the joints' logs), and its score is
  ``100 · (log r_pd − log r) / (log r_pd − log r_oracle)``. pd and the oracle are seed-independent:
  one value each. A seed that diverged scores :data:`FLOOR` (−100: as far below pd as the oracle is
  above it, on the log scale) and is counted; a finite score below the floor is clipped to it, so a
  diverged seed never scores better than one that finished.
* **identification score** — the joint mean of the final model's one-step BFR q̇
  (``bfr_qd_onestep_final``, %), over the seeds that did not diverge.
* **offline test τ nMSE** — the joint mean of ``identification.test_tau_nmse`` over the seeds that
  did not diverge (the Markdown shows it in dB, 10 · log10).

Interval: a percentile bootstrap of the mean over seeds (:func:`bootstrap`: :data:`N_RESAMPLES`
resamples with replacement, a fixed RNG seed, so the file is reproducible). A seed-independent method
has one value and no interval; a method with one seed has its value and no spread.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence

import numpy as np

import tasks
from linn_bench.reports.board import Row

#: Resamples of a bootstrap interval.
N_RESAMPLES = 2000
#: The bootstrap's RNG seed: every interval is drawn with a fresh generator of this seed.
RNG_SEED = 22
#: Coverage of the interval.
LEVEL = 0.95
#: The tracking score of a seed that diverged, and the lowest score a seed can have.
FLOOR = -100.0
#: The methods that set the tracking score's ends.
LOWER, UPPER = "pd", "oracle"


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A mean over seeds with its interval.

    Attributes:
        mean: the mean over the seeds scored (NaN when none is).
        lo, hi: the bootstrap interval (equal to the mean when there is no spread to resample).
        n: seeds scored (for the tracking score, diverged seeds included).
        diverged: how many of them diverged (scored :data:`FLOOR`).
        fixed: a seed-independent method's one value.
    """

    mean: float
    lo: float
    hi: float
    n: int
    diverged: int = 0
    fixed: bool = False

    @property
    def has_interval(self) -> bool:
        """Whether the interval is a spread over seeds (two seeds or more of a seed-dependent method)."""
        return not self.fixed and self.n >= 2 and math.isfinite(self.mean)


NONE = Estimate(math.nan, math.nan, math.nan, 0)


@dataclasses.dataclass(frozen=True)
class MethodScores:
    """The scores of one leaderboard row.

    Attributes:
        task, method, config_hash, default: the row's key (and whether it is the default configuration).
        n_seeds, diverged: runs found, and how many diverged.
        seed_independent: the method ignores the seed.
        tracking: the tracking score (0 = pd, 100 = oracle).
        rmse: the geometric mean over joints of the final tracking RMSE (rad), over the seeds that finished.
        bfr: the joint mean of the final model's one-step BFR q̇ (%).
        nmse: the joint mean of the offline test τ nMSE.
        train_s, control_us: mean training time (s) and median controller time per step (µs).
        row_label: the row's name in the tables (:attr:`linn_bench.reports.board.Row.label`).
        origin: ``reference`` or ``yours``.
        overrides: what its configuration changes against the default, in words.
        machines: the machine(s) its timings were measured on.
        tracking_by_seed: each seed's tracking score (a diverged seed at :data:`FLOOR`), for the paired
            comparisons (:mod:`linn_bench.reports.paired`); one entry for a seed-independent method.
    """

    task: str
    method: str
    config_hash: str
    default: bool
    n_seeds: int
    diverged: int
    seed_independent: bool
    tracking: Estimate
    rmse: Estimate
    bfr: Estimate
    nmse: Estimate
    train_s: float
    control_us: float
    row_label: str = ""
    origin: str = "reference"
    overrides: tuple[str, ...] = ()
    machines: tuple[str, ...] = ()
    tracking_by_seed: dict[int, float] = dataclasses.field(default_factory=dict)

    @property
    def label(self) -> str:
        """The row's name: the method, with its configuration hash when that is not the default one
        (and ``· yours`` for a run of yours beside the reference)."""
        return self.row_label or (self.method if self.default else f"{self.method} ({self.config_hash})")


def bootstrap(values: Sequence[float], n_resamples: int = N_RESAMPLES, seed: int = RNG_SEED,
              level: float = LEVEL) -> tuple[float, float]:
    """The percentile bootstrap interval of the mean of ``values``.

    Args:
        values: one value per seed (finite).
        n_resamples: resamples of the seeds, with replacement.
        seed: the RNG seed (the same interval every time).
        level: the interval's coverage.

    Returns:
        ``(lo, hi)``; both the value itself for a single value, NaN for none.
    """
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return math.nan, math.nan
    if v.size == 1:
        return float(v[0]), float(v[0])
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(n_resamples, v.size))].mean(axis=1)
    tail = 100.0 * (1.0 - level) / 2.0
    lo, hi = np.percentile(means, [tail, 100.0 - tail])
    return float(lo), float(hi)


def estimate(values: Sequence[float], diverged: int = 0, fixed: bool = False) -> Estimate:
    """The mean of ``values`` (one per seed) with its bootstrap interval; ``fixed`` for one value."""
    v = [float(x) for x in values if math.isfinite(x)]
    if not v:
        return dataclasses.replace(NONE, diverged=diverged)
    mean = float(np.mean(v))
    lo, hi = (mean, mean) if fixed else bootstrap(v)
    return Estimate(mean, lo, hi, len(v), diverged, fixed)


def joint_geomean(values: Sequence[float]) -> float:
    """The geometric mean over joints; NaN when a joint has no value or a value that is not positive."""
    v = np.asarray(values, dtype=float)
    if v.size == 0 or not np.all(np.isfinite(v)) or np.any(v <= 0):
        return math.nan
    return float(np.exp(np.log(v).mean()))


def joint_mean(values: Sequence[float]) -> float:
    """The mean over joints; NaN when a joint has no value."""
    v = np.asarray(values, dtype=float)
    return float(v.mean()) if v.size and np.all(np.isfinite(v)) else math.nan


def tracking_score(rmse: float, rmse_pd: float, rmse_oracle: float) -> float:
    """``100 · (log r_pd − log r) / (log r_pd − log r_oracle)``, clipped below at :data:`FLOOR`."""
    score = 100.0 * (math.log(rmse_pd) - math.log(rmse)) / (math.log(rmse_pd) - math.log(rmse_oracle))
    return max(FLOOR, score)


def _row_rmse(row: Row) -> list[float]:
    """The joint-aggregated final RMSE of each seed of ``row`` that finished."""
    return [joint_geomean(s) for s in row.samples.get("tracking_rmse_final", [])]


def _preference(row: Row) -> tuple[bool, bool]:
    """Which pd (or oracle) row of a family sets its reference: the default configuration first, then
    the reference's runs before yours."""
    return row.default, row.origin == "reference"


def bound_rows(rows: Iterable[Row]) -> dict[tuple[str, tuple[str, ...], str], Row]:
    """The pd and oracle rows the scores are measured against, by ``(task, family, method)``: a
    family is a configuration's overrides in words (:attr:`Row.overrides`, ``()`` for the defaults),
    so rows that change the same keys (``--set reference.omega=…``) are scored against the pd and
    oracle of the same change when there are such runs; the reference's rows before yours."""
    found: dict[tuple[str, tuple[str, ...], str], Row] = {}
    for row in rows:
        if row.method not in (LOWER, UPPER) or not any(math.isfinite(r) for r in _row_rmse(row)):
            continue
        key = (row.task, row.overrides, row.method)
        if key not in found or _preference(row) > _preference(found[key]):
            found[key] = row
    return found


def bound_for(bounds: dict[tuple[str, tuple[str, ...], str], Row], task: str, family: tuple[str, ...],
              method: str, pair: bool = True) -> Row | None:
    """The pd (or oracle) row a row of ``task`` and ``family`` is measured against: its family's when
    both pd and the oracle ran in it (``pair``; else when ``method`` did), else the defaults', else any
    (the default configuration's first)."""
    if (task, family, method) in bounds and (not pair or (task, family, LOWER if method == UPPER else UPPER)
                                              in bounds):
        return bounds[(task, family, method)]
    if (task, (), method) in bounds:
        return bounds[(task, (), method)]
    others = sorted((row for (t, _, m), row in bounds.items() if t == task and m == method),
                    key=_preference, reverse=True)
    return others[0] if others else None


def references(rows: Iterable[Row]) -> dict[tuple[str, tuple[str, ...]], tuple[float, float]]:
    """Each ``(task, family)``'s ``(r_pd, r_oracle)``: the joint-aggregated RMSE of pd and of the oracle.

    The rows of :func:`bound_for` are used. A task without both, or whose oracle does not track
    better than pd, has no reference (and no tracking score).
    """
    rows = list(rows)
    bounds = bound_rows(rows)
    out = {}
    for task, family in {(r.task, r.overrides) for r in rows}:
        pair = [bound_for(bounds, task, family, m) for m in (LOWER, UPPER)]
        if None in pair:
            continue
        lower, upper = (float(np.mean([r for r in _row_rmse(b) if math.isfinite(r)])) for b in pair)
        if upper < lower:
            out[(task, family)] = (lower, upper)
    return out


def _mean(stats: list[tuple[float, float, int]]) -> float:
    return stats[0][0] if stats and stats[0][2] else math.nan


def score_row(row: Row, reference: tuple[float, float] | None) -> MethodScores:
    """The scores of one row, given its task's ``(r_pd, r_oracle)`` (None: no tracking score)."""
    rmse = _row_rmse(row)
    fixed = row.seed_independent
    by_seed: dict[int, float] = {}
    if reference is None:
        tracking = NONE
    else:
        per_seed = [tracking_score(r, *reference) for r in rmse if math.isfinite(r)]
        per_seed += [FLOOR] * row.diverged
        tracking = estimate(per_seed, row.diverged, fixed and not row.diverged)
        seeds = row.sample_seeds.get("tracking_rmse_final", [])
        if len(seeds) == len(rmse):
            by_seed = {seed: tracking_score(r, *reference) for seed, r in zip(seeds, rmse) if math.isfinite(r)}
        by_seed.update({seed: FLOOR for seed in row.diverged_seeds})
    bfr = [joint_mean(s) for s in row.samples.get("bfr_qd_onestep_final", [])]
    nmse = [joint_mean(s) for s in row.samples.get("test_tau_nmse", [])]
    return MethodScores(row.task, row.method, row.config_hash, row.default, len(row.seeds), row.diverged,
                        fixed, tracking, estimate(rmse, fixed=fixed), estimate(bfr, fixed=fixed), estimate(nmse),
                        _mean(row.stats.get("train_s", [])), _mean(row.stats.get("control_step_us_median", [])),
                        row.label, row.origin, row.overrides, row.machines, by_seed)


def score_rows(rows: Sequence[Row]) -> list[MethodScores]:
    """The scores of every row, in the rows' order."""
    refs = references(rows)
    return [score_row(row, refs.get((row.task, row.overrides))) for row in rows]


def joint_estimates(row: Row, key: str, fixed: bool = False) -> list[Estimate]:
    """Per joint, the mean over seeds of column ``key`` with its bootstrap interval."""
    samples = row.samples.get(key, [])
    width = max((len(s) for s in samples), default=0)
    return [estimate([s[j] for s in samples if j < len(s)], fixed=fixed) for j in range(width)]


def arm_order(names: Iterable[str]) -> list[str]:
    """The arms in the registry's order (two_joint, three_joint, ur5e, panda, iiwa14), others after by name."""
    known = list(tasks.DOMAINS)
    return sorted(set(names), key=lambda t: (known.index(t) if t in known else len(known), t))


def method_order(scores: Sequence[MethodScores]) -> list[str]:
    """Method labels by their mean tracking score over the arms where they have one, best first
    (methods without a tracking score last, by their mean identification score)."""
    by: dict[str, tuple[list[float], list[float]]] = {}
    for s in scores:
        track, ident = by.setdefault(s.label, ([], []))
        if math.isfinite(s.tracking.mean):
            track.append(s.tracking.mean)
        if math.isfinite(s.bfr.mean):
            ident.append(s.bfr.mean)

    def key(label: str) -> tuple[int, float, float, str]:
        track, ident = by[label]
        return (0 if track else 1, -float(np.mean(track)) if track else 0.0,
                -float(np.mean(ident)) if ident else 0.0, label)

    return sorted(by, key=key)


def mean_over_arms(scores: Sequence[MethodScores], label: str, what: str) -> tuple[float, int]:
    """The mean over arms of a method's score ``what`` (``tracking``, ``bfr``, ``nmse``) and how many arms have one."""
    values = [getattr(s, what).mean for s in scores if s.label == label and math.isfinite(getattr(s, what).mean)]
    return (float(np.mean(values)) if values else math.nan), len(values)
