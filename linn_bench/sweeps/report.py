"""A sweep's table for people: a Markdown leaderboard and one figure per metric and grid key.

Both read ``<results>/sweeps/<name>/runs.parquet`` and ``sweep.json`` (written by
:func:`linn_bench.sweeps.table.write_table`), never the run directories, so they render any sweep, finished
or not.

* ``linn-bench leaderboard --sweep NAME`` → ``sweeps/<name>/LEADERBOARD.md``: one row per task ×
  method × grid point, each cell the mean ± sample std (ddof = 1) over the seeds that finished without
  diverging (the leaderboard's columns), with the seeds, diverged and failed counts.
* ``linn-bench plot --sweep NAME`` → ``sweeps/<name>/plots/<metric>__<key>.png``: the metric against
  the grid key, one panel per task and joint, one line per method (mean over seeds) with a ± one std
  band. The other grid keys are held at their base value (the value when the grid does not set
  them, see ``sweep.json``), so a one-axis-at-a-time sweep draws each axis through the default point;
  when no run has the base value, at the first value the spec lists.
"""

from __future__ import annotations

import datetime
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.core.overwrite import refuse_existing
from linn_bench.core.text import DASH
from linn_bench.core.text import fmt_number as _fmt
from linn_bench.reports.board import COLUMNS
from linn_bench.reports.render import machine_description
from linn_bench.sweeps.table import load_table

#: Metrics drawn against every grid key (result.json ``metrics`` keys; per joint).
PLOT_METRICS = ("tracking_rmse_final", "eps_max", "bfr_qd_window", "tau_rms")
LOG_METRICS = ("tracking_rmse_final", "eps_max", "tau_rms", "max_abs_error")
FINISHED = ("ok",)
#: Statuses of jobs that did not run to the end because the sweep was stopped (not failures).
UNRUN = ("not run", "interrupted")


def _columns() -> list[tuple[str, str, bool]]:
    """The leaderboard's columns as (key, title, per joint)."""
    return [(c.key, c.title, c.per_joint) for c in COLUMNS]


def _joint_columns(rows: list[dict[str, Any]], key: str) -> list[str]:
    """``<key>_j1``, ``_j2``, … that hold a value in some row (a Parquet row has every column)."""
    names = {k for row in rows for k, v in row.items()
             if v is not None and k.startswith(f"{key}_j") and k[len(key) + 2:].isdigit()}
    return sorted(names, key=lambda k: int(k[len(key) + 2:]))


def _finite(values: list[Any]) -> np.ndarray:
    arr = np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    return arr[np.isfinite(arr)]


def _cell(samples: list[np.ndarray]) -> str:
    parts = []
    for arr in samples:
        if arr.size == 0:
            parts.append(DASH)
        elif arr.size == 1:
            parts.append(_fmt(float(arr[0])))
        else:
            parts.append(f"{_fmt(float(arr.mean()))} ± {_fmt(float(arr.std(ddof=1)))}")
    return DASH if all(p == DASH for p in parts) else " / ".join(parts)


def _value_text(v: Any) -> str:
    return DASH if v is None else (f"{v:g}" if isinstance(v, float) else str(v))


def groups(rows: list[dict[str, Any]], keys: list[str]) -> dict[tuple, list[dict[str, Any]]]:
    """Rows grouped by (task, method, grid values), in table order."""
    out: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        out.setdefault((row["task"], row["method"], *(row.get(k) for k in keys)), []).append(row)
    return out


