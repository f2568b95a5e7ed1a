"""The leaderboard: every run's ``result.json`` aggregated into one row per task × method.

Reads ``<results_dir>/runs/<task>/<method>/seed<k>/result.json`` (DESIGN §6) and writes
``LEADERBOARD.md`` (for people) and ``leaderboard.csv`` (for scripts) into ``results_dir``.
Each cell is the mean ± sample standard deviation (ddof = 1) over the seeds that did not diverge;
a diverged run is counted but its metrics are left out. Per-joint metrics are shown joint by joint.
A metric that is null in a result (e.g. ``pd`` has no model, so no BFR) is left out of that cell's
mean, and a cell with no value at all shows "—".
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import io
import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.errors import UsageError
from linn_bench.recording import package_versions, write_bytes_atomically

DASH = "—"


@dataclasses.dataclass(frozen=True)
class Column:
    """One leaderboard quantity.

    Attributes:
        key: the CSV column prefix.
        title: the Markdown header.
        section: where it lives in result.json (``"metrics"`` or ``"timing"``).
        name: its key in that section.
        per_joint: True for a list with one value per joint.
    """

    key: str
    title: str
    section: str
    name: str
    per_joint: bool


COLUMNS = (
    Column("tracking_rmse_final", "tracking RMSE, final (rad)", "metrics", "tracking_rmse_final", True),
    Column("eps_max", "ε_max (N m)", "metrics", "eps_max", True),
    Column("bfr_qd_onestep_final", "BFR q̇, one step, final model (%)", "metrics", "bfr_qd_onestep_final", True),
    Column("bfr_qd_window", "BFR q̇, 0.25 s windows, final model (%)", "metrics", "bfr_qd_window", True),
    Column("train_s", "train (s)", "timing", "train_s", False),
    Column("control_step_us_median", "control (µs/step, median)", "timing", "control_step_us_median", False),
)


@dataclasses.dataclass
class Row:
    """One task × method: its runs and the aggregate of each column.

    Attributes:
        task, method: the row's key.
        seeds: seeds of every run found (diverged included).
        diverged: how many of them diverged.
        stats: column key → per joint (or a single) ``(mean, std, n)``; NaN where nothing was left.
    """

    task: str
    method: str
    seeds: list[int]
    diverged: int
    stats: dict[str, list[tuple[float, float, int]]]


def _load(path: Path) -> dict[str, Any]:
    try:
        result = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise UsageError(f"cannot read {path}: {err}") from err
    if not isinstance(result, dict) or "status" not in result:
        raise UsageError(f"{path} is not a linn-bench result.json (it needs task, method, seed, status)")
    return result


def _values(result: dict[str, Any], column: Column) -> list[float] | None:
    """The column's values in one result (a list even for a scalar), None when absent or null."""
    value = (result.get(column.section) or {}).get(column.name)
    if value is None:
        return None
    items = value if isinstance(value, list) else [value]
    return [np.nan if v is None else float(v) for v in items]


def _stats(samples: list[list[float]]) -> list[tuple[float, float, int]]:
    """Per-position mean, sample std (NaN for one value) and count, ignoring NaN."""
    if not samples:
        return []
    width = max(len(s) for s in samples)
    table = np.full((len(samples), width), np.nan)
    for i, s in enumerate(samples):
        table[i, : len(s)] = s
    out = []
    for col in table.T:
        finite = col[~np.isnan(col)]
        n = int(finite.size)
        mean = float(finite.mean()) if n else np.nan
        std = float(finite.std(ddof=1)) if n > 1 else np.nan
        out.append((mean, std, n))
    return out


def _method_order(method: str) -> tuple[int, str]:
    try:
        from linn_bench.methods import METHODS

        names = list(METHODS)
    except ImportError:
        names = []
    return (names.index(method), "") if method in names else (len(names), method)


def collect(results_dir: Path) -> list[Row]:
    """Aggregate every ``runs/<task>/<method>/seed<k>/result.json`` under ``results_dir``.

    Raises:
        UsageError: when there is no result file, or one cannot be read.
    """
    files = sorted(Path(results_dir).glob("runs/*/*/seed*/result.json"))
    if not files:
        raise UsageError(
            f"no result files under {results_dir}/runs/<task>/<method>/seed<k>/result.json; "
            "run `linn-bench run TASK --method METHOD` first or pass --results-dir"
        )
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for path in files:
        result = _load(path)
        task = str(result.get("task") or path.parts[-4])
        method = str(result.get("method") or path.parts[-3])
        groups.setdefault((task, method), []).append(result)

    rows = []
    for (task, method) in sorted(groups, key=lambda key: (key[0], _method_order(key[1]))):
        results = groups[(task, method)]
        ok = [r for r in results if r.get("status") != "diverged"]
        stats = {}
        for column in COLUMNS:
            samples = [v for v in (_values(r, column) for r in ok) if v is not None]
            stats[column.key] = _stats(samples) or ([] if column.per_joint else [(np.nan, np.nan, 0)])
        rows.append(Row(task, method, sorted(int(r.get("seed", -1)) for r in results),
                        len(results) - len(ok), stats))
    return rows


