"""The leaderboard: every run's ``result.json`` aggregated and written as ``LEADERBOARD.md``, ``leaderboard.csv``,
``leaderboard_joints.csv`` and ``leaderboard.png``.

The main files are the reference's leaderboard (committed with the reference runs). Once the
results directory holds runs of yours beside the reference, the view that shows both is written as
``LEADERBOARD.yours.md`` (and ``leaderboard.yours.csv``, …), so a run of yours never rewrites the
reference's files either; ``--reference`` shows the reference alone, under the main names.

:func:`write_leaderboard` collects the rows (:mod:`linn_bench.reports.board`: grouping by task ×
method × configuration and the statistics over seeds), scores them (:mod:`linn_bench.reports.scores`)
and writes them, rendered (:mod:`linn_bench.reports.render`, :mod:`linn_bench.reports.figure`), into
``results_dir``. A filtered view never replaces the main files: ``--all`` writes ``LEADERBOARD.all.md``
(and ``leaderboard.all.csv``, ``leaderboard_joints.all.csv``, ``leaderboard.all.png``), ``--config HASH``
``LEADERBOARD.config-HASH.md``, ``--arm NAME`` ``LEADERBOARD.arm-NAME.md``, ``--method NAME``
``LEADERBOARD.method-NAME.md`` (and their CSV and PNG files), beside them; the suffixes combine
(``LEADERBOARD.all.arm-panda.md``).
"""

from __future__ import annotations

import dataclasses
import datetime
import re
from pathlib import Path

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.reports.board import Board, collect, row_label
from linn_bench.reports.figure import render_png
from linn_bench.reports.render import render_csv, render_joints_csv, render_markdown
from linn_bench.reports.scores import score_rows


@dataclasses.dataclass(frozen=True)
class Outputs:
    """The files one view writes.

    Attributes:
        md, csv, joints, png: ``LEADERBOARD<view>.md``, ``leaderboard<view>.csv``,
            ``leaderboard_joints<view>.csv`` and ``leaderboard<view>.png``.
    """

    md: Path
    csv: Path
    joints: Path
    png: Path


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def view_suffix(every: bool = False, config: str | None = None, arm: str | None = None,
                method: str | None = None, yours: bool = False) -> str:
    """What a view adds to the file names: ``".yours"`` when it shows runs of yours beside the reference,
    then ``""`` (the main table), ``".all"`` or ``".config-<HASH>"``, then ``".arm-<NAME>"`` and
    ``".method-<NAME>"`` (characters unfit for a file name replaced by ``_``)."""
    suffix = ".yours" if yours else ""
    suffix += ".config-" + _safe(config) if config is not None else ".all" if every else ""
    if arm is not None:
        suffix += ".arm-" + _safe(arm)
    if method is not None:
        suffix += ".method-" + _safe(method)
    return suffix


def outputs(results_dir: Path, suffix: str = "") -> Outputs:
    """The paths a view of ``suffix`` (:func:`view_suffix`) writes in ``results_dir``."""
    d = Path(results_dir)
    return Outputs(d / f"LEADERBOARD{suffix}.md", d / f"leaderboard{suffix}.csv",
                   d / f"leaderboard_joints{suffix}.csv", d / f"leaderboard{suffix}.png")


def _pick(found: list[str], wanted: str | None, what: str) -> None:
    if wanted is not None and wanted not in found:
        raise UsageError(f"no {what} {wanted!r} on the leaderboard; it has {', '.join(sorted(set(found)))}")


def write_leaderboard(results_dir: Path, command: str, every: bool = False, config: str | None = None,
                      arm: str | None = None, method: str | None = None, reference: bool = False) -> tuple[Path, Path]:
    """Write ``LEADERBOARD.md``, ``leaderboard.csv``, ``leaderboard_joints.csv`` and ``leaderboard.png`` into
    ``results_dir`` (atomically); a filtered view, or one with runs of yours beside the reference, under
    its own names (:func:`view_suffix`), so it never replaces the main files.

    Args:
        results_dir: the folder holding ``runs/`` (yours) and ``reference/runs/`` (the reference).
        command: the command line that made the table, quoted in its header.
        every, config: the configurations shown (see :func:`collect`).
        arm, method: show only this arm (task) or method. The tracking scores are still computed
            against the arm's pd and oracle rows when those are filtered out.
        reference: show only the reference's runs.

    Returns:
        The paths of the Markdown and the CSV file (:func:`outputs` gives all four).

    Raises:
        UsageError: when there is no readable result file in the view, or no row of ``arm`` / ``method``.
    """
    results_dir = Path(results_dir)
    if results_dir.exists() and not results_dir.is_dir():
        raise UsageError(f"{results_dir} is a file, but --results-dir needs a directory")
    board = collect(results_dir, every=every, config=config)
    if reference:
        board = only_reference(board, results_dir)
    _pick([r.task for r in board.rows], arm, "arm")
    _pick([r.method for r in board.rows], method, "method")
    scored = list(zip(board.rows, score_rows(board.rows)))  # pd and the oracle of every arm are the reference
    kept = [(r, s) for r, s in scored if (arm is None or r.task == arm) and (method is None or r.method == method)]
    if not kept:
        raise UsageError(f"no row of method {method!r} on arm {arm!r}")
    rows, scores = [r for r, _ in kept], [s for _, s in kept]
    when = datetime.datetime.now(datetime.timezone.utc)
    out = outputs(results_dir, view_suffix(every, config, arm, method, yours=board.mixed))
    write_bytes_atomically(out.md, render_markdown(rows, command, when, board, scores, out.png.name).encode())
    write_bytes_atomically(out.csv, render_csv(rows, scores).encode())
    write_bytes_atomically(out.joints, render_joints_csv(rows).encode())
    write_bytes_atomically(out.png, render_png([s for s in scores if s.default] or scores))
    return out.md, out.csv


def only_reference(board: Board, results_dir: Path) -> Board:
    """``board`` without the rows of yours (``leaderboard --reference``).

    Raises:
        UsageError: when no row is the reference's.
    """
    rows = [r for r in board.rows if r.origin == "reference"]
    if not rows:
        raise UsageError(f"--reference: no reference runs in the view under {results_dir}/reference/runs/")
    for r in rows:  # the labels were made beside your rows
        r.label = row_label(r.method, r.default, r.config_hash, r.names, r.origin, mixed=False)
    return dataclasses.replace(board, rows=rows, files={"reference": board.files.get("reference", 0)})
