"""The simulated BFR against the horizon: the true model and the fine-tuned LINN along recorded episodes.

The paper's BFR is a simulation BFR (Sec. 3.1: x̂ the solution to (2)); an open-loop simulation of
these unstable arms drifts away for any model, so the report's simulated BFR restarts the simulation
from the plant's state every 0.25 s, a horizon at which the true model still scores ≥ 99 %. This
scan says how far that horizon could go: along each recorded episode of an adaptive run, the true
model (MuJoCo's own mass matrix, bias and friction of the run's plant, as the oracle uses) and the
run's final (fine-tuned) model are simulated in windows of every horizon of :data:`HORIZONS_S`, and
scored as the runs' headline BFR is (:func:`linn_bench.metrics.episode.headline_bfr`: a failed
prediction counts as the truth's mean). It is a computation on recorded files: nothing is trained or
run again, and an entry whose recording and final weights are unchanged is read back from the
previous report's ``summary.json``.

The recording holds the plant's state at the start of every control step, so the last step (whose
end state is not recorded) is left out of the scores: a scan's 0.25 s value can differ from the
run's ``bfr_qd_window`` in the last digits.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import multiprocessing
import os
from pathlib import Path
from typing import Any

import numpy as np

import tasks
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.experiment.run import EPISODE_FILE
from linn_bench.metrics import episode as metrics
from linn_bench.metrics.scores import bfr
from linn_bench.reproduction.results import Results
from linn_bench.sim.actuation import command_torque
from linn_bench.sim.recording import read_episode
from linn_bench.sweeps import executors
from linn_bench.training import checkpoint, warmstart

#: The window lengths scanned (s); 0.25 s is the report's (and every run's) simulated BFR.
HORIZONS_S = (0.05, 0.1, 0.25, 0.5, 1.0, 2.0, 5.0)
#: The runs scanned: the adaptive runs of the paper group whose episodes the report reads; three_joint
#: on every seed (claim 11 quotes them all), two_joint on its first seed (the figures' episodes).
SCANNED = {"two_joint": ("linn", "linn-mlp", "linn-aug", "linn-convex"), "three_joint": ("linn",)}
EVERY_SEED = ("three_joint",)
#: Part of every entry's key: a change to how the scan computes makes earlier entries stale.
SCAN_VERSION = "scan-2"


def true_model(task: str, cfg: dict) -> MujocoPlantModel:
    """The true model of a run's plant (its perturbations included), as the oracle's controller has it."""
    env = tasks.load(task, "track", perturbation=tasks.PlantPerturbation(**cfg["plant"]))
    return MujocoPlantModel(env.physics.model.ptr)


def episode_arrays(run_dir: Path) -> dict[str, np.ndarray] | None:
    """The recorded start states, applied torques and end states of a run's steps (None without a recording).

    The end state of step k is the start state of step k + 1; the last step's is not recorded (NaN).
    """
    path = Path(run_dir) / EPISODE_FILE
    if not path.is_file():
        return None
    ep = read_episode(path)
    js = ep.channel("/joint_state")
    q, qd = np.asarray(js["q"], dtype=float), np.asarray(js["qd"], dtype=float)
    nan = np.full((1, q.shape[1]), np.nan)
    return {"q": q, "qd": qd, "tau": np.asarray(command_torque(ep).applied, dtype=float),
            "q_next": np.vstack([q[1:], nan]), "qd_next": np.vstack([qd[1:], nan])}


def _scored(x: np.ndarray, x_hat: np.ndarray) -> list[float]:
    """BFR per joint over the rows where the truth is finite, a failed (NaN) prediction scored as the
    truth's mean: the rule of the runs' headline BFR (:func:`linn_bench.metrics.episode.headline_bfr`)."""
    valid = np.all(np.isfinite(x), axis=1)
    x, x_hat = x[valid], x_hat[valid].copy()
    if not len(x):
        return [0.0] * x.shape[1]
    x_hat[~np.all(np.isfinite(x_hat), axis=1)] = x.mean(axis=0)
    return bfr(x, x_hat).tolist()


def scan(control_model: Any, arrays: dict[str, np.ndarray], dt: float,
         horizons: tuple[float, ...] = HORIZONS_S) -> dict[str, Any]:
    """A model's BFR q̇ along one recorded episode: one step ahead, and in windows of every horizon.

    Returns:
        ``onestep`` (per joint, %), ``window`` ({horizon: per joint, %}) and ``failed`` ({horizon: the
        fraction of scored samples whose simulation failed}).
    """
    q, qd, tau, qd_next = arrays["q"], arrays["qd"], arrays["tau"], arrays["qd_next"]
    valid = np.all(np.isfinite(qd_next), axis=1)
    with np.errstate(over="ignore", invalid="ignore"):
        _, qd1 = metrics.onestep_predictions(control_model, q, qd, tau, dt)
        out: dict[str, Any] = {"onestep": _scored(qd_next, qd1), "window": {}, "failed": {}}
        for h in horizons:
            _, qdw = metrics.windowed_predictions(control_model, q, qd, tau, dt, h)
            out["window"][f"{h:g}"] = _scored(qd_next, qdw)
            out["failed"][f"{h:g}"] = float(np.mean(~np.all(np.isfinite(qdw[valid]), axis=1))) if valid.any() else 0.0
    return out


def _worker_init() -> None:
    """A scan worker: one thread for the numerical libraries."""
    os.environ.update(executors.THREAD_ENV)


def _scan_job(job: dict[str, Any]) -> dict[str, Any]:
    """Scan one run: the true model and its final model along its recording (a failure is a recorded result)."""
    try:
        arrays = episode_arrays(Path(job["run_dir"]))
        if arrays is None:
            return {"error": "no recording"}
        final = checkpoint.load(Path(job["run_dir"]) / warmstart.FINAL_MODEL_DIR).control_model()
        dt, horizons = job["period"], tuple(job["horizons"])
        return {"key": job["key"], "period": dt, "true": scan(true_model(job["task"], job["cfg"]), arrays, dt, horizons),
                "final": scan(final, arrays, dt, horizons)}
    except Exception as err:  # noqa: BLE001 - a run that cannot be scanned is a recorded result
        return {"key": job["key"], "error": f"{type(err).__name__}: {err}"}


def _file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _jobs(res: Results, variant_of: dict[tuple[str, str], str], horizons: tuple[float, ...]) -> list[dict[str, Any]]:
    """One job per scanned run that tracked and has its recording and final weights."""
    jobs = []
    for task, methods in SCANNED.items():
        for method in methods:
            variant = variant_of.get((task, method))
            runs = res.get(variant, task, method) if variant else {}
            for seed, result in sorted(runs.items()):
                run_dir = Path(result.get("_run_dir", ""))
                final = run_dir / warmstart.FINAL_MODEL_DIR
                cfg = result.get("config")
                if ((task not in EVERY_SEED and seed != min(runs)) or result.get("status") != "ok"
                        or not isinstance(cfg, dict) or not final.is_dir() or not (run_dir / EPISODE_FILE).is_file()):
                    continue
                tensors = sorted(final.glob("*.safetensors"))
                key = "|".join([SCAN_VERSION, _file_digest(run_dir / EPISODE_FILE)] + [_file_digest(p) for p in tensors]
                               + [",".join(f"{h:g}" for h in horizons)])
                jobs.append({"task": task, "method": method, "seed": seed, "run_dir": str(run_dir), "cfg": cfg,
                             "period": float(cfg["control"]["period"]), "horizons": list(horizons), "key": key})
    return jobs


def horizon_scan(res: Results, variant_of: dict[tuple[str, str], str], workers: int = 1,
                 previous: dict[str, Any] | None = None,
                 horizons: tuple[float, ...] = HORIZONS_S) -> dict[str, dict[str, Any]]:
    """The scan of every scanned run that tracked and has its recording and final weights.

    Args:
        res: the results.
        variant_of: the paper variant of each (task, method) (its default control period).
        workers: processes to scan in.
        previous: an earlier scan (``summary.json``'s ``horizons``): an entry whose key (the SHA-256 of
            the recording and of the final weights, and the horizons) is unchanged is reused.
        horizons: the window lengths (s).

    Returns:
        ``{"<task>|<method>": {"<seed>": {"key", "period", "true": scan, "final": scan}}}``; a run that
        cannot be scanned has ``{"error": ...}``.
    """
    jobs = _jobs(res, variant_of, horizons)
    old = {(t_m, seed): e for t_m, by_seed in (previous or {}).items() if isinstance(by_seed, dict)
           for seed, e in by_seed.items() if isinstance(e, dict)}
    done, todo = {}, []
    for job in jobs:
        cached = old.get((f"{job['task']}|{job['method']}", str(job["seed"])))
        if cached and cached.get("key") == job["key"] and "error" not in cached:
            done[id(job)] = cached
        else:
            todo.append(job)
    if len(todo) > 1 and workers > 1:
        with concurrent.futures.ProcessPoolExecutor(min(workers, len(todo)), initializer=_worker_init,
                                                    mp_context=multiprocessing.get_context("spawn")) as pool:
            done.update({id(j): r for j, r in zip(todo, pool.map(_scan_job, todo))})
    else:
        done.update({id(j): _scan_job(j) for j in todo})
    out: dict[str, dict[str, Any]] = {}
    for job in jobs:
        out.setdefault(f"{job['task']}|{job['method']}", {})[str(job["seed"])] = done[id(job)]
    return out


def longest_horizon(entries: dict[str, Any], floor: float) -> float | None:
    """The longest horizon at which the true model scores at least ``floor`` on every joint of every seed."""
    ok = [e for e in entries.values() if "true" in e]
    if not ok:
        return None
    keys = sorted(ok[0]["true"]["window"], key=float)
    good = [k for k in keys if all(min(e["true"]["window"].get(k) or [0.0]) >= floor for e in ok)]
    best = None
    for k in keys:  # the longest of an unbroken run of good horizons from the shortest
        if k not in good:
            break
        best = float(k)
    return best


def by_horizon(entries: dict[str, Any], model: str, horizon: float) -> np.ndarray:
    """(seeds, joints) BFR q̇ of ``model`` (``true`` or ``final``) at one horizon (NaN where missing)."""
    rows = [np.asarray(e[model]["window"].get(f"{horizon:g}"), dtype=float) for _, e in sorted(entries.items())
            if model in e and e[model]["window"].get(f"{horizon:g}") is not None]
    return np.array(rows) if rows else np.full((0, 1), np.nan)
