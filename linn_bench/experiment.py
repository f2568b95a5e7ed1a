"""``linn-bench run``: dataset, model, tracking episode, metrics and files, in one call."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import tasks
from linn_bench import config as config_mod
from linn_bench.control import SlidingModeController
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.data.dataset import _atomic_write
from linn_bench.methods import get_method
from linn_bench.runner import TrackingLog, bfr, run_tracking, simulate_zoh


def run_dir(results_dir: Path, task: str, method: str, seed: int) -> Path:
    """``results/runs/<task>/<method>/seed<k>/``."""
    return Path(results_dir) / "runs" / task / method / f"seed{seed}"


def prepare_model(task: str, method: str, seed: int, cfg: dict, results_dir: Path, progress: bool = True):
    """The trained model of a learned method (trained now when the cache lacks it), and its train.json."""
    from linn_bench import training

    spec = get_method(method)
    cached = training.load_trained(task, spec.model_method, seed, cfg, results_dir)
    if cached is not None:
        return cached
    if progress:
        print(f"training {spec.model_method} on {task} (seed {seed}) ...", file=sys.stderr, flush=True)
    return training.train_and_save(task, spec.model_method, seed, cfg, results_dir, progress=progress)


def run(task: str, method: str, seed: int = 0, overrides: dict[str, Any] | None = None,
        duration: float | None = None, results_dir: Path = Path("results"), progress: bool = True) -> dict:
    """Run one tracking episode of ``method`` on ``task`` and write its result files.

    Returns:
        The result dictionary also written to ``result.json``.
    """
    overrides = dict(overrides or {})
    if duration is not None:
        overrides["episode.duration"] = float(duration)
    cfg = config_mod.resolve(task, method, overrides)
    if cfg["episode"]["duration"] <= 0:
        from linn_bench.errors import UsageError

        raise UsageError(f"--duration must be a positive number of seconds, got {cfg['episode']['duration']}")
    spec = get_method(method)
    out_dir = run_dir(results_dir, task, method, seed)
    out_dir.mkdir(parents=True, exist_ok=True)

    train_s = None
    if spec.learned:
        model, train_json = prepare_model(task, method, seed, cfg, results_dir, progress)
        control_model = model.control_model()
        train_s = train_json.get("timing", {}).get("train_s")
    elif spec.name == "oracle":
        env = tasks.load(task, "track", perturbation=tasks.PlantPerturbation(**cfg["plant"]))
        control_model = MujocoPlantModel(env.physics.model.ptr)
    else:
        control_model = None
    controller = SlidingModeController(cfg["control"], control_model, tasks.CONTROL_PERIOD)

    mcap_path = out_dir / "episode.mcap"
    recorder = None
    if cfg["episode"]["record"]:
        from linn_bench.recording import EpisodeRecorder

        recorder = EpisodeRecorder(mcap_path, {"task": task, "method": method, "seed": seed, "config": cfg})
    try:
        log = run_tracking(task, cfg, controller, seed, recorder=recorder, predictor=control_model)
        sim = _simulate_final(control_model, cfg, log)
        if recorder is not None and sim is not None:
            recorder.record_columns("/simulation", log.t, {"q": sim[0], "qd": sim[1]})
    finally:
        if recorder is not None:
            recorder.close()

    result = {
        "task": task,
        "method": method,
        "seed": seed,
        "status": log.status,
        "diverged_at_s": log.diverged_at_s,
        "diverge_reason": log.reason,
        "config": cfg,
        "metrics": episode_metrics(log, sim, has_model=control_model is not None),
        "timing": {
            "train_s": train_s,
            "episode_wall_s": log.wall_s,
            "control_step_us_median": float(np.median(log.step_ns) / 1e3),
            "control_step_us_p99": float(np.percentile(log.step_ns, 99) / 1e3),
        },
        "files": {"result": "result.json", "episode": "episode.mcap" if recorder is not None else None},
    }
    if sim is not None and sim[2] is not None:
        result["metrics"]["sim_failed_at_s"] = sim[2]
    _atomic_write(out_dir / "result.json", lambda fh: fh.write(json.dumps(result, indent=2).encode()))
    return result


def _simulate_final(control_model, cfg: dict, log: TrackingLog):
    """The final (fine-tuned) model simulated from the initial state under the episode's torques."""
    if control_model is None:
        return None
    return simulate_zoh(control_model, np.asarray(cfg["initial"]["q"]), np.asarray(cfg["initial"]["qd"]),
                        log.tau, tasks.CONTROL_PERIOD)