def render_markdown(rows: list[dict[str, Any]], meta: dict[str, Any], command: str) -> str:
    """The sweep's ``LEADERBOARD.md``."""
    spec = meta.get("spec", {})
    keys = list(meta.get("grid_keys", []))
    cols = _columns()
    when = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    statuses = ", ".join(f"{n} {s}" for s, n in sorted((meta.get("statuses") or {}).items()))
    lines = [
        f"# Sweep `{spec.get('name', '?')}`",
        "",
        f"- Made by: `{command}` from `sweeps/{spec.get('name', '?')}/runs.parquet`, {when}",
        f"- Spec: {spec.get('source', '?')}; tasks {', '.join(spec.get('tasks', []))}; "
        f"seeds {', '.join(map(str, spec.get('seeds', [])))}; set "
        f"{', '.join(f'`{k} = {json.dumps(v)}`' for k, v in (spec.get('set') or {}).items()) or 'nothing'}.",
        f"- Machine: {machine_description()}",
        f"- {len(rows)} jobs: {statuses or 'none'}. Each cell: mean ± sample standard deviation (ddof = 1) over "
        "the seeds that finished without diverging, joint by joint; diverged and failed runs are counted, "
        "not averaged, and so is a metric that could not be computed (“n failed”, reason in runs.csv's "
        f"`<metric>_failure`); “not run”: jobs a stopped sweep did not finish. “{DASH}”: no value.",
        "",
    ]
    header = ["task", "method", *[f"`{k}`" for k in keys], "seeds", "diverged", "failed", "not run",
              *[c[1] for c in cols]]
    lines.append("| " + " | ".join(header) + " |")
    lines.append("| " + " | ".join(["---", "---"] + ["---:"] * (len(header) - 2)) + " |")
    for key, members in groups(rows, keys).items():
        ok = [r for r in members if r.get("status") in FINISHED]
        cells = [key[0], key[1], *[_value_text(v) for v in key[2:]], str(len(members)),
                 str(sum(r.get("status") == "diverged" for r in members)),
                 str(sum(r.get("status") not in ("ok", "diverged", *UNRUN) for r in members)),
                 str(sum(r.get("status") in UNRUN for r in members))]
        for col, _, per_joint in cols:
            names = _joint_columns(ok, col) if per_joint else [col]
            cell = _cell([_finite([r.get(n) for r in ok]) for n in names]) if names else DASH
            n_failed = sum(r.get(f"{col}_failure") is not None for r in ok)
            if n_failed:  # a metric that could not be computed is counted, never averaged
                cell = f"{cell} ({n_failed} failed)" if cell != DASH else f"failed ({n_failed})"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    failures = meta.get("failures") or []
    if failures:
        lines += ["", "## Failed", ""] + [f"- {f.get('kind')} `{f.get('job')}`: {f.get('error')}" for f in failures]
    return "\n".join(lines) + "\n"


def write_leaderboard(results_dir: Path, name: str, command: str) -> Path:
    """Write ``sweeps/<name>/LEADERBOARD.md`` (atomically) and return its path.

    Raises:
        UsageError: when the sweep has no table under ``results_dir``.
    """

    rows, meta = load_table(results_dir, name)
    path = Path(results_dir) / "sweeps" / name / "LEADERBOARD.md"
    return write_bytes_atomically(path, render_markdown(rows, meta, command).encode())


# ---------------------------------------------------------------------------------------------
# Figures


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)
    return a == b


def _held(rows: list[dict[str, Any]], meta: dict[str, Any], task: str, key: str) -> Any:
    """The value another grid key is held at while one varies: its base value when some run has it,
    else the first value the spec lists for it."""
    base = (meta.get("base") or {}).get(task, {}).get(key)
    if any(r["task"] == task and _same(r.get(key), base) for r in rows):
        return base
    for block in (meta.get("spec") or {}).get("grid", []):
        if (block.get("tasks") in (None, []) or task in block["tasks"]) and block.get("axes", {}).get(key):
            return block["axes"][key][0]
    return base


def axis_rows(rows: list[dict[str, Any]], meta: dict[str, Any], task: str, key: str) -> list[dict[str, Any]]:
    """The task's rows along ``key``: every other grid key at its held value."""
    others = [k for k in meta.get("grid_keys", []) if k != key]
    held = {k: _held(rows, meta, task, k) for k in others}
    return [r for r in rows if r["task"] == task and all(_same(r.get(k), v) for k, v in held.items())
            and isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]


