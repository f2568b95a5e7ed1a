"""The leaderboard: every run's ``result.json`` aggregated into one row per task × method × configuration.

Reads ``<results_dir>/runs/<task>/<method>/<config hash or name>/seed<k>/result.json`` (and result
files of the earlier layout, ``runs/<task>/<method>/seed<k>/result.json``, whose configuration hash
is computed from the configuration they store) and writes ``LEADERBOARD.md`` (for people) and
``leaderboard.csv`` (for scripts) into ``results_dir``.

Runs are grouped by task, method and configuration hash: different configurations are never
averaged. The default view shows, for each task × method, only the runs of its default configuration
(the hash of ``config.resolve(task, method)`` with no overrides) and names the hashes it used;
``every=True`` (``leaderboard --all``) shows every configuration, ``config=HASH`` (``--config``) one.
A result file that cannot be read or is not a result is skipped with a one-line warning on stderr.
Methods that ignore the seed (``Method.seed_independent``: pd, oracle, slotine-li) show the one value their runs
share instead of a spread over seeds.
Each cell is the mean ± sample standard deviation (ddof = 1) over the seeds that did not diverge;
a diverged run is counted but its metrics are left out. Per-joint metrics are shown joint by joint.
A metric that is null in a result (e.g. ``pd`` has no model, so no BFR) is left out of that cell's
mean, and a cell with no value at all shows "—". A metric that could not be computed (its
simulation failed; :mod:`linn_bench.core.failures`) is never averaged as a number: the cell says so
(``failed at 3.58 s (singular Ĥ)``, or ``failed in 2/3 seeds at 0.52–1.32 s: singular Ĥ`` beside
the other seeds' mean), and the CSV has a ``<metric>_status`` column (``ok``, ``n/a``, ``failed``,
``partly failed``), ``<metric>_n_failed`` and ``<metric>_failure`` with the words of the Markdown cell.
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

from baselines import explanations
from linn_bench.core import paths
from linn_bench.core.checks import is_num as _is_num
from linn_bench.core.errors import UsageError
from linn_bench.core.failures import Failure, describe_many, metric_failures
from linn_bench.core.fileio import package_versions, write_bytes_atomically
from linn_bench.core.text import DASH, warn
from linn_bench.core.text import fmt_number as _fmt
from linn_bench.experiment import config
from linn_bench.methods.registry import METHODS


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
    Column("test_tau_mse", "τ MSE, offline test ((N m)²)", "identification", "test_tau_mse", True),
    Column("test_tau_nmse", "τ nMSE, offline test (MSE / Var τ)", "identification", "test_tau_nmse", True),
    Column("train_s", "train (s)", "timing", "train_s", False),
    Column("control_step_us_median", "control (µs/step, median)", "timing", "control_step_us_median", False),
)


@dataclasses.dataclass
class Row:
    """One task × method × configuration: its runs and the aggregate of each column.

    Attributes:
        task, method: the row's key.
        seeds: seeds of every run found (diverged included).
        diverged: how many of them diverged.
        stats: column key → per joint (or a single) ``(mean, std, n)``; NaN where nothing was left.
        config_hash: the configuration hash of every run in the row.
        names: the ``--name`` labels its runs were given, if any.
        default: True when it is the task × method's default configuration.
        seed_independent: True for a method whose runs do not depend on the seed.
        failures: column key → the failures of that metric in the runs that did not diverge.
    """

    task: str
    method: str
    seeds: list[int]
    diverged: int
    stats: dict[str, list[tuple[float, float, int]]]
    config_hash: str = ""
    names: tuple[str, ...] = ()
    default: bool = False
    seed_independent: bool = False
    failures: dict[str, list[Failure]] = dataclasses.field(default_factory=dict)

    @property
    def n_kept(self) -> int:
        """Runs whose metrics count (those that did not diverge)."""
        return len(self.seeds) - self.diverged


@dataclasses.dataclass
class Board:
    """What :func:`collect` found.

    Attributes:
        rows: the rows shown, in task, method order.
        hidden: configuration groups left out of the view (not default / not the one asked for).
        skipped: result files skipped as unreadable, with the reason.
        every, config: the view asked for.
    """

    rows: list[Row]
    hidden: list[tuple[str, str, str, int]]
    skipped: list[tuple[Path, str]]
    every: bool = False
    config: str | None = None


def check_result(result: Any) -> str:
    """What makes ``result`` unusable as a result.json, or "" when it is one."""
    if not isinstance(result, dict):
        return "not a JSON object"
    for key in ("task", "method", "status"):
        if not isinstance(result.get(key), str) or not result[key]:
            return f"{key} is not a name"
    seed = result.get("seed")
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < paths.SEED_LIMIT:
        return f"seed {seed!r} is not a whole number in [0, 2^32)"
    for section in ("metrics", "timing"):
        if not isinstance(result.get(section, {}), dict):
            return f"{section} is not an object"
    for column in COLUMNS:
        value = (result.get(column.section) or {}).get(column.name)
        items = value if isinstance(value, list) else [value]
        if column.per_joint != isinstance(value, list) and value is not None:
            return f"{column.section}.{column.name} is not {'a list' if column.per_joint else 'a number'}"
        if not all(v is None or _is_num(v) for v in items):
            return f"{column.section}.{column.name} holds something other than numbers"
    given = result.get("config_hash")
    if given is None and not isinstance(result.get("config"), dict):
        return "it has neither config_hash nor config"
    if given is not None and not isinstance(given, str):
        return "config_hash is not a string"
    return ""


def _load(path: Path) -> dict[str, Any] | None:
    """A result file, or None (with a one-line warning) when it cannot be used."""
    try:
        result = json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as err:
        warn(f"skipping {path}: cannot read it as JSON ({type(err).__name__})")
        return None
    problem = check_result(result)
    if problem:
        warn(f"skipping {path}: not a linn-bench result.json ({problem})")
        return None
    if result.get("config_hash") is None:
        try:
            result["config_hash"] = paths.config_hash(result["config"])
        except (TypeError, ValueError) as err:
            warn(f"skipping {path}: its config cannot be hashed ({err})")
            return None
    return result


def default_hash(task: str, method: str) -> str | None:
    """The configuration hash of ``task`` × ``method`` with no overrides; None if they are not registered."""
    try:
        return paths.config_hash(config.resolve(task, method, build_model=False))
    except (UsageError, KeyError):
        return None


def seed_independent(method: str) -> bool:
    """Whether the registry marks ``method`` as ignoring the seed."""
    spec = METHODS.get(method)
    return bool(spec is not None and spec.seed_independent)


def _values(result: dict[str, Any], column: Column) -> list[float] | None:
    """The column's values in one result (a list even for a scalar), None when absent or null."""
    value = (result.get(column.section) or {}).get(column.name)
    if value is None:
        return None
    items = value if isinstance(value, list) else [value]
    return [np.nan if v is None else float(v) for v in items]


