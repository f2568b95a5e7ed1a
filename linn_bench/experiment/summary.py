"""The terminal summary of one run (``linn-bench run``): its headline figures, one row each.

A metric that could not be computed reads as what happened (``failed at 3.58 s (singular Ĥ)``), a
metric that does not apply as ``—`` with the reason; neither is ever shown as a number. The share of
steps whose torque the actuators' limits cut (``saturated_fraction``) is shown only when some did.
"""

from __future__ import annotations

import os
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from linn_bench.core.failures import FAILURES_KEY, describe, metric_failures
from linn_bench.core.text import DASH
from linn_bench.methods.registry import get_method

def _cpu_model() -> str:
    """The CPU's model name (Linux: ``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def machine_record() -> dict[str, Any]:
    """The machine a run's timings were measured on, as ``result.json`` stores it under ``machine``:
    the CPU model, its logical core count, the OS and its release, and Python's version."""
    return {"cpu": _cpu_model(), "cores": os.cpu_count(), "platform": f"{platform.system()} {platform.release()}",
            "python": platform.python_version()}


def describe_machine(record: Mapping[str, Any] | None) -> str:
    """One line naming a :func:`machine_record` (``AMD EPYC, 2 cores, Linux 6.1``); "not recorded" for None."""
    if not isinstance(record, Mapping) or not record:
        return "not recorded"
    parts = [str(record.get("cpu") or "unknown CPU")]
    if record.get("cores"):
        parts.append(f"{record['cores']} cores")
    if record.get("platform"):
        parts.append(str(record["platform"]))
    return ", ".join(parts)


# metric → (label, number format); metrics not listed here are shown after these, generically
_KNOWN: tuple[tuple[str, str, str], ...] = (
    ("tracking_rmse_final", "tracking_rmse_final (rad)", ".3e"),
    ("max_abs_error", "max_abs_error (rad)", ".3e"),
    ("eps_max", "eps_max (N m)", ".3g"),
    ("tau_rms", "tau_rms (N m)", ".3g"),
    ("chattering", "chattering (N m/step)", ".3g"),
    ("nmse", "nmse (–)", ".3g"),
    ("bfr_q_onestep_final", "bfr_q_onestep_final (%)", ".2f"),
    ("bfr_qd_onestep_final", "bfr_qd_onestep_final (%)", ".2f"),
    ("bfr_q_window", "bfr_q_window (%, {window} s)", ".2f"),
    ("bfr_qd_window", "bfr_qd_window (%, {window} s)", ".2f"),
    ("bfr_q_onestep", "bfr_q_onestep (%, weights of the moment)", ".2f"),
    ("bfr_qd_onestep", "bfr_qd_onestep (%, weights of the moment)", ".2f"),
    ("bfr_q_openloop_episode", "bfr_q_openloop_episode (%)", ".2f"),
    ("bfr_qd_openloop_episode", "bfr_qd_openloop_episode (%)", ".2f"),
    ("bfr_q_sim", "bfr_q_sim (%)", ".2f"),
    ("bfr_qd_sim", "bfr_qd_sim (%)", ".2f"),
)
# bookkeeping entries of result["metrics"] that are not metrics of their own
_NOT_METRICS = {FAILURES_KEY, "sim_window_s", "window_s", "onestep_final_failed", "window_failed",
                "sim_failed_at_s", "sim_failure", "sim_failed_segment",
                "tracking_rmse", "saturated_fraction"}


def _unit_of(key: str) -> str:
    if key.startswith("bfr"):
        return "%"
    if key.endswith("_s"):
        return "s"
    return ""


def format_value(values: Any, spec: str) -> str:
    """A per-joint list as ``a / b``, a number as itself; None as ``—``."""
    if values is None:
        return DASH
    items = values if isinstance(values, (list, tuple)) else [values]
    return " / ".join(DASH if v is None else format(float(v), spec) for v in items)


def metric_cell(metrics: Mapping[str, Any], key: str, spec: str, failures: Mapping[str, Any],
                has_model: bool) -> str:
    """One metric of a run: its value, its failure, or ``—`` with the reason."""
    if key in failures:
        return describe(failures[key])
    value = metrics.get(key)
    if value is None:
        if key.startswith("bfr") and not has_model:
            return f"{DASH} (no model to score)"
        return f"{DASH} (not computed)"
    return format_value(value, spec)


def _has_model(result: Mapping[str, Any]) -> bool:
    try:
        spec = get_method(str(result.get("method")))
        return bool(spec.learned or spec.name == "oracle")
    except Exception:  # an unknown method in an old result file: judge by the values
        return any(v is not None for k, v in (result.get("metrics") or {}).items() if k.startswith("bfr"))


def format_summary(result: Mapping[str, Any]) -> str:
    """A small table of a run's headline figures for the terminal."""
    m, t = result.get("metrics") or {}, result.get("timing") or {}
    failures = metric_failures(result)
    has_model = _has_model(result)
    if result.get("status") == "ok":
        status = "ok"
    else:
        at = result.get("diverged_at_s")
        when = "" if at is None else f" at t = {at:.2f} s"
        status = f"{result.get('status')}{when} ({result.get('diverge_reason')})"
    rows = [("task / method / seed", f"{result.get('task')} / {result.get('method')} / {result.get('seed')}"),
            ("status", status)]
    window = m.get("sim_window_s")
    shown = set()
    for key, label, spec in _KNOWN:
        if key in m or key in failures:
            label = label.format(window=f"{window:g}") if window is not None else label.replace(", {window} s", "")
            rows.append((label, metric_cell(m, key, spec, failures, has_model)))
            shown.add(key)
    for key in m:
        if key in shown or key in _NOT_METRICS or not isinstance(m[key], (list, float, int, type(None))):
            continue
        unit = _unit_of(key)
        rows.append((f"{key} ({unit})" if unit else key, metric_cell(m, key, ".4g", failures, has_model)))
    saturated = m.get("saturated_fraction")
    if isinstance(saturated, list) and any(v for v in saturated):
        rows.append(("saturated steps (%, torque limit)", format_value([100.0 * v for v in saturated], ".3g")))
    train_s = t.get("train_s")
    rows.append(("train_s", DASH if train_s is None else f"{train_s:.2f}"))
    if "control_step_us_median" in t:
        rows.append(("control µs/step (median, p99)",
                     f"{t['control_step_us_median']:.1f}, {t.get('control_step_us_p99', float('nan')):.1f}"))
    if "episode_wall_s" in t:
        rows.append(("episode wall s", f"{t['episode_wall_s']:.2f}"))
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)
