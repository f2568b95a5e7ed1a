"""A sweep's table: one row per job, written as ``runs.csv``, ``runs.parquet`` and ``sweep.json``.

Everything under ``<results>/sweeps/<name>/``: the rows (task, method, seed, status, run directory,
the override keys, the config hash, the error and the metrics) and ``sweep.json`` beside them (the
spec, the base value of every grid key per task, failures, timings).
:mod:`linn_bench.sweeps.report` renders them for people.
"""

from __future__ import annotations

import collections
import csv
import io
import json
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from linn_bench.core.checks import is_num
from linn_bench.core.errors import UsageError
from linn_bench.core.failures import metric_failures
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.experiment import config
from linn_bench.sim import plant_options
from linn_bench.sweeps.jobs import Job, is_complete, read_result
from linn_bench.sweeps.spec import SweepSpec, spec_identity

if TYPE_CHECKING:
    import pyarrow as pa

#: Fixed columns of a sweep's table, before the override keys and the metrics.
BASE_COLUMNS = ("task", "method", "seed", "status", "run_dir")


def table_rows(spec: SweepSpec, jobs: list[Job], outcomes: dict[str, dict[str, Any]],
               results_dir: Path) -> list[dict[str, Any]]:
    """One row per job: task, method, seed, status, run_dir, the override keys, the metrics.

    Args:
        spec: the sweep (its override keys are columns).
        jobs: every job of the sweep, done or not.
        outcomes: the scheduler's outcome of each task run now, by task key (a run's key is its run_dir).
        results_dir: root of the results tree (each run's ``result.json`` is read from there).

    Returns:
        The rows, in job order: ``status`` is ``failed`` (with ``error``), the run's own status
        (``ok``, ``diverged``, ...), ``interrupted`` (it was running when the sweep was stopped) or
        ``not run`` (the sweep stopped before it started); a finished run's metrics and timings follow, a
        per-joint metric as ``<name>_j<k>``, a metric that could not be computed as ``<name>_failure``.
    """
    rows = []
    keys = spec.override_keys
    for job in jobs:
        row: dict[str, Any] = {"task": job.task, "method": job.method, "seed": job.seed}
        outcome = outcomes.get(job.run_dir)
        result = read_result(results_dir / job.run_dir)
        if outcome is not None and outcome.get("interrupted"):
            row["status"], error = "interrupted", None
        elif outcome is not None and not outcome["ok"]:
            row["status"], error = "failed", outcome.get("error")
        elif result is not None and is_complete(results_dir, job):
            row["status"], error = str(result["status"]), None
        else:
            row["status"], error = ("not run" if outcome is None else "failed"), None
        row["run_dir"] = job.run_dir
        for key in keys:
            row[key] = _cell_value(job.overrides[key]) if key in job.overrides else _cell_value(_lookup(job.cfg, key))
        row["config_hash"] = job.config_hash
        row["error"] = error
        if row["status"] in ("ok", "diverged") and result is not None:
            row["diverged_at_s"] = result.get("diverged_at_s")
            for section in ("metrics", "timing"):
                for name, value in (result.get(section) or {}).items():
                    _put_metric(row, name, value)
            for name, failure in metric_failures(result).items():  # a metric that could not be computed
                row[f"{name}_failure"] = failure.describe()
        rows.append(row)
    return rows


def _lookup(cfg: dict[str, Any], key: str) -> Any:
    """The value at dotted ``key`` of ``cfg``, or None where the path does not exist; a real arm's key
    that a configuration leaves out at its default (:mod:`linn_bench.sim.plant_options`) has that default."""
    node: Any = cfg
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return plant_options.lookup(cfg, key) if node is None else node


def _cell_value(value: Any) -> Any:
    """A scalar as is; a list of equal numbers as that number; any other list or table as JSON."""
    if (isinstance(value, list) and value and all(v == value[0] for v in value)
            and not isinstance(value[0], (list, dict))):
        return value[0]
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


def _put_metric(row: dict[str, Any], name: str, value: Any) -> None:
    """Add a metric to ``row``: a list as one ``<name>_j<k>`` column per joint, a number or None as is,
    a string as is; anything else is left out."""
    if isinstance(value, list):
        for j, v in enumerate(value, start=1):
            row[f"{name}_j{j}"] = _number(v)
    elif is_num(value) or value is None:
        row[name] = _number(value)
    elif isinstance(value, str):
        row[name] = value


def _number(v: Any) -> float | None:
    """``v`` as a float, or None when it is not a finite number."""
    if not is_num(v):
        return None
    return float(v) if math.isfinite(v) else None