def column_samples(results: Sequence[dict[str, Any]], column: Column) -> tuple[list[list[float]], list[Failure]]:
    """The column's values over ``results`` and the failures of the runs where it could not be computed.

    A failed metric contributes no value, whatever number an older result file stored for it.
    """
    samples, failures = [], []
    for result in results:
        failure = metric_failures(result).get(column.name) if column.section == "metrics" else None
        if failure is not None:
            failures.append(failure)
            continue
        values = _values(result, column)
        if values is not None:
            samples.append(values)
    return samples, failures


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
        names = list(METHODS)
    except ImportError:
        names = []
    return (names.index(method), "") if method in names else (len(names), method)


def collect(results_dir: Path, every: bool = False, config: str | None = None) -> Board:
    """Aggregate the result files under ``results_dir`` into rows of one task × method × configuration.

    Args:
        results_dir: the folder holding ``runs/``.
        every: show every configuration, not only each task × method's default.
        config: show only this configuration hash (or ``--name``).

    Raises:
        UsageError: when there is no readable result file, or none in the view asked for.
    """
    files = sorted({p for pattern in paths.RESULT_GLOBS for p in Path(results_dir).glob(pattern)})
    if not files:
        raise UsageError(
            f"no result files under {results_dir}/runs/<task>/<method>/<config>/seed<k>/result.json; "
            "run `linn-bench run TASK --method METHOD` first or pass --results-dir"
        )
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    skipped = []
    for path in files:
        result = _load(path)
        if result is None:
            skipped.append((path, "unreadable"))
            continue
        groups.setdefault((result["task"], result["method"], result["config_hash"]), []).append(result)
    if not groups:
        raise UsageError(f"none of the {len(files)} result files under {results_dir}/runs is readable")

    defaults = {key[:2]: default_hash(*key[:2]) for key in groups}
    rows, hidden = [], []
    for key in sorted(groups, key=lambda k: (k[0], _method_order(k[1]), k[2] != defaults[k[:2]], k[2])):
        task, method, chash = key
        results = groups[key]
        names = tuple(sorted({r["name"] for r in results if isinstance(r.get("name"), str)}))
        is_default = chash == defaults[(task, method)]
        shown = (chash == config or config in names) if config is not None else (every or is_default)
        if not shown:
            hidden.append((task, method, chash, len(results)))
            continue
        ok = [r for r in results if r.get("status") != "diverged"]
        stats, failed = {}, {}
        for column in COLUMNS:
            samples, failed[column.key] = column_samples(ok, column)
            stats[column.key] = _stats(samples) or ([] if column.per_joint else [(np.nan, np.nan, 0)])
        rows.append(Row(task, method, sorted(int(r["seed"]) for r in results), len(results) - len(ok), stats,
                        config_hash=chash, names=names, default=is_default,
                        seed_independent=seed_independent(method), failures=failed))
    if not rows:
        which = f"configuration {config!r}" if config is not None else "a default configuration"
        raise UsageError(f"no result files of {which} under {results_dir}/runs; "
                         "`linn-bench leaderboard --all` lists every configuration")
    return Board(rows, hidden, skipped, every, config)


