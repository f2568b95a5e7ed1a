"""``linn-bench run``: dataset, model, tracking episode, metrics and files, in one call."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import (
    atomic_write,
    file_lock,
    jsonable,
    lock_path,
    remove_stale_temps,
    replace_dir,
    temp_path,
)
from linn_bench.experiment.spec import RunSpec
from linn_bench.experiment.summary import format_summary  # noqa: F401  (the run summary lives there)
from linn_bench.experiment.summary import machine_record
from linn_bench.methods import builtin
from linn_bench.methods.protocol import ControllerContext
from linn_bench.metrics.episode import (  # noqa: F401
    episode_metrics,
    headline_bfr,
    simulate_final,
    simulation_torque,
    windowed_simulation,
)
from linn_bench.sim.recording import EpisodeRecorder
from linn_bench.sim.runner import TrackingLog, run_tracking
from linn_bench.training import train as training
from linn_bench.training import warmstart

EPISODE_FILE = "episode.mcap"
PARTIAL_EPISODE_FILE = "episode.partial.mcap"


def prepare_model(spec: RunSpec, cfg: dict, results_dir: Path, progress: bool = True,
                  report: dict | None = None):
    """The trained model of a learned method (trained now when the cache lacks it), and its train.json.

    ``report``, when given, receives ``model_dir`` (relative to ``results_dir``), ``model_reused``
    and ``identification`` (the model's offline test scores).
    """
    method = spec.method
    model, train_json, reused = training.ensure_trained(spec.task, method.name, spec.seed, cfg, results_dir, progress)
    if report is not None:
        folder = paths.model_dir(results_dir, spec.task, method.model_method, spec.seed, cfg)
        report.update(model_dir=paths.relative(folder, results_dir), model_reused=reused,
                      identification=training.offline_identification(train_json))
    return model, train_json


def warm_start_model(spec: RunSpec, cfg: dict, report: dict | None = None):
    """The model of a warm-started run (``control.init_from``): the checkpoint's, loaded and checked.

    Nothing is collected or trained. ``report``, when given, receives ``init_from`` (the checkpoint
    folder, its SHA-256, method and kind) and ``identification``: the checkpoint's own offline test
    scores when it has a ``train.json`` (a refit, a model cache), else None (an adaptive run's
    ``final_model/``).
    """
    model = warmstart.load_initial(cfg, spec.task, spec.method.model_method)
    if report is not None:
        info = warmstart.describe(cfg) or {}
        train_json = info.pop("train_json", None)
        report.update(init_from=info, identification=training.offline_identification(train_json))
    return model


def build_controller(spec: RunSpec, cfg: dict, results_dir: Path, progress: bool = True,
                     report: dict | None = None):
    """A method's controller, the control model its identification is scored on, and the training time.

    A learned method's model is trained now when the cache lacks it (``report`` receives whether it
    was reused, see :func:`prepare_model`); a warm start (``control.init_from``) runs the checkpoint's
    model instead, and trains nothing (:func:`warm_start_model`). The controller is the method's own
    (``build_controller``) or the sliding-mode controller of eq. (15) around the model's control model
    (PD without a model).
    """
    method = spec.method
    train_s = None
    model = control_model = None
    if method.learned:
        if cfg["control"].get("init_from"):
            model = warm_start_model(spec, cfg, report)
        else:
            model, train_json = prepare_model(spec, cfg, results_dir, progress, report)
            train_s = train_json.get("timing", {}).get("train_s")
        control_model = model.control_model()
    context = ControllerContext(spec.task, cfg, model, control_model)
    if method.build_controller is not None:
        controller = method.make_controller(context)
        control_model = getattr(controller, "model", control_model)
    else:
        controller = builtin.sliding_mode(context)
    controller.source_model = model  # the torch model behind control_model (None without one)
    return controller, control_model, train_s


def _period(cfg: dict) -> float:
    """The run's control period (``control.period``)."""
    return float(cfg["control"]["period"])