def sweep_figure(rows: list[dict[str, Any]], meta: dict[str, Any], metric: str, key: str):
    """One figure: ``metric`` against grid key ``key``, a panel per task and joint, a line per method.

    Returns:
        The figure, or None when no finished run has both the key and the metric.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks_ = [t for t in (meta.get("spec") or {}).get("tasks", []) if axis_rows(rows, meta, t, key)]
    panels = []
    for task in tasks_:
        sel = axis_rows(rows, meta, task, key)
        for joint in _joint_columns(sel, metric):
            if any(r.get("status") in FINISHED and r.get(joint) is not None for r in sel):
                panels.append((task, joint, sel))
    if not panels:
        return None
    n_cols = max(sum(p[0] == t for p in panels) for t in tasks_)
    task_rows = [t for t in tasks_ if any(p[0] == t for p in panels)]
    fig, axes = plt.subplots(len(task_rows), n_cols, figsize=(4.2 * n_cols, 3.0 * len(task_rows) + 0.9),
                             squeeze=False)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    colours = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
    for i, task in enumerate(task_rows):
        mine = [p for p in panels if p[0] == task]
        for j in range(n_cols):
            ax = axes[i, j]
            if j >= len(mine):
                ax.set_visible(False)
                continue
            _, joint, sel = mine[j]
            for method in methods:
                pts = []
                for x in sorted({float(r[key]) for r in sel if r["method"] == method}):
                    vals = _finite([r.get(joint) for r in sel if r["method"] == method and _same(r[key], x)
                                    and r.get("status") in FINISHED])
                    if vals.size:
                        pts.append((x, vals.mean(), vals.std(ddof=1) if vals.size > 1 else 0.0))
                if not pts:
                    continue
                xs, mean, std = (np.array(v) for v in zip(*pts))
                ax.plot(xs, mean, marker="o", markersize=3, color=colours[method], label=method, linewidth=1.3)
                lo = mean - std
                if metric in LOG_METRICS:
                    lo = np.where(lo > 0, lo, mean * 0.5)
                ax.fill_between(xs, lo, mean + std, color=colours[method], alpha=0.18, linewidth=0)
            if metric in LOG_METRICS:
                ax.set_yscale("log")
            ax.set_title(f"{task}, joint {joint.rsplit('_j', 1)[1]}", fontsize="medium")
            ax.set_xlabel(key)
            ax.set_ylabel(metric)
            ax.grid(True, alpha=0.3)
    handles, labels = {}, {}
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=min(len(handles), 9),
               fontsize="small", frameon=False)
    name = (meta.get("spec") or {}).get("name", "?")
    fig.suptitle(f"sweep {name}: {metric} against {key} (mean ± std over seeds; diverged and failed runs left out)",
                 fontsize="medium")
    fig.tight_layout(rect=(0, 0.06, 1, 0.96))
    return fig


def plot_sweep(results_dir: Path, name: str, out_dir: Path | None = None,
               metrics: tuple[str, ...] = PLOT_METRICS, force: bool = False) -> list[Path]:
    """Write one PNG per metric and numeric grid key (atomically); return the paths.

    Args:
        results_dir: root of the results tree.
        name: the sweep.
        out_dir: where the PNGs go (default ``sweeps/<name>/plots/``).
        metrics: the metrics drawn.
        force: replace PNGs that are there already (by default that is refused and nothing is written).

    Raises:
        UsageError: when the sweep has no table, no finished run, no numeric grid key to draw
            against, or a PNG it would write exists and ``force`` is False.
    """
    import matplotlib.pyplot as plt

    rows, meta = load_table(results_dir, name)
    if not any(r.get("status") in FINISHED for r in rows):
        statuses = ", ".join(f"{n} {s}" for s, n in sorted((meta.get("statuses") or {}).items())) or "no jobs"
        raise UsageError(f"sweep {name!r} has no finished run to plot ({statuses}); run its spec again "
                         "(linn-bench sweep SPEC resumes it) and plot once runs have finished")
    keys = [k for k in meta.get("grid_keys", [])
            if any(isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool) for r in rows)]
    if not keys:
        raise UsageError(f"sweep {name!r} has no numeric grid key to plot against (grid keys: "
                         f"{', '.join(meta.get('grid_keys', [])) or 'none'})")
    out = Path(out_dir) if out_dir is not None else Path(results_dir) / "sweeps" / name / "plots"
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} is a file, but --out-dir needs a directory")
    figures: dict[Path, bytes] = {}
    for key in keys:
        for metric in metrics:
            fig = sweep_figure(rows, meta, metric, key)
            if fig is None:
                continue
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=110)
            plt.close(fig)
            figures[out / f"{metric}__{key}.png"] = buf.getvalue()
    if not figures:
        raise UsageError(f"sweep {name!r}: no finished run has a value of {', '.join(metrics)} to plot")
    refuse_existing(list(figures), force)
    out.mkdir(parents=True, exist_ok=True)
    return [write_bytes_atomically(path, data) for path, data in figures.items()]