def _escape(text: str) -> str:
    """A Markdown table cell's text (a ``|`` would end the cell)."""
    return text.replace("|", "\\|")


def status_of(stats: list[tuple[float, float, int]], failures: Sequence[Failure]) -> str:
    """``ok``, ``n/a`` (no value and no failure), ``failed`` (no value, some failure) or ``partly failed``."""
    has_value = bool(stats) and any(n > 0 for _, _, n in stats)
    if failures:
        return "partly failed" if has_value else "failed"
    return "ok" if has_value else "n/a"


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


def _configurations(rows: Sequence[Row], board: Board | None) -> list[str]:
    """Header lines naming the configurations shown and those left out."""
    if board is None:
        return []
    view = ("every configuration" if board.every else f"configuration {board.config}" if board.config
            else "each task × method's default configuration (`config.resolve` with no overrides)")
    used = ", ".join(f"{r.task}/{r.method} `{r.config_hash}`" for r in rows)
    lines = [f"- Configurations: {view}; rows use {used}."]
    if board.hidden:
        lines.append(f"- Not shown: {len(board.hidden)} other configuration(s) "
                     f"({sum(h[3] for h in board.hidden)} runs); `linn-bench leaderboard --all` lists them.")
    if board.skipped:
        lines.append(f"- Skipped {len(board.skipped)} unreadable result file(s).")
    if any(r.seed_independent for r in rows):
        lines.append("- Methods marked *seed-independent* (no learned model, no random draw) give the same "
                     "metrics for every seed: their metric cells are that one value, not a spread over seeds.")
    return lines