def columns(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[str]:
    """The table's columns: fixed, override keys, config_hash and error, then the metrics in first-seen order."""
    head = [*BASE_COLUMNS, *spec.override_keys, "config_hash", "error"]
    rest: list[str] = []
    seen = set(head)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                rest.append(key)
    return head + rest


def write_table(spec: SweepSpec, jobs: list[Job], outcomes: dict[str, dict[str, Any]], results_dir: Path,
                wall_s: float | None = None, command: str | None = None) -> tuple[Path, Path, list[dict]]:
    """Write ``sweeps/<name>/runs.csv``, ``runs.parquet`` and ``sweep.json`` (each atomically).

    Args:
        spec: the sweep.
        jobs: every job of the sweep (one row each).
        outcomes: the scheduler's outcome of each task run now, by task key.
        results_dir: root of the results tree.
        wall_s: the sweep's wall time, for ``sweep.json``.
        command: the command line, for ``sweep.json``.

    Returns:
        The paths of ``runs.csv`` and ``runs.parquet``, and the failures (one dict per failed task:
        ``job``, ``kind``, ``error``, ``traceback``).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(results_dir) / "sweeps" / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    rows = table_rows(spec, jobs, outcomes, Path(results_dir))
    cols = columns(spec, rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in cols})
    csv_path = write_bytes_atomically(folder / "runs.csv", buf.getvalue().encode())
    arrays = {k: _arrow_column([row.get(k) for row in rows]) for k in cols}
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(arrays), sink)
    parquet_path = write_bytes_atomically(folder / "runs.parquet", sink.getvalue().to_pybytes())
    failures = [{"job": o["key"], "kind": o["kind"], "error": o.get("error"), "traceback": o.get("traceback")}
                for o in outcomes.values() if not o["ok"] and not o.get("interrupted")]
    meta = {
        "spec": spec.to_json(), "spec_sha256": spec.identity, "command": command, "results_dir": str(results_dir),
        "interrupted": any(o.get("interrupted") for o in outcomes.values()),
        "jobs": len(jobs), "statuses": dict(collections.Counter(r["status"] for r in rows)), "wall_s": wall_s,
        "grid_keys": spec.grid_keys, "base": base_values(spec), "failures": failures,
        "tasks": [{k: v for k, v in o.items() if k != "traceback"} for o in outcomes.values()],
    }
    write_bytes_atomically(folder / "sweep.json", json.dumps(meta, indent=2, default=str).encode())
    return csv_path, parquet_path, failures


def _arrow_column(values: list[Any]) -> pa.Array:
    """A pyarrow array of one column: numbers as float64/int64, everything else as strings."""
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if present and all(is_num(v) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def base_values(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """Per task, the value of every grid key when the grid does not set it ([set] applied).

    The plots of a one-axis-at-a-time sweep draw each axis with the other keys at these values.
    """
    out: dict[str, dict[str, Any]] = {}
    for task in spec.tasks:
        cfg = config.resolve(task, spec.methods[0], spec.set)
        out[task] = {k: _cell_value(_lookup(cfg, k)) for k in spec.grid_keys}
    return out


def check_same_spec(spec: SweepSpec, results_dir: Path) -> None:
    """Refuse to run ``spec`` where a sweep of the same name made by a different spec has its table.

    The same spec (:attr:`SweepSpec.identity`, stored in ``sweep.json`` as ``spec_sha256``; computed
    from its stored spec for an earlier ``sweep.json``) resumes its sweep and passes.

    Raises:
        UsageError: naming the folder, the spec that made it, and what to do.
    """
    folder = Path(results_dir) / "sweeps" / spec.name
    if not any((folder / f).exists() for f in ("sweep.json", "runs.csv", "runs.parquet")):
        return
    try:
        meta = json.loads((folder / "sweep.json").read_text())
        stored = meta.get("spec_sha256") or spec_identity(meta["spec"])
        made_by = f"{meta['spec'].get('source') or 'a spec'}, {meta.get('jobs', '?')} jobs"
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        stored, made_by = None, "a spec this sweep cannot read back: sweep.json is missing or damaged"
    if stored == spec.identity:
        return
    raise UsageError(f"sweep {spec.name!r}: {folder}/ holds the table of a different spec ({made_by}); "
                     f"give yours another name (name = \"...\" in the TOML), or pass --force to replace that table "
                     "(its runs stay under runs/)")


def load_table(results_dir: Path, name: str) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """A sweep's rows (from runs.parquet) and its sweep.json.

    Args:
        results_dir: root of the results tree.
        name: the sweep's name (its folder under ``sweeps/``).

    Returns:
        The rows, one dict per job, and the parsed ``sweep.json``.

    Raises:
        UsageError: when the sweep has no table under ``results_dir``.
    """
    import pyarrow.parquet as pq

    folder = Path(results_dir) / "sweeps" / name
    try:
        rows = pq.read_table(folder / "runs.parquet").to_pylist()
        meta = json.loads((folder / "sweep.json").read_text())
    except (OSError, ValueError) as err:
        known = sorted(p.parent.name for p in (Path(results_dir) / "sweeps").glob("*/runs.parquet"))
        raise UsageError(f"no table of sweep {name!r} under {folder} ({type(err).__name__}); "
                         f"sweeps there: {', '.join(known) or 'none'}") from None
    return rows, meta

