"""What the report's claims, tables and figures read: :class:`Ctx`, the plan and its results in one place."""

from __future__ import annotations

import numpy as np

from linn_bench.reproduction.plan import Plan, default_period_of, period_name
from linn_bench.reproduction.results import Results, diverged_text, heldout, metric, msr


class Ctx:
    """The results, the plan, the refits and the held-out scores, with lookups by variant prefix.

    A lookup's ``prefix`` (``paper``, ``refit``, ``warm``, ...) is completed with a control period:
    the method's default period unless ``period`` is given.

    Args:
        plan: the plan.
        res: the results.
        refits: the refits (see :func:`linn_bench.reproduction.stages.refit_stage`).
        heldout: the held-out scores (see :func:`linn_bench.reproduction.stages.heldout_scores`).
        horizons: the simulated BFR against the horizon (see :func:`linn_bench.reproduction.horizons.horizon_scan`).
    """

    def __init__(self, plan: Plan, res: Results, refits: list[dict], heldout: dict, horizons: dict | None = None):
        self.plan, self.res, self.refits, self.heldout_scores = plan, res, refits, heldout
        self.horizons = horizons or {}

    def period(self, task: str, method: str) -> float | None:
        """The method's default control period (one of the plan's)."""
        return default_period_of(task, method, self.plan.periods)

    def v(self, prefix: str, task: str, method: str, period: float | None = None) -> str:
        """The variant name: ``prefix-<period>``."""
        p = self.period(task, method) if period is None else period
        return f"{prefix}-{period_name(p)}"

    def get(self, prefix: str, task: str, method: str, period: float | None = None) -> dict[int, dict]:
        """The results by seed."""
        return self.res.get(self.v(prefix, task, method, period), task, method)

    def m(self, prefix: str, task: str, method: str, key: str, period: float | None = None,
          ok_only: bool = True) -> np.ndarray:
        """One metric over the seeds (see :func:`linn_bench.reproduction.results.metric`)."""
        return metric(self.get(prefix, task, method, period), key, ok_only=ok_only)

    def f(self, prefix: str, task: str, method: str, key: str, period: float | None = None, ok_only: bool = True,
          fmt: str = ".3g", cols: slice | None = None) -> str:
        """One metric over the seeds as text (joints ``cols``), marked where machine-dependent (see
        :func:`linn_bench.reproduction.results.msr`)."""
        return msr(self.get(prefix, task, method, period), key, fmt, ok_only, cols=cols)

    def cmd(self, prefix: str, task: str, method: str, period: float | None = None) -> str:
        """The command line of the runs."""
        return self.res.command(self.v(prefix, task, method, period), task, method)

    def div(self, prefix: str, task: str, method: str, period: float | None = None) -> str:
        """How many of the runs diverged (see :func:`linn_bench.reproduction.results.diverged_text`)."""
        return diverged_text(self.get(prefix, task, method, period))

    def all_ok(self, prefix: str, task: str, method: str, period: float | None = None) -> bool:
        """Whether there are runs and every one tracked to the end."""
        d = self.get(prefix, task, method, period)
        return bool(d) and all(r.get("status") == "ok" for r in d.values())

    def ho(self, variant: str, method: str, key: str) -> np.ndarray:
        """One held-out score of three_joint runs over the seeds (``variant``: the full variant name)."""
        return heldout(self.heldout_scores, variant, method, key)

    def pn(self, period: float | None) -> str:
        """A control period in the report's words: ``10 ms``, ``1 ms`` or ``the task default``."""
        return "10 ms" if period == 0.01 else "1 ms" if period == 0.001 else "the task default"