def render_markdown(rows: Sequence[Row], command: str, when: datetime.datetime, board: Board | None = None) -> str:
    """The ``LEADERBOARD.md`` text: a header saying how it was made, then the table."""
    n_runs = sum(len(r.seeds) for r in rows)
    lines = [
        "# linn-bench leaderboard",
        "",
        f"- Made by: `{command}`",
        f"- Date: {when.isoformat(timespec='seconds')}",
        f"- Machine: {machine_description()}",
        f"- From {n_runs} result file{'' if n_runs == 1 else 's'} (`runs/<task>/<method>/<config>/seed<k>/result.json`).",
        *_configurations(rows, board),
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
        "control: median wall time of the controller's work in one control step.",
        "",
    ]
    header = ["task", "method", "config", "seeds", "diverged"] + [c.title for c in COLUMNS]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("| " + " | ".join(["---"] * 3 + ["---:"] * (len(header) - 3)) + " |")
    for row in rows:
        label = row.config_hash + (f" ({', '.join(row.names)})" if row.names else "")
        seeds = f"{len(row.seeds)}, seed-independent" if row.seed_independent else str(len(row.seeds))
        cells = [row.task, row.method, label, seeds, str(row.diverged)]
        cells += [_escape(cell(row.stats[c.key], row.failures.get(c.key, ()), row.n_kept,
                               row.seed_independent and c.section == "metrics")) for c in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += worse_than_pd_notes(rows)
    return "\n".join(lines) + "\n"


def worse_than_pd_notes(rows: Sequence[Row]) -> list[str]:
    """Footnotes for every learned method that tracks some joint worse than ``pd`` on its task, with
    the explanation :data:`baselines.explanations.WORSE_THAN_PD` holds (or a note that there is none)."""
    pd = {r.task: r.stats["tracking_rmse_final"] for r in rows if r.method == "pd"}
    notes = []
    for r in rows:
        if r.method in ("pd", "oracle") or r.task not in pd:
            continue
        worse = [j + 1 for j, ((m, _, n), (p, _, k)) in enumerate(zip(r.stats["tracking_rmse_final"], pd[r.task]))
                 if n and k and m > p]
        if worse:
            why = explanations.WORSE_THAN_PD.get((r.task, r.method), "not explained yet.")
            joints = ", ".join(map(str, worse))
            notes.append(f"- **{r.method} on {r.task} tracks joint {joints} worse than pd** (final RMSE): {why}")
    return ["", "Baselines worse than no model:", ""] + notes if notes else []


def render_csv(rows: Sequence[Row]) -> str:
    """The ``leaderboard.csv`` text: one column per quantity, joint and statistic."""
    # every per-joint quantity gets as many joint columns as the widest row has joints, so that a
    # metric that failed everywhere keeps its (empty) columns
    joints = max((len(r.stats[c.key]) for r in rows for c in COLUMNS if c.per_joint), default=0)
    width = {c.key: joints if c.per_joint else 1 for c in COLUMNS}
    fields = ["task", "method", "config_hash", "names", "default", "seed_independent", "n_seeds", "n_diverged",
              "seeds"]
    for c in COLUMNS:
        fields += [f"{c.key}_status", f"{c.key}_n_failed", f"{c.key}_failure"]
        if c.per_joint:
            for j in range(1, width[c.key] + 1):
                fields += [f"{c.key}_j{j}_mean", f"{c.key}_j{j}_std", f"{c.key}_j{j}_n"]
        else:
            fields += [f"{c.key}_mean", f"{c.key}_std", f"{c.key}_n"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        record: dict[str, Any] = {"task": row.task, "method": row.method, "config_hash": row.config_hash,
                                  "names": " ".join(row.names), "default": row.default,
                                  "seed_independent": row.seed_independent, "n_seeds": len(row.seeds),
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
        writer.writerow(record)
    return buf.getvalue()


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
