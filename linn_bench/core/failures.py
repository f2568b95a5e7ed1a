"""Metrics that could not be computed: how ``result.json`` records them and how they are shown.

A metric whose simulation failed (singular learned ``Ĥ``, a non-finite state, a blow-up) has no
value: ``result.json`` stores ``null`` for it and, under ``metrics["failures"][<metric>]``, when and
why it failed::

    "bfr_qd_sim": null,
    "failures": {"bfr_qd_sim": {"at_s": 3.58, "reason": "forward model failed: learned H is singular at q = [...]"}}

``at_s`` is the simulation time at which the failing step *starts*: the last time for which the
simulated state exists (its recorded ``/simulation`` sample is the last finite one). Every view of a
failure (run summary, figures, leaderboard, CSV) goes through :func:`describe`, so one failure reads
the same, with the same time, everywhere: ``failed at 3.58 s (singular Ĥ)``.

Result files written before this convention hold a 0 for a failed simulation and the failure in
``sim_failed_at_s`` / ``sim_failure``; :func:`metric_failures` reads those too.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

FAILURES_KEY = "failures"
# metrics that an older result file marks as failed through sim_failed_at_s / sim_failure
_LEGACY_SIM_METRICS = ("bfr_q_sim", "bfr_qd_sim")


@dataclasses.dataclass(frozen=True)
class Failure:
    """Why a metric has no value.

    Attributes:
        at_s: simulation time (s) at which the failing step starts, or None when unknown.
        reason: the full reason, as recorded.
    """

    at_s: float | None
    reason: str

    @property
    def short(self) -> str:
        """The reason in a few words (see :func:`short_reason`)."""
        return short_reason(self.reason)

    def describe(self) -> str:
        """``failed at 3.58 s (singular Ĥ)``."""
        return describe(self)

    def as_json(self) -> dict[str, Any]:
        """The ``result.json`` form."""
        return {"at_s": self.at_s, "reason": self.reason}


def short_reason(reason: str | None) -> str:
    """A failure reason in a few words: ``singular Ĥ``, ``non-finite state``, ``state beyond 1e+04``."""
    text = (reason or "").strip()
    low = text.lower()
    if "singular" in low:
        return "singular Ĥ"
    if "not finite" in low or "non-finite" in low or "nan" in low.split():
        return "non-finite state"
    bound = re.search(r"\|x\|\s*<=\s*([0-9.eE+-]+)", text)
    if bound:
        return f"state beyond {float(bound.group(1)):.0e}"
    text = re.sub(r"^forward model failed:\s*", "", text)
    return text if len(text) <= 40 else text[:39] + "…"


def format_time(at_s: float | None) -> str:
    """Seconds with two decimals (the control period is 10 ms or shorter), or ``?``."""
    return "?" if at_s is None else f"{at_s:.2f} s"


def describe(failure: Failure) -> str:
    """``failed at 3.58 s (singular Ĥ)`` — the one wording of a failure."""
    when = "" if failure.at_s is None else f" at {format_time(failure.at_s)}"
    return f"failed{when} ({failure.short})"


def describe_many(failures: Sequence[Failure], total: int) -> str:
    """Several runs' failures of one metric: ``failed in 3/3 seeds at 0.13–3.58 s: singular Ĥ``.

    A single failure among a single run reads as :func:`describe`.
    """
    if not failures:
        return ""
    if total == 1 and len(failures) == 1:
        return describe(failures[0])
    reasons = sorted({f.short for f in failures})
    times = sorted(f.at_s for f in failures if f.at_s is not None)
    when = ""
    if times:
        when = f" at {times[0]:.2f} s" if times[0] == times[-1] else f" at {times[0]:.2f}–{times[-1]:.2f} s"
    return f"failed in {len(failures)}/{total} seeds{when}: {', '.join(reasons)}"


def metric_failures(result: Mapping[str, Any]) -> dict[str, Failure]:
    """Metric name → :class:`Failure` for every metric of ``result`` that could not be computed."""
    metrics = result.get("metrics") or {}
    out: dict[str, Failure] = {}
    for key, value in (metrics.get(FAILURES_KEY) or {}).items():
        if isinstance(value, Mapping):
            at = value.get("at_s")
            out[str(key)] = Failure(None if at is None else float(at), str(value.get("reason") or "unknown"))
    legacy_at = metrics.get("sim_failed_at_s")
    if legacy_at is not None:
        failure = Failure(float(legacy_at), str(metrics.get("sim_failure") or "simulation failed"))
        for key in _LEGACY_SIM_METRICS:
            if key in metrics:
                out.setdefault(key, failure)
    return out


def first_failure(t: np.ndarray, x_hat: np.ndarray, reason: str) -> Failure | None:
    """The failure of a simulated series whose rows become non-finite, or None when all are finite.

    Args:
        t: (T,) start time of each sample's step (row ``i`` of ``x_hat`` is the state at its end).
        x_hat: (T, n) simulated states.
        reason: what made it fail.
    """
    bad = ~np.all(np.isfinite(np.asarray(x_hat, dtype=float).reshape(len(t), -1)), axis=1)
    if not bad.any():
        return None
    return Failure(round(float(t[int(np.argmax(bad))]), 6), reason)
