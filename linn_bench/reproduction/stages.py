"""The stages that start from earlier groups' results: the ``refit`` group and the held-out scores.

``refit``: one offline refit per seed of three_joint linn on the preset's data plus its adaptive
run's recorded episode (in a process pool of its own), then the runs that start from the refit model
and from the adaptive run's final weights (through the :class:`~linn_bench.reproduction.runner.Runner`).

``scores``: the headline BFRs of the three_joint models on the dataset's held-out closed-loop trajectory.
"""

from __future__ import annotations

import concurrent.futures
import json
import multiprocessing
import os
import sys
import traceback
from pathlib import Path
from typing import Any

from linn_bench.data import get_dataset
from linn_bench.experiment import config
from linn_bench.experiment.run import EPISODE_FILE
from linn_bench.metrics import episode as metrics
from linn_bench.reproduction.plan import Job, Plan, default_period_of, period_name, period_sets
from linn_bench.reproduction.results import Results
from linn_bench.reproduction.runner import Runner
from linn_bench.sweeps import executors
from linn_bench.training import checkpoint, refit, warmstart
from linn_bench.training import train as training

# --- the refit group: refit on closed-loop data and warm starts ---------------------------------


def _worker_init() -> None:
    """A refit worker: one thread for the numerical libraries and for torch."""
    os.environ.update(executors.THREAD_ENV)
    import torch  # a heavy dependency, loaded in the worker only

    torch.set_num_threads(1)


def _refit_specs(plan: Plan, res: Results, results_dir: Path) -> list[dict]:
    """One refit per seed: three_joint linn on the preset data plus its adaptive run's episode."""
    period = default_period_of("three_joint", "linn", plan.periods)
    out = []
    for seed, result in sorted(res.get(f"paper-{period_name(period)}", "three_joint", "linn").items()):
        run_dir = Path(result.get("_run_dir", ""))
        if not (run_dir / EPISODE_FILE).is_file() or not isinstance(result.get("config"), dict):
            continue
        cfg = result["config"]
        key = refit.refit_key("three_joint", "linn", seed, cfg, [run_dir])
        folder = refit.refit_dir(results_dir, "three_joint", "linn", seed, key)
        out.append({"task": "three_joint", "method": "linn", "seed": seed, "sets": {}, "episodes": [str(run_dir)],
                    "results_dir": str(results_dir), "folder": str(folder), "run_dir": str(run_dir)})
    return out


def _refit_job(spec: dict) -> dict:
    """Refit (or read back) one model; a failed fit is a recorded result."""
    done = Path(spec["folder"]) / "train.json"
    if done.is_file():
        try:
            return {"ok": True, "seed": spec["seed"], "folder": spec["folder"], "reused": True,
                    "train_json": json.loads(done.read_text())}
        except (OSError, ValueError):
            pass
    if spec.get("reuse_only"):
        return {"ok": False, "seed": spec["seed"], "error": "not refitted (report only or past the budget)"}
    try:
        cfg = config.resolve(spec["task"], spec["method"], spec["sets"])
        _, train_json, folder = refit.refit(spec["task"], spec["method"], spec["seed"], cfg,
                                            [Path(p) for p in spec["episodes"]], Path(spec["results_dir"]),
                                            progress=False)
        return {"ok": True, "seed": spec["seed"], "folder": str(folder), "reused": False, "train_json": train_json}
    except Exception as err:  # noqa: BLE001 - recorded, not raised
        return {"ok": False, "seed": spec["seed"], "error": f"{type(err).__name__}: {err}",
                "trace": traceback.format_exc(limit=3)}