def episode_metrics(log: TrackingLog, sim, has_model: bool) -> dict[str, Any]:
    """The per-joint metrics of ``result.json``."""
    e, tau = log.e, log.tau
    half = len(e) // 2
    valid = np.all(np.isfinite(log.q_next), axis=1)

    def per_joint(x: np.ndarray) -> list[float]:
        return [float(v) for v in x]

    out: dict[str, Any] = {
        "tracking_rmse": per_joint(np.sqrt(np.mean(e ** 2, axis=0))),
        "tracking_rmse_final": per_joint(np.sqrt(np.mean(e[half:] ** 2, axis=0))),
        "max_abs_error": per_joint(np.max(np.abs(e), axis=0)),
        "tau_rms": per_joint(np.sqrt(np.mean(tau ** 2, axis=0))),
        "chattering": per_joint(np.mean(np.abs(np.diff(tau, axis=0)), axis=0)) if len(tau) > 1 else [0.0] * e.shape[1],
        "eps_max": per_joint(np.max(np.abs(log.p - log.p_hat), axis=0)),
    }
    if has_model:
        out["bfr_q_onestep"] = bfr(log.q_next[valid], log.q_pred[valid])
        out["bfr_qd_onestep"] = bfr(log.qd_next[valid], log.qd_pred[valid])
        out["bfr_q_sim"] = bfr(log.q_next[valid], sim[0][valid])
        out["bfr_qd_sim"] = bfr(log.qd_next[valid], sim[1][valid])
    else:
        for key in ("bfr_q_onestep", "bfr_qd_onestep", "bfr_q_sim", "bfr_qd_sim"):
            out[key] = None
    return out


def format_summary(result: dict) -> str:
    """A small table of a run's headline figures for the terminal."""
    m, t = result["metrics"], result["timing"]

    def fmt(values, spec: str) -> str:
        return "—" if values is None else " / ".join(format(v, spec) for v in values)

    status = result["status"] if result["status"] == "ok" else f"diverged at t = {result['diverged_at_s']:.2f} s ({result.get('diverge_reason')})"
    rows = [
        ("task / method / seed", f"{result['task']} / {result['method']} / {result['seed']}"),
        ("status", status),
        ("tracking_rmse_final (rad)", fmt(m["tracking_rmse_final"], ".3e")),
        ("max_abs_error (rad)", fmt(m["max_abs_error"], ".3e")),
        ("eps_max (N m)", fmt(m["eps_max"], ".3g")),
        ("tau_rms (N m)", fmt(m["tau_rms"], ".3g")),
        ("chattering (N m/step)", fmt(m["chattering"], ".3g")),
        ("bfr_q_onestep (%)", fmt(m["bfr_q_onestep"], ".2f")),
        ("bfr_qd_onestep (%)", fmt(m["bfr_qd_onestep"], ".2f")),
        ("bfr_q_sim (%)", fmt(m["bfr_q_sim"], ".2f")),
        ("bfr_qd_sim (%)", fmt(m["bfr_qd_sim"], ".2f")),
        ("train_s", "—" if t["train_s"] is None else f"{t['train_s']:.2f}"),
        ("control µs/step (median, p99)", f"{t['control_step_us_median']:.1f}, {t['control_step_us_p99']:.1f}"),
        ("episode wall s", f"{t['episode_wall_s']:.2f}"),
    ]
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"{k.ljust(width)}  {v}" for k, v in rows)