def _fmt(x: float) -> str:
    return DASH if not np.isfinite(x) else f"{x:.4g}"


def _cell(stats: list[tuple[float, float, int]]) -> str:
    if not stats or all(n == 0 for _, _, n in stats):
        return DASH
    parts = []
    for mean, std, n in stats:
        if n == 0:
            parts.append(DASH)
        elif n == 1:
            parts.append(_fmt(mean))
        else:
            parts.append(f"{_fmt(mean)} ± {_fmt(std)}")
    return " / ".join(parts)


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_description() -> str:
    """One line naming the CPU, core count, OS and the versions results depend on."""
    versions = ", ".join(f"{k} {v}" for k, v in package_versions().items())
    return f"{_cpu_model()}, {os.cpu_count()} cores, {platform.system()} {platform.release()}; {versions}"


def render_markdown(rows: Sequence[Row], command: str, when: datetime.datetime) -> str:
    """The ``LEADERBOARD.md`` text: a header saying how it was made, then the table."""
    n_runs = sum(len(r.seeds) for r in rows)
    lines = [
        "# linn-bench leaderboard",
        "",
        f"- Made by: `{command}`",
        f"- Date: {when.isoformat(timespec='seconds')}",
        f"- Machine: {machine_description()}",
        f"- From {n_runs} result files (`runs/<task>/<method>/seed<k>/result.json`).",
        "- Each cell: mean ± sample standard deviation (ddof = 1) over the seeds that did not diverge; "
        "a single value when only one seed is left. Per-joint quantities are listed joint by joint "
        "(joint 1 / joint 2 / …). "
        "Diverged runs are counted in the *diverged* column and excluded from every mean. "
        f"“{DASH}” means no value (e.g. a method without a learned model has no BFR).",
        "- tracking RMSE, final: over the last half of the episode; "
        "ε_max: largest |p − p̂| over the episode, p from the true plant; BFR q̇, one step: the final "
        "(fine-tuned) model's one-step predictions from every recorded state of the closed-loop episode "
        "under its torques; BFR q̇, windows: the final model simulated open loop under the episode's "
        "torques, restarted from the plant's state every 0.25 s (the true model scores ≥ 99 % on both; "
        "the whole-episode open-loop figure, on which it scores 0, stays in result.json as "
        "bfr_qd_openloop_episode); control: median wall time of the controller's work in one control step.",
        "",
    ]
    header = ["task", "method", "seeds", "diverged"] + [c.title for c in COLUMNS]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("| " + " | ".join(["---"] * 2 + ["---:"] * (len(header) - 2)) + " |")
    for row in rows:
        cells = [row.task, row.method, str(len(row.seeds)), str(row.diverged)]
        cells += [_cell(row.stats[c.key]) for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def render_csv(rows: Sequence[Row]) -> str:
    """The ``leaderboard.csv`` text: one column per quantity, joint and statistic."""
    width = {c.key: max((len(r.stats[c.key]) for r in rows), default=0) for c in COLUMNS}
    fields = ["task", "method", "n_seeds", "n_diverged", "seeds"]
    for c in COLUMNS:
        if c.per_joint:
            for j in range(1, width[c.key] + 1):
                fields += [f"{c.key}_j{j}_mean", f"{c.key}_j{j}_std", f"{c.key}_j{j}_n"]
        else:
            fields += [f"{c.key}_mean", f"{c.key}_std", f"{c.key}_n"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        record: dict[str, Any] = {"task": row.task, "method": row.method, "n_seeds": len(row.seeds),
                                  "n_diverged": row.diverged, "seeds": " ".join(map(str, row.seeds))}
        record.update({f: 0 for f in fields if f.endswith("_n")})
        for c in COLUMNS:
            for j, (mean, std, n) in enumerate(row.stats[c.key], start=1):
                prefix = f"{c.key}_j{j}" if c.per_joint else c.key
                record[f"{prefix}_mean"] = repr(mean) if np.isfinite(mean) else ""
                record[f"{prefix}_std"] = repr(std) if np.isfinite(std) else ""
                record[f"{prefix}_n"] = n
        writer.writerow(record)
    return buf.getvalue()


def write_leaderboard(results_dir: Path, command: str) -> tuple[Path, Path]:
    """Write ``LEADERBOARD.md`` and ``leaderboard.csv`` into ``results_dir`` (atomically).

    Args:
        results_dir: the folder holding ``runs/``.
        command: the command line that made the table, quoted in its header.

    Returns:
        The paths of the Markdown and the CSV file.

    Raises:
        UsageError: when there are no result files, or one cannot be read.
    """
    results_dir = Path(results_dir)
    rows = collect(results_dir)
    when = datetime.datetime.now(datetime.timezone.utc)
    md_path, csv_path = results_dir / "LEADERBOARD.md", results_dir / "leaderboard.csv"
    md, table = render_markdown(rows, command, when), render_csv(rows)
    write_bytes_atomically(md_path, md.encode())
    write_bytes_atomically(csv_path, table.encode())
    return md_path, csv_path