def refit_stage(plan: Plan, runner: Runner) -> tuple[list[dict], list[Job]]:
    """The ``refit`` group: the refits (in a pool of their own), then the runs that start from them.

    Args:
        plan: the plan (its periods, duration and training overrides).
        runner: the runner, holding the ``paper`` group's results.

    Returns:
        The refits (one dict per seed: ``ok``, ``folder``, ``train_json`` or ``error``) and the runs
        made from them.
    """
    entry = runner.start_group("refit")
    specs = _refit_specs(plan, runner.res, runner.results_dir)
    reuse_only = entry["skipped_budget"]
    specs = [{**s, "reuse_only": reuse_only} for s in specs]
    todo = [s for s in specs if not (Path(s["folder"]) / "train.json").is_file() and not reuse_only]
    if len(todo) > 1 and runner.workers > 1:
        with concurrent.futures.ProcessPoolExecutor(min(runner.workers, len(todo)), initializer=_worker_init,
                                                    mp_context=multiprocessing.get_context("spawn")) as pool:
            fitted = {s["seed"]: r for s, r in zip(todo, pool.map(_refit_job, todo))}
    else:
        fitted = {s["seed"]: _refit_job(s) for s in todo}
    refits = [fitted.get(s["seed"]) or _refit_job(s) for s in specs]
    for r in refits:
        if not r.get("ok"):
            print(f"reproduce: refit seed {r['seed']}: {r.get('error')}", file=sys.stderr)
    entry["refits_fitted_now"] = sum(1 for r in refits if r.get("ok") and not r.get("reused"))
    entry["refits"] = len(refits)
    jobs = _warm_jobs(plan, specs, refits)
    runner.run_group("refit", jobs, entry=entry)
    return refits, jobs


def _warm_jobs(plan: Plan, specs: list[dict], refits: list[dict]) -> list[Job]:
    """Runs from the refit model (offline and adaptive) and from the adaptive run's final weights."""
    period = default_period_of("three_joint", "linn", plan.periods)
    ps = period_sets(period)
    extra = tuple(plan.train_overrides.get(("three_joint", "linn"), {}).items())
    by_seed = {r["seed"]: r for r in refits}
    jobs = []
    for spec in specs:
        seed = spec["seed"]
        if by_seed.get(seed, {}).get("ok"):
            for method in ("linn-offline", "linn"):
                jobs.append(Job("refit", f"refit-{period_name(period)}", "three_joint", method, seed,
                                tuple(sorted(ps + extra + (("control.init_from", by_seed[seed]["folder"]),))),
                                plan.duration))
        if (Path(spec["run_dir"]) / warmstart.FINAL_MODEL_DIR).is_dir():
            jobs.append(Job("refit", f"warm-{period_name(period)}", "three_joint", "linn-offline", seed,
                            tuple(sorted(ps + extra + (("control.init_from", spec["run_dir"]),))), plan.duration))
    return jobs


# --- held-out closed-loop trajectory ----------------------------------------------------------


def heldout_scores(res: Results, results_dir: Path) -> dict[str, dict[str, Any]]:
    """Headline BFRs on the dataset's held-out closed-loop trajectory (three_joint: T = 12 s).

    Args:
        res: the results (the paper, refit and warm-start runs of three_joint linn and linn-offline are scored).
        results_dir: root of the results tree (datasets and models).

    Returns:
        ``{"<variant>|<task>|<method>": {"<seed>": scores}}``; a model that cannot be scored has ``{"error": ...}``.
    """
    out: dict[str, dict[str, Any]] = {}
    for (variant, task, method), by_seed in res.by.items():
        if not variant.startswith(("paper", "refit", "warm")) or task != "three_joint" or method not in ("linn", "linn-offline"):
            continue
        for seed, result in by_seed.items():
            cfg = result.get("config")
            if cfg is None:
                continue
            try:
                data = get_dataset(task, cfg["data"], seed, results_dir, progress=False).part("test")
                final = Path(result.get("_run_dir", "")) / warmstart.FINAL_MODEL_DIR
                if method == "linn" and final.is_dir():
                    model = checkpoint.load(final)
                elif cfg["control"].get("init_from"):
                    model = warmstart.load_initial(cfg, task, "linn")
                else:
                    model, _ = training.load_trained(task, "linn", seed, cfg, results_dir)
                scores = metrics.dataset_headline_bfr(model.control_model(), data, cfg["episode"]["sim_window_s"])
            except Exception as err:  # noqa: BLE001 - a model that cannot be scored is a recorded result
                scores = {"error": f"{type(err).__name__}: {err}"}
            out.setdefault(f"{variant}|{task}|{method}", {})[str(seed)] = scores
    return out
