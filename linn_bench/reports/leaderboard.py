"""The leaderboard: every run's ``result.json`` aggregated and written as ``LEADERBOARD.md`` and ``leaderboard.csv``.

:func:`write_leaderboard` collects the rows (:mod:`linn_bench.reports.board`: grouping by task ×
method × configuration and the statistics over seeds) and writes them, rendered
(:mod:`linn_bench.reports.render`), into ``results_dir``. A filtered view never replaces the main
table: ``--all`` writes ``LEADERBOARD.all.md`` and ``leaderboard.all.csv``, ``--config HASH``
``LEADERBOARD.config-HASH.md`` and ``leaderboard.config-HASH.csv``, beside it.
"""

from __future__ import annotations

import datetime
import re
from pathlib import Path

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.reports.board import collect
from linn_bench.reports.render import render_csv, render_markdown


def view_suffix(every: bool = False, config: str | None = None) -> str:
    """What a view adds to the file names: ``""`` (the main table), ``".all"`` or ``".config-<HASH>"``
    (the hash or run name, characters unfit for a file name replaced by ``_``)."""
    if config is not None:
        return ".config-" + re.sub(r"[^A-Za-z0-9_.-]", "_", config)
    return ".all" if every else ""


def write_leaderboard(results_dir: Path, command: str, every: bool = False,
                      config: str | None = None) -> tuple[Path, Path]:
    """Write ``LEADERBOARD.md`` and ``leaderboard.csv`` into ``results_dir`` (atomically); a filtered
    view under its own names (:func:`view_suffix`), so it never replaces the main table.

    Args:
        results_dir: the folder holding ``runs/``.
        command: the command line that made the table, quoted in its header.
        every, config: the view (see :func:`collect`).

    Returns:
        The paths of the Markdown and the CSV file.

    Raises:
        UsageError: when there is no readable result file in the view.
    """
    results_dir = Path(results_dir)
    if results_dir.exists() and not results_dir.is_dir():
        raise UsageError(f"{results_dir} is a file, but --results-dir needs a directory")
    board = collect(results_dir, every=every, config=config)
    rows = board.rows
    when = datetime.datetime.now(datetime.timezone.utc)
    suffix = view_suffix(every, config)
    md_path, csv_path = results_dir / f"LEADERBOARD{suffix}.md", results_dir / f"leaderboard{suffix}.csv"
    md, table = render_markdown(rows, command, when, board), render_csv(rows)
    write_bytes_atomically(md_path, md.encode())
    write_bytes_atomically(csv_path, table.encode())
    return md_path, csv_path