def check_writable_dir(directory: Path, option: str = "--results-dir") -> None:
    """Create ``directory`` (and its parents) and check that files can be written into it.

    Raises:
        UsageError: naming the path when a file is where a directory belongs, or it cannot be written.
    """
    directory = Path(directory)
    for parent in (directory, *directory.parents):
        if parent.exists() and not parent.is_dir():
            raise UsageError(f"{parent} is a file, but {option} needs a directory there")
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"cannot create {err.filename or directory} ({err.strerror or err}); "
                         f"{option} must be a writable directory") from None
    if not os.access(directory, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write into {directory} (permission denied); {option} must be a writable directory")


def run(task: str, method: str, seed: int = 0, overrides: dict[str, Any] | None = None,
        duration: float | None = None, results_dir: Path = Path("results"), progress: bool = True,
        name: str | None = None, reference: bool = False) -> dict:
    """Run one tracking episode of ``method`` on ``task`` and write its run directory.

    The whole configuration is resolved and checked first. The run directory is
    ``runs/<task>/<method>/<name or config hash>/seed<k>/`` (:mod:`linn_bench.core.paths`), in the user's
    tree (``results_dir``) or, with ``reference``, in the reference tree (``results_dir/reference``,
    the committed results: only the maintainer's ``--into reference`` writes there); the run is
    written into a temporary directory beside it and swapped in whole when it is complete, so the
    directory only ever holds one run's files and a run that fails or is interrupted never replaces
    a complete one. The recording of such a run is kept as ``seed<k>.partial/episode.partial.mcap``,
    its ``"end"`` record saying how it ended.

    Args:
        task, method: a registered arm and method.
        seed: in [0, 2^32).
        overrides: dotted keys to values, as ``--set`` gives them.
        duration: episode length in seconds (``episode.duration``).
        results_dir: root of the results tree.
        progress: progress output on stderr.
        name: a name for the run's configuration folder instead of its hash.
        reference: write into the reference tree instead of the user's.

    Returns:
        The result dictionary also written to ``result.json``; it carries ``config_hash``,
        ``run_dir`` (relative to its tree's root: ``results_dir``, or ``results_dir/reference``),
        ``name``, ``model_cache`` (learned methods: the model's cache folder and whether it was
        reused) and ``machine`` (what the timings were measured on).
    """
    spec = RunSpec.build(task, method, seed, overrides, duration, name)
    return run_spec(spec, results_dir, progress, reference)


def run_spec(spec: RunSpec, results_dir: Path = Path("results"), progress: bool = True,
             reference: bool = False) -> dict:
    """Run one tracking episode of a checked :class:`~linn_bench.experiment.spec.RunSpec` (see :func:`run`)."""
    task, method, seed, name = spec.task, spec.method.name, spec.seed, spec.name
    cfg = spec.config_dict()
    results_dir = Path(results_dir)
    root = paths.tree_root(results_dir, reference)
    final = paths.run_dir(results_dir, task, method, seed, cfg, name, reference)
    created = _missing_dirs(final.parent)
    check_writable_dir(results_dir)
    if final.exists() and not final.is_dir():
        raise UsageError(f"{final} is a file, but the run needs a directory there")
    check_writable_dir(final.parent)
    report: dict[str, Any] = {}
    try:
        controller, control_model, train_s = build_controller(spec, cfg, results_dir, progress, report)
    except BaseException:
        _remove_empty(created)  # a run refused before it started leaves no folder behind
        raise

    remove_stale_temps(final.parent)
    tmp = temp_path(final)
    tmp.mkdir()
    config_hash = paths.config_hash(cfg)
    recorder = None
    try:
        if cfg["episode"]["record"]:
            recorder = EpisodeRecorder(tmp / EPISODE_FILE, {"task": task, "method": method, "seed": seed,
                                                           "config_hash": config_hash, "name": name, "config": cfg})
        log = run_tracking(task, cfg, controller, seed, recorder=recorder, predictor=control_model)
        sim = _simulate_final(control_model, cfg, log)
        if recorder is not None and sim is not None:
            recorder.record_columns("/simulation", log.t + log.period, {"q": sim.q, "qd": sim.qd})
        if recorder is not None:
            recorder.close(status="complete" if log.status == "ok" else "diverged")
        result = {
            "task": task,
            "method": method,
            "seed": seed,
            "config_hash": config_hash,
            "name": name,
            "run_dir": paths.relative(final, root),
            "status": log.status,
            "diverged_at_s": log.diverged_at_s,
            "diverge_reason": log.reason,
            "config": cfg,
            "metrics": episode_metrics(log, sim, control_model, cfg["episode"]["sim_window_s"], windows=False),
            "timing": {
                "train_s": train_s,
                "episode_wall_s": log.wall_s,
                "control_step_us_median": float(np.median(log.step_ns) / 1e3),
                "control_step_us_p99": float(np.percentile(log.step_ns, 99) / 1e3),
            },
            "machine": machine_record(),  # what the timings were measured on
            "model_cache": ({"dir": report["model_dir"], "reused": report["model_reused"]}
                            if "model_dir" in report else None),
            # the offline test scores (nmse) of the model the run started from: the cached model's, or a
            # warm start's checkpoint's (None when it has none)
            "identification": report.get("identification"),
            "init_from": report.get("init_from"),  # a warm start's checkpoint (folder, SHA-256), or None
            "files": {"result": "result.json", "episode": EPISODE_FILE if recorder is not None else None},
        }
        if sim is not None and not sim.ok:
            # the start of the failing step: the same time as metrics.failures (linn_bench.core.failures)
            result["metrics"]["sim_failed_at_s"] = round(float(log.t[sim.failed_at]), 6)
            result["metrics"]["sim_failure"] = sim.reason
        _headline_metrics(result["metrics"], control_model, log, cfg)
        result["files"]["final_model"] = _save_final_model(controller, control_model, tmp, spec, cfg)
        atomic_write(tmp / "result.json", lambda fh: fh.write(json.dumps(jsonable(result), indent=2).encode()))
        with file_lock(lock_path(final)):
            replace_dir(tmp, final)
            shutil.rmtree(paths.partial_dir(final), ignore_errors=True)
    except BaseException as err:
        if recorder is not None and not recorder.closed:
            interrupted = isinstance(err, (KeyboardInterrupt, SystemExit))
            try:
                recorder.close(status="interrupted" if interrupted else "exception",
                               error=f"{type(err).__name__}: {err}")
            except Exception:  # noqa: BLE001 - e.g. a full disk: keep the first error
                pass
        _keep_partial(tmp, final)
        raise
    return result


def _missing_dirs(directory: Path) -> list[Path]:
    """``directory`` and those of its parents that do not exist yet, deepest first."""
    out = []
    for d in (Path(directory), *Path(directory).parents):
        if d.exists():
            break
        out.append(d)
    return out


def _remove_empty(dirs: list[Path]) -> None:
    """Remove each of ``dirs`` (deepest first) that is an empty directory; keep anything with files."""
    for d in dirs:
        try:
            d.rmdir()
        except OSError:
            pass


def _keep_partial(tmp: Path, final: Path) -> None:
    """Move a failed run's partial recording to ``seed<k>.partial/``; drop the rest of its temporary folder."""
    try:
        if tmp.is_dir() and (tmp / PARTIAL_EPISODE_FILE).is_file():
            for entry in tmp.iterdir():
                if entry.name != PARTIAL_EPISODE_FILE:
                    entry.unlink()
            with file_lock(lock_path(final)):
                partial = paths.partial_dir(final)
                replace_dir(tmp, partial)
        else:
            shutil.rmtree(tmp, ignore_errors=True)
    except OSError:
        shutil.rmtree(tmp, ignore_errors=True)


def _headline_metrics(metrics_out: dict, control_model, log: TrackingLog, cfg: dict) -> None:
    """Add the headline BFRs (final model, one step and windows) and rename the whole-episode open loop.

    ``bfr_*_sim`` (the final model simulated open loop over the whole episode) scores even the true
    model 0 on these open-loop-unstable arms, so it keeps its value under ``bfr_*_openloop_episode``.
    """
    failures = metrics_out.get("failures") or {}
    for joint in ("q", "qd"):
        if f"bfr_{joint}_sim" in metrics_out:
            metrics_out[f"bfr_{joint}_openloop_episode"] = metrics_out.pop(f"bfr_{joint}_sim")
        if f"bfr_{joint}_sim" in failures:
            failures[f"bfr_{joint}_openloop_episode"] = failures.pop(f"bfr_{joint}_sim")
    if control_model is None:
        for key in ("bfr_q_onestep_final", "bfr_qd_onestep_final"):
            metrics_out[key] = None
        return
    window = cfg["episode"]["sim_window_s"]
    headline = headline_bfr(control_model, log.q, log.qd, simulation_torque(log), log.q_next, log.qd_next, _period(cfg),
                            window)
    metrics_out.update(headline)
    # The headline BFRs count a failed prediction as the truth's mean (a finite penalty, with the failed
    # fraction beside it): they replace episode_metrics' windowed BFR and its failure. Only a BFR whose
    # every prediction failed could not be computed; it is null with its reason, like any failed metric.
    for key, fraction in (("bfr_q_onestep_final", "onestep_final_failed"), ("bfr_qd_onestep_final", "onestep_final_failed"),
                          ("bfr_q_window", "window_failed"), ("bfr_qd_window", "window_failed")):
        failures.pop(key, None)
        if headline.get(fraction, 0.0) >= 1.0:
            metrics_out[key] = None
            failures[key] = {"at_s": float(log.t[0]) if len(log.t) else 0.0,
                             "reason": "every prediction of the final model failed"}
    if failures:
        metrics_out["failures"] = failures
    else:
        metrics_out.pop("failures", None)


def _save_final_model(controller, control_model, out_dir: Path, spec: RunSpec, cfg: dict) -> str | None:
    """Checkpoint an adaptive run's final weights in ``final_model/``; its folder name, or None."""
    task, method, seed, model_method = spec.task, spec.method.name, spec.seed, spec.method.model_method
    if hasattr(controller, "save_parameters"):  # slotine-li: its parameter estimate, not a torch model
        if not controller.adaptive:
            return None
        controller.save_parameters(out_dir / warmstart.FINAL_MODEL_DIR, extra={
            "task": task, "method": method, "seed": int(seed), "kind": "final parameters of an adaptive run"})
        return warmstart.FINAL_MODEL_DIR
    model = getattr(controller, "source_model", None)
    if model is None or not getattr(controller, "adaptive", False) or not hasattr(model, "_set_out"):
        return None
    warmstart.save_final(model, control_model, out_dir, task, model_method,
                         extra={"seed": int(seed), "run_method": method, "init_from": cfg["control"].get("init_from", ""),
                                "kind": "final weights of an adaptive run"})
    return warmstart.FINAL_MODEL_DIR


def _simulate_final(control_model, cfg: dict, log: TrackingLog):
    """The final (fine-tuned) model simulated from the initial state under the episode's torques."""
    return simulate_final(control_model, cfg["initial"]["q"], cfg["initial"]["qd"], log)
