"""The leaderboard as text: ``LEADERBOARD.md`` (for people) and ``leaderboard.csv`` (for scripts).

Renders the rows :func:`linn_bench.reports.board.collect` found. Each Markdown cell is the mean ±
sample standard deviation per joint (only the mean for a seed-independent method's metric, or when
one seed is left), and "—" where there is no value at all. A metric that could not be computed is
never shown as a number: the cell says so (``failed at 3.58 s (singular Ĥ)``, or ``failed in 2/3
seeds at 0.52–1.32 s: singular Ĥ`` beside the other seeds' mean), and the CSV has a
``<metric>_status`` column (``ok``, ``n/a``, ``failed``, ``partly failed``), ``<metric>_n_failed``
and ``<metric>_failure`` with the words of the Markdown cell.
"""

from __future__ import annotations

import csv
import datetime
import io
from collections.abc import Sequence
from typing import Any

import numpy as np

from linn_bench.core.failures import Failure, describe_many
from linn_bench.core.fileio import package_versions
from linn_bench.core.text import DASH
from linn_bench.core.text import fmt_number as _fmt
from linn_bench.experiment.summary import describe_machine, machine_record
from linn_bench.reports.board import COLUMNS, Board, Row, status_of
from linn_bench.reports.headline import machine_lines, render_arms, render_headline, score_definitions
from linn_bench.reports.provenance import in_words
from linn_bench.reports.scores import NONE, Estimate, MethodScores, arm_order, joint_estimates, score_rows

__all__ = ["cell", "machine_description", "render_csv", "render_joints_csv", "render_markdown"]


def _escape(text: str) -> str:
    """A Markdown table cell's text (a ``|`` would end the cell)."""
    return text.replace("|", "\\|")



def cell(stats: list[tuple[float, float, int]], failures: Sequence[Failure] = (), kept: int = 0,
         single: bool = False) -> str:
    """One Markdown cell: the numbers, and what failed (never a failure as a number).

    Args:
        stats: per joint ``(mean, std, n)`` over the runs that have a value.
        failures: the runs where the metric could not be computed.
        kept: runs that did not diverge (the denominator of ``failed in k/n seeds``).
        single: only the mean (a seed-independent method's metric).
    """
    failed = describe_many(list(failures), max(kept, len(failures))) if failures else ""
    numbers = _cell(stats, single)
    if numbers == DASH:
        return failed or DASH
    return f"{numbers} ({failed})" if failed else numbers


def _cell(stats: list[tuple[float, float, int]], single: bool = False) -> str:
    """Per-joint ``mean ± std``; only the mean when ``single`` (a seed-independent method's metric)."""
    if not stats or all(n == 0 for _, _, n in stats):
        return DASH
    parts = []
    for mean, std, n in stats:
        if n == 0:
            parts.append(DASH)
        elif n == 1 or (single and not std > 1e-9 * max(1.0, abs(mean))):
            parts.append(_fmt(mean))  # a seed-independent value shows no spread (one that varies still does)
        else:
            parts.append(f"{_fmt(mean)} ± {_fmt(std)}")
    return " / ".join(parts)


def machine_description() -> str:
    """One line naming this machine's CPU, core count, OS and the versions results depend on."""
    versions = ", ".join(f"{k} {v}" for k, v in package_versions().items())
    return f"{describe_machine(machine_record())}; {versions}"


def _configurations(rows: Sequence[Row], board: Board | None) -> list[str]:
    """Header lines naming the configurations shown and those left out."""
    if board is None:
        return []
    view = ("every configuration" if board.every else f"configuration {board.config}" if board.config
            else "the reference's default configuration of each task × method (`config.resolve` with no "
                 "overrides) and every run of yours")
    used = ", ".join(f"{r.task}/{r.label} `{r.config_hash}`" for r in rows)
    lines = [f"- Configurations: {view}; rows use {used}."]
    if board.hidden:
        lines.append(f"- Not shown: {len(board.hidden)} other configuration(s) of the reference "
                     f"({sum(h[3] for h in board.hidden)} runs); `linn-bench leaderboard --all` lists them "
                     "(in LEADERBOARD.all.md).")
    if board.skipped:
        lines.append(f"- Skipped {len(board.skipped)} unreadable result file(s).")
    if any(r.seed_independent for r in rows):
        lines.append("- Methods marked *seed-independent* (no learned model, no random draw) give the same "
                     "metrics for every seed: their metric cells are that one value, not a spread over seeds.")
    return lines


