"""Why a baseline tracks worse than ``pd`` (no model at all), for the leaderboard's footnotes.

Keys are ``(task, method)``; :func:`linn_bench.leaderboard.worse_than_pd_notes` prints the text under
the table for every row whose final tracking RMSE exceeds ``pd``'s on some joint. Each text names the
cause and the measurement behind it (details in the README, "Baselines in the loop").
"""

from __future__ import annotations

WORSE_THAN_PD: dict[tuple[str, str], str] = {}
