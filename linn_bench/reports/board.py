"""The leaderboard's data: every run's ``result.json`` grouped into one row per task × method ×
configuration × origin.

Reads the result files of both runs trees (:func:`linn_bench.core.paths.result_files`): the reference
(``<results_dir>/reference/runs/<task>/<method>/<config>/seed<k>/result.json``, the committed runs)
and yours (``<results_dir>/runs/…``), and result files of the earlier layout
(``runs/<task>/<method>/seed<k>/result.json``, whose configuration hash is computed from the
configuration they store). It computes each row's statistics; rendering them is
:mod:`linn_bench.reports.render`'s job.

Runs are grouped by task, method, configuration hash and origin: different configurations are never
averaged, and your runs never join (or replace) the reference's. The default view keeps the
reference's runs of each task × method's default configuration (the hash of ``config.resolve(task,
method)`` with no overrides) and every run of yours, each of your rows labelled with what its
configuration overrides, in words (:mod:`linn_bench.reports.provenance`); ``every=True``
(``leaderboard --all``) keeps every configuration, ``config=HASH`` (``--config``) one. A result file
that cannot be read or is not a result is skipped with a one-line warning on stderr. Methods that
ignore the seed (``Method.seed_independent``: pd, oracle, slotine-li) are marked so, for one value
instead of a spread over seeds.

Each statistic is the mean, sample standard deviation (ddof = 1) and count over the seeds that did
not diverge; a diverged run is counted but its metrics are left out. Per-joint metrics are kept joint
by joint. A metric that is null in a result (e.g. ``pd`` has no model, so no BFR) is left out of the
mean. A metric that could not be computed (its simulation failed; :mod:`linn_bench.core.failures`)
is never averaged as a number: its failure is kept beside the statistics (:attr:`Row.failures`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core import paths
from linn_bench.core.checks import is_num as _is_num
from linn_bench.core.errors import UsageError
from linn_bench.core.failures import Failure, metric_failures
from linn_bench.core.text import warn
from linn_bench.methods.registry import all_methods
from linn_bench.reports import provenance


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
        samples: column key → one list of values (per joint, or a single one) per run that did not
            diverge and has the metric: what the statistics and the bootstrap intervals
            (:mod:`linn_bench.reports.scores`) are computed from.
        sample_seeds: column key → the seed of each entry of ``samples`` (for paired comparisons).
        diverged_seeds: the seeds that diverged.
        origin: ``reference`` (the committed runs) or ``yours`` (:data:`linn_bench.core.paths.ORIGINS`).
        overrides: what the configuration changes against the default, in words (empty for the default).
        machines: the machine(s) its runs' timings were measured on, in words.
        label: the row's name in the tables: the method, ``· yours`` for a run of yours beside the
            reference, and its ``--name`` or configuration hash when that is not the default.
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
    samples: dict[str, list[list[float]]] = dataclasses.field(default_factory=dict)
    sample_seeds: dict[str, list[int]] = dataclasses.field(default_factory=dict)
    diverged_seeds: tuple[int, ...] = ()
    origin: str = "reference"
    overrides: tuple[str, ...] = ()
    machines: tuple[str, ...] = ()
    label: str = ""

    def __post_init__(self) -> None:
        if not self.label:
            self.label = self.method if self.default else f"{self.method} ({self.config_hash})"

    @property
    def n_kept(self) -> int:
        """Runs whose metrics count (those that did not diverge)."""
        return len(self.seeds) - self.diverged


@dataclasses.dataclass
class Board:
    """What :func:`collect` found.

    Attributes:
        rows: the rows shown, in task, method order.
        hidden: configuration groups left out of the view (not default / not the one asked for):
            task, method, configuration hash, runs, origin.
        skipped: result files skipped as unreadable, with the reason.
        every, config: the view asked for.
        files: result files read, by origin.
        reference_machine: the machine ``reference/machine.json`` names (None without one).
    """

    rows: list[Row]
    hidden: list[tuple[str, str, str, int, str]]
    skipped: list[tuple[Path, str]]
    every: bool = False
    config: str | None = None
    files: dict[str, int] = dataclasses.field(default_factory=dict)
    reference_machine: dict[str, Any] | None = None

    @property
    def mixed(self) -> bool:
        """Whether the view holds runs of yours beside the reference's."""
        return len({r.origin for r in self.rows}) > 1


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
    cfg = provenance.default_config(task, method)
    return None if cfg is None else paths.config_hash(cfg)


def seed_independent(method: str) -> bool:
    """Whether the registry marks ``method`` as ignoring the seed."""
    spec = all_methods().get(method)
    return bool(spec is not None and spec.seed_independent)


def _values(result: dict[str, Any], column: Column) -> list[float] | None:
    """The column's values in one result (a list even for a scalar), None when absent or null."""
    value = (result.get(column.section) or {}).get(column.name)
    if value is None:
        return None
    items = value if isinstance(value, list) else [value]
    return [np.nan if v is None else float(v) for v in items]


