"""What a sweep worker runs: one dataset collection, training or run, as a pure function of its payload.

Both executors (:mod:`linn_bench.sweeps.executors`) call :func:`execute` in their workers; it never
raises for a job's own failure, so a failed job is a recorded outcome and the sweep goes on.
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from pathlib import Path
from typing import Any

from linn_bench.data import get_dataset
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.methods.registry import get_method
from linn_bench.training import train as training


def execute(kind: str, payload: dict[str, Any], results_dir: str) -> dict[str, Any]:
    """Run one dataset collection (``kind = "collect"``), training (``"train"``) or run (``"run"``).

    Never raises for a job's own failure: the outcome then has ``ok = False`` and the error.

    Returns:
        ``ok``, ``wall_s``, ``cpu_s`` (the worker's CPU time), ``host``, ``pid`` and, for a run, ``status``, ``config_hash``, ``run_dir``;
        for a training, ``reused`` and ``train_s``; on failure ``error`` and ``traceback``.
    """
    t0, c0 = time.perf_counter(), time.process_time()
    out: dict[str, Any] = {"kind": kind, "host": socket.gethostname(), "pid": os.getpid()}
    try:
        payload = {**payload, "method": get_method(payload["method"]).name}  # loads a plugin given by reference
        if kind == "collect":
            cfg = config.resolve(payload["task"], payload["method"], payload["overrides"])
            dataset = get_dataset(payload["task"], cfg["data"], payload["seed"], Path(results_dir), progress=False)
            out.update(ok=True, n_samples=int(dataset.n_samples))
        elif kind == "train":
            cfg = config.resolve(payload["task"], payload["method"], payload["overrides"])
            _, train_json, reused = training.ensure_trained(payload["task"], payload["method"], payload["seed"], cfg,
                                                            Path(results_dir), progress=False)
            out.update(ok=True, reused=bool(reused), train_s=(train_json.get("timing") or {}).get("train_s"),
                       epochs=(train_json.get("training") or {}).get("epochs"))
        elif kind == "run":
            result = experiment.run(payload["task"], payload["method"], payload["seed"], payload["overrides"],
                                    results_dir=Path(results_dir), progress=False,
                                    reference=bool(payload.get("reference", False)))
            out.update(ok=True, status=result["status"], config_hash=result.get("config_hash"),
                       run_dir=result.get("run_dir"))
        else:
            raise ValueError(f"unknown job kind {kind!r}")
    except Exception as err:  # a failed job is a recorded result, not the end of the sweep
        out.update(ok=False, error=f"{type(err).__name__}: {err}".splitlines()[0][:500],
                   traceback=traceback.format_exc())
    out["wall_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0  # this process's CPU time: the work, whatever the machine's load
    return out


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1

