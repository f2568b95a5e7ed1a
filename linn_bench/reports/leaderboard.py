"""The leaderboard: every run's ``result.json`` aggregated and written as ``LEADERBOARD.md`` and ``leaderboard.csv``.

:func:`write_leaderboard` collects the rows (:mod:`linn_bench.reports.board`: grouping by task ×
method × configuration and the statistics over seeds) and writes them, rendered
(:mod:`linn_bench.reports.render`), into ``results_dir``.
"""

from __future__ import annotations

import datetime
from pathlib import Path

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.reports.board import collect
from linn_bench.reports.render import render_csv, render_markdown


def write_leaderboard(results_dir: Path, command: str, every: bool = False,
                      config: str | None = None) -> tuple[Path, Path]:
    """Write ``LEADERBOARD.md`` and ``leaderboard.csv`` into ``results_dir`` (atomically).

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
    md_path, csv_path = results_dir / "LEADERBOARD.md", results_dir / "leaderboard.csv"
    md, table = render_markdown(rows, command, when, board), render_csv(rows)
    write_bytes_atomically(md_path, md.encode())
    write_bytes_atomically(csv_path, table.encode())
    return md_path, csv_path