def column_samples(results: Sequence[dict[str, Any]], column: Column,
                   seeds: list[int] | None = None) -> tuple[list[list[float]], list[Failure]]:
    """The column's values over ``results`` and the failures of the runs where it could not be computed.

    A failed metric contributes no value, whatever number an older result file stored for it.
    ``seeds``, when given, receives the seed of each value list.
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
            if seeds is not None:
                seeds.append(int(result["seed"]))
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
    names = list(all_methods())  # the built-in methods first, in their order, then the plugins
    return (names.index(method), "") if method in names else (len(names), method)


def row_label(method: str, default: bool, chash: str, names: tuple[str, ...], origin: str, mixed: bool) -> str:
    """A row's name in the tables (see :attr:`Row.label`)."""
    label = method + (" · yours" if mixed and origin == "yours" else "")
    tag = ", ".join(names) if names else ("" if default else chash)
    return f"{label} ({tag})" if tag else label


def collect(results_dir: Path, every: bool = False, config: str | None = None) -> Board:
    """Aggregate the result files under ``results_dir`` (both trees) into rows of one task × method ×
    configuration × origin.

    Args:
        results_dir: the folder holding ``runs/`` (yours) and ``reference/runs/`` (the reference).
        every: show every configuration, not only the reference's defaults and your runs.
        config: show only this configuration hash (or ``--name``).

    Raises:
        UsageError: when there is no readable result file, or none in the view asked for.
    """
    files = paths.result_files(results_dir)
    if not files:
        raise UsageError(
            f"no result files under {results_dir}/runs/ or {results_dir}/reference/runs/ "
            "(<task>/<method>/<config>/seed<k>/result.json); "
            "run `linn-bench run TASK --method METHOD` first or pass --results-dir"
        )
    groups: dict[tuple[str, str, str, str], list[dict[str, Any]]] = {}
    skipped, counts = [], {}
    for path, origin in files:
        result = _load(path)
        if result is None:
            skipped.append((path, "unreadable"))
            continue
        counts[origin] = counts.get(origin, 0) + 1
        groups.setdefault((result["task"], result["method"], result["config_hash"], origin), []).append(result)
    if not groups:
        raise UsageError(f"none of the {len(files)} result files under {results_dir} is readable")

    defaults = {key[:2]: provenance.default_config(*key[:2]) for key in groups}
    default_hashes = {k: (paths.config_hash(v) if v is not None else None) for k, v in defaults.items()}
    machine = provenance.reference_machine(results_dir)
    shown_keys, hidden = [], []
    for key in sorted(groups, key=lambda k: (k[0], _method_order(k[1]), k[3] != "reference",
                                             k[2] != default_hashes[k[:2]], k[2])):
        task, method, chash, origin = key
        names = tuple(sorted({r["name"] for r in groups[key] if isinstance(r.get("name"), str)}))
        is_default = chash == default_hashes[(task, method)]
        if config is not None:
            shown = chash == config or config in names
        else:
            shown = every or is_default or origin == "yours"
        if shown:
            shown_keys.append((key, names, is_default))
        else:
            hidden.append((task, method, chash, len(groups[key]), origin))
    mixed = len({key[3] for key, _, _ in shown_keys}) > 1
    rows = []
    for (task, method, chash, origin), names, is_default in shown_keys:
        results = groups[(task, method, chash, origin)]
        ok = [r for r in results if r.get("status") != "diverged"]
        stats, failed, kept, seeds_of = {}, {}, {}, {}
        for column in COLUMNS:
            seeds_of[column.key] = []
            kept[column.key], failed[column.key] = column_samples(ok, column, seeds_of[column.key])
            stats[column.key] = _stats(kept[column.key]) or ([] if column.per_joint else [(np.nan, np.nan, 0)])
        words = () if is_default else tuple(provenance.overrides(results[0].get("config"), defaults[(task, method)]))
        machines = tuple(sorted({provenance.machine_of(r, origin, machine) for r in results}))
        rows.append(Row(task, method, sorted(int(r["seed"]) for r in results), len(results) - len(ok), stats,
                        config_hash=chash, names=names, default=is_default,
                        seed_independent=seed_independent(method), failures=failed, samples=kept,
                        sample_seeds=seeds_of,
                        diverged_seeds=tuple(sorted(int(r["seed"]) for r in results if r.get("status") == "diverged")),
                        origin=origin, overrides=words, machines=machines,
                        label=row_label(method, is_default, chash, names, origin, mixed)))
    if not rows:
        which = f"configuration {config!r}" if config is not None else "a default configuration"
        raise UsageError(f"no result files of {which} under {results_dir}; "
                         "`linn-bench leaderboard --all` lists every configuration")
    return Board(rows, hidden, skipped, every, config, counts, machine)


def status_of(stats: list[tuple[float, float, int]], failures: Sequence[Failure]) -> str:
    """``ok``, ``n/a`` (no value and no failure), ``failed`` (no value, some failure) or ``partly failed``."""
    has_value = bool(stats) and any(n > 0 for _, _, n in stats)
    if failures:
        return "partly failed" if has_value else "failed"
    return "ok" if has_value else "n/a"