def _detail_table(rows: Sequence[Row]) -> list[str]:
    """The per-joint table of ``rows``: every column, joint by joint."""
    header = ["task", "method", "config", "seeds", "diverged"] + [c.title for c in COLUMNS]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] * 3 + ["---:"] * (len(header) - 3)) + " |"]
    for row in rows:
        label = row.config_hash + (f" ({', '.join(row.names)})" if row.names else "")
        if row.overrides:
            label += f": {in_words(row.overrides)}"
        seeds = f"{len(row.seeds)}, seed-independent" if row.seed_independent else str(len(row.seeds))
        method = row.method + (" · yours" if "· yours" in row.label else "")
        cells = [row.task, method, label, seeds, str(row.diverged)]
        cells += [_escape(cell(row.stats[c.key], row.failures.get(c.key, ()), row.n_kept,
                               row.seed_independent and c.section == "metrics")) for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _sources(rows: Sequence[Row]) -> str:
    """The header line saying how many result files of each origin the rows hold."""
    ref = sum(len(r.seeds) for r in rows if r.origin == "reference")
    yours = sum(len(r.seeds) for r in rows if r.origin != "reference")
    files = "<task>/<method>/<config>/seed<k>/result.json"
    if ref and yours:
        return (f"- From {ref + yours} result files: {ref} of the reference (`reference/runs/{files}`, the committed "
                f"runs) and {yours} of yours (`runs/{files}`; their rows are marked `· yours`, beside the "
                "reference's, with what their configuration overrides in words).")
    n = ref + yours
    where = f"`reference/runs/{files}`, the committed reference" if ref else f"`runs/{files}`"
    return f"- From {n} result file{'' if n == 1 else 's'} ({where})."


DETAIL_LEGEND = [
    "- Each cell: mean ± sample standard deviation (ddof = 1) over the seeds that did not diverge; "
    "a single value when only one seed is left. Per-joint quantities are listed joint by joint "
    "(joint 1 / joint 2 / …). "
    "Diverged runs are counted in the *diverged* column and excluded from every mean. "
    f"“{DASH}” means no value (e.g. a method without a learned model has no BFR). "
    "A metric that could not be computed is never counted as a number: “failed at 3.58 s (singular Ĥ)” "
    "gives the simulation time at which its simulation failed and why; “failed in k/n seeds at …: …” "
    "beside a mean says that the mean is over the other seeds.",
    "- tracking RMSE, final: over the last half of the episode; "
    "ε_max: largest |p − p̂| over the episode, p from the true plant; BFR q̇, one step: the final "
    "(fine-tuned) model's one-step predictions from every recorded state of the closed-loop episode "
    "under its torques; BFR q̇, windows: the final model simulated open loop under the episode's "
    "torques, restarted from the plant's state every 0.25 s (the true model scores ≥ 99 % on both; "
    "the whole-episode open-loop figure, on which it scores 0, stays in result.json as "
    "bfr_qd_openloop_episode); "
    "τ MSE / nMSE, offline test: the trained model's inverse-dynamics error on the held-out test part of its "
    "training data, per joint, raw and divided by the test torques' variance (1 = a constant predictor); "
    "control: median wall time of the controller's work in one control step. The same numbers with "
    "bootstrap intervals, one row per joint: `leaderboard_joints.csv`.",
]


def render_markdown(rows: Sequence[Row], command: str, when: datetime.datetime, board: Board | None = None,
                    scores: Sequence[MethodScores] | None = None, figure: str = "leaderboard.png") -> str:
    """The ``LEADERBOARD.md`` text: how it was made and the scores' definitions, the headline tables,
    one section per arm, then the per-joint detail of every row, arm by arm.

    Args:
        rows: the rows shown.
        command: the command line that made the table.
        when: when it was made.
        board: what :func:`linn_bench.reports.board.collect` found (for the configuration lines).
        scores: the rows' scores (:func:`linn_bench.reports.scores.score_rows`; computed from ``rows``
            when not given: a filtered view passes those computed on every row, for pd's and the oracle's
            reference).
        figure: the file name of the figure the headline links to.
    """
    scores = list(score_rows(rows) if scores is None else scores)
    lines = [
        "# linn-bench leaderboard",
        "",
        f"- Made by: `{command}`",
        f"- Date: {when.isoformat(timespec='seconds')}",
        _sources(rows),
        *machine_lines(scores),
        *score_definitions(),
        "",
    ]
    lines += [line.replace("(leaderboard.png)", f"({figure})") for line in render_headline(scores)]
    lines += render_arms(scores, rows)
    lines += ["## Per-joint detail", "", *_configurations(rows, board), *DETAIL_LEGEND, ""]
    for arm in arm_order(r.task for r in rows):
        lines += [f"### {arm}", "", *_detail_table([r for r in rows if r.task == arm]), ""]
    return "\n".join(lines).rstrip("\n") + "\n"


#: The scores' columns in ``leaderboard.csv`` (prefix → :class:`MethodScores` attribute).
SCORE_COLUMNS = (("tracking_score", "tracking"), ("rmse_joint_geomean", "rmse"),
                 ("bfr_qd_onestep_final_joint_mean", "bfr"), ("test_tau_nmse_joint_mean", "nmse"))


def _num(x: float) -> str:
    return repr(float(x)) if np.isfinite(x) else ""


def _estimate_fields(prefix: str, e: Estimate) -> dict[str, Any]:
    """``<prefix>_mean``, ``_lo``, ``_hi`` (the bootstrap interval; empty without a spread) and ``_n``."""
    spread = e.has_interval
    return {f"{prefix}_mean": _num(e.mean), f"{prefix}_lo": _num(e.lo) if spread else "",
            f"{prefix}_hi": _num(e.hi) if spread else "", f"{prefix}_n": e.n}


def render_csv(rows: Sequence[Row], scores: Sequence[MethodScores] | None = None) -> str:
    """The ``leaderboard.csv`` text: one row per task × method × configuration, one column per quantity,
    joint and statistic, then the scores (``tracking_score_mean``, ``_lo``, ``_hi``, ``_n``,
    ``tracking_score_n_diverged``, and the same for the joint-aggregated RMSE, BFR and nMSE).

    Args:
        rows: the rows.
        scores: their scores, in the same order (computed from ``rows`` when not given).
    """
    scores = list(score_rows(rows) if scores is None else scores)
    # every per-joint quantity gets as many joint columns as the widest row has joints, so that a
    # metric that failed everywhere keeps its (empty) columns
    joints = max((len(r.stats[c.key]) for r in rows for c in COLUMNS if c.per_joint), default=0)
    width = {c.key: joints if c.per_joint else 1 for c in COLUMNS}
    fields = ["task", "method", "config_hash", "names", "default", "origin", "overrides", "machine",
              "seed_independent", "n_seeds", "n_diverged", "seeds"]
    for c in COLUMNS:
        fields += [f"{c.key}_status", f"{c.key}_n_failed", f"{c.key}_failure"]
        if c.per_joint:
            for j in range(1, width[c.key] + 1):
                fields += [f"{c.key}_j{j}_mean", f"{c.key}_j{j}_std", f"{c.key}_j{j}_n"]
        else:
            fields += [f"{c.key}_mean", f"{c.key}_std", f"{c.key}_n"]
    for prefix, _ in SCORE_COLUMNS:
        fields += [f"{prefix}_{stat}" for stat in ("mean", "lo", "hi", "n")]
    fields.append("tracking_score_n_diverged")
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row, score in zip(rows, scores):
        record: dict[str, Any] = {"task": row.task, "method": row.method, "config_hash": row.config_hash,
                                  "names": " ".join(row.names), "default": row.default, "origin": row.origin,
                                  "overrides": in_words(row.overrides) if row.overrides else "",
                                  "machine": " | ".join(row.machines), "seed_independent": row.seed_independent, "n_seeds": len(row.seeds),
                                  "n_diverged": row.diverged, "seeds": " ".join(map(str, row.seeds))}
        record.update({f: 0 for f in fields if f.endswith("_n")})
        for c in COLUMNS:
            failures = row.failures.get(c.key, [])
            record[f"{c.key}_status"] = status_of(row.stats[c.key], failures)
            record[f"{c.key}_n_failed"] = len(failures)
            record[f"{c.key}_failure"] = describe_many(failures, max(row.n_kept, len(failures))) if failures else ""
            for j, (mean, std, n) in enumerate(row.stats[c.key], start=1):
                prefix = f"{c.key}_j{j}" if c.per_joint else c.key
                record[f"{prefix}_mean"] = repr(mean) if np.isfinite(mean) else ""
                record[f"{prefix}_std"] = repr(std) if np.isfinite(std) else ""
                record[f"{prefix}_n"] = n
        for prefix, attr in SCORE_COLUMNS:
            record.update(_estimate_fields(prefix, getattr(score, attr)))
        record["tracking_score_n_diverged"] = score.tracking.diverged
        writer.writerow(record)
    return buf.getvalue()


def render_joints_csv(rows: Sequence[Row]) -> str:
    """The ``leaderboard_joints.csv`` text: one row per task × method × configuration × joint.

    For each per-joint quantity: its status (as in ``leaderboard.csv``), the seeds with a value
    (``<metric>_n``), their mean and its bootstrap interval (``_lo``, ``_hi``; empty for one seed or a
    seed-independent method, see :mod:`linn_bench.reports.scores`).
    """
    per_joint = [c for c in COLUMNS if c.per_joint]
    fields = ["task", "method", "config_hash", "default", "origin", "seed_independent", "n_seeds", "n_diverged",
              "joint"]
    for c in per_joint:
        fields += [f"{c.key}_status", f"{c.key}_mean", f"{c.key}_lo", f"{c.key}_hi", f"{c.key}_n"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        estimates = {c.key: joint_estimates(row, c.key, row.seed_independent and c.section == "metrics")
                     for c in per_joint}
        joints = max((len(row.stats[c.key]) for c in per_joint), default=0)
        for j in range(joints):
            record: dict[str, Any] = {"task": row.task, "method": row.method, "config_hash": row.config_hash,
                                      "default": row.default, "origin": row.origin,
                                      "seed_independent": row.seed_independent,
                                      "n_seeds": len(row.seeds), "n_diverged": row.diverged, "joint": j + 1}
            for c in per_joint:
                record[f"{c.key}_status"] = status_of(row.stats[c.key], row.failures.get(c.key, []))
                e = estimates[c.key][j] if j < len(estimates[c.key]) else NONE
                record.update(_estimate_fields(c.key, e))
            writer.writerow(record)
    return buf.getvalue()
