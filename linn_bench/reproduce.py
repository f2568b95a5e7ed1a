"""``linn-bench reproduce``: the paper's experiments claim by claim, and the reproduction report.

Runs every experiment the claims need (seeds 0–2, the paper's settings, at the 10 ms and the 1 ms
control period when ``control.period`` is a setting), then writes ``REPRODUCTION.md`` (one row per
claim: the paper's statement and number, ours as mean ± std over seeds, a verdict with one line of
why, and the command that measures it) and paper-style figures into ``reproduction/``.

Stages, in a process pool: (0) every dataset is collected once; (1) the runs of the claims at their
default control period (each model is trained once, by the first run that needs it, under the
model cache's lock); (2) what depends on them (offline refit on the recorded closed-loop episodes,
warm starts from final weights); (3) the other control period, the beyond-the-paper presets and the
E1 gain study; then held-out scores, tables and figures in this process.

Each run variant writes into its own folder under ``<results>/reproduction-work/<variant>/`` whose
``models/`` and ``datasets/`` are links to one shared cache, so runs that differ only in their
control settings never overwrite each other and share their trained models.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime
import json
import math
import multiprocessing
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.errors import UsageError
from linn_bench.fileio import jsonable, write_bytes_atomically

WORK_DIR = "reproduction-work"
FIG_DIR = "reproduction"
REPORT = "REPRODUCTION.md"
PERIODS = (0.01, 0.001)
SEEDS = (0, 1, 2)


@dataclasses.dataclass(frozen=True)
class Job:
    """One tracking run: ``linn-bench run TASK --method METHOD --seed SEED --set K=V ...``.

    Attributes:
        variant: a name for the run's settings (its work folder); unique per (task, method, overrides).
        task, method, seed: the run.
        overrides: ``--set`` keys.
        duration: episode length (s).
    """

    variant: str
    task: str
    method: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    duration: float = 20.0

    @property
    def sets(self) -> dict[str, Any]:
        return dict(self.overrides)

    def command(self) -> str:
        parts = [f"linn-bench run {self.task} --method {self.method} --seed {self.seed}"]
        if self.duration != 20.0:
            parts.append(f"--duration {self.duration:g}")
        parts += [f"--set {k}={json.dumps(v)}" for k, v in self.overrides]
        return " ".join(parts)


def _sets(**kw: Any) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted((k.replace("__", "."), v) for k, v in kw.items()))


def has_period() -> bool:
    """True when ``control.period`` is a setting (the speed branch's work)."""
    from linn_bench import config

    return "period" in config.resolve("two_joint", "linn")["control"]


def _period_sets(period: float | None) -> tuple[tuple[str, Any], ...]:
    return () if period is None else (("control.period", period),)


def _pname(period: float | None) -> str:
    return "default" if period is None else f"{period * 1000:g}ms"


# ---------------------------------------------------------------------------------------------
# The plan


@dataclasses.dataclass
class Plan:
    """Every run of the reproduction, by purpose."""

    seeds: tuple[int, ...]
    duration: float
    periods: tuple[float | None, ...]
    quick: bool
    jobs: list[Job] = dataclasses.field(default_factory=list)
    train_overrides: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)

    def add(self, variant: str, task: str, method: str, sets: tuple = (), seeds: tuple[int, ...] | None = None,
            duration: float | None = None) -> None:
        extra = tuple(self.train_overrides.get(method, {}).items())
        for seed in seeds if seeds is not None else self.seeds:
            self.jobs.append(Job(variant, task, method, seed, tuple(sorted(sets + extra)),
                                 duration if duration is not None else self.duration))


#: E1 gain study grid (f, kappa, leak); crossed with the control periods and seeds.
GAIN_GRID = [(f, k, "zero") for f in (1.0, 5.0, 20.0) for k in (0.1, 0.01)] + [(1.0, 0.1, "offline"),
                                                                               (20.0, 0.01, "offline")]
V_VALUES = (1, 2, 4, 8)
TWO_JOINT_METHODS = ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle")
THREE_JOINT_METHODS = ("linn", "linn-offline", "oracle")


def make_plan(quick: bool = False, periods: tuple[float | None, ...] | None = None) -> Plan:
    """The runs of stage 2 (the refit / warm-start runs of stage 3 depend on their results)."""
    if periods is None:
        periods = PERIODS if has_period() else (None,)
    plan = Plan(seeds=(0,) if quick else SEEDS, duration=3.0 if quick else 20.0, periods=periods, quick=quick)
    if quick:  # short training: the machinery, not the paper's numbers
        short = {"train.epochs": 3, "train.patience": 0}
        plan.train_overrides = {m: short for m in ("linn-mlp", "linn-convex")}
    for period in periods:
        ps = _period_sets(period)
        for method in TWO_JOINT_METHODS:
            plan.add(f"paper-{_pname(period)}", "two_joint", method, ps)
        for method in THREE_JOINT_METHODS:
            plan.add(f"paper-{_pname(period)}", "three_joint", method, ps)
        # exact least squares on the paper's (undithered) three_joint data
        plan.add(f"lstsq-{_pname(period)}", "three_joint", "linn-offline", ps + (("train.solver", "lstsq"),))
        # beyond the paper: the identifiable preset (dither + exact least squares)
        for method in ("linn", "linn-offline"):
            plan.add(f"identifiable-{_pname(period)}", "three_joint", method, ps + (("data.preset", "identifiable"),))
    main_period = default_period_of("two_joint", "linn-convex", periods)
    for V in V_VALUES:
        if V != 4:
            plan.add(f"V{V}-{_pname(main_period)}", "two_joint", "linn-convex",
                     _period_sets(main_period) + (("model.V", V),))
    grid = GAIN_GRID[:2] if quick else GAIN_GRID
    for period in periods:
        for f, kappa, leak in grid:
            sets = _period_sets(period) + _sets(control__f=f, control__kappa=kappa, control__leak=leak,
                                                episode__record=False)
            plan.add(f"gain-f{f:g}-k{kappa:g}-{leak}-{_pname(period)}", "two_joint", "linn", sets)
    # cost: LNN and DeLaN trained briefly (seconds per epoch) and run briefly (µs per control step)
    epochs = {"lnn": 3 if quick else 20, "delan": 5 if quick else 100}
    for task in ("two_joint", "three_joint"):
        for method, n in epochs.items():
            plan.add("cost", task, method, _sets(train__epochs=n, episode__record=False), seeds=(0,), duration=2.0)
    return plan


def default_period_of(task: str, method: str, periods: tuple[float | None, ...]) -> float | None:
    """The period this method runs at by default (``control.toml``), if it is one of ``periods``."""
    from linn_bench import config

    value = config.resolve(task, method)["control"].get("period")
    return value if value in periods else periods[0]


# ---------------------------------------------------------------------------------------------
# Running


def _model_key(sets: dict[str, Any]) -> str:
    """A short name for the data/model/train overrides of a run (its model cache)."""
    import hashlib

    relevant = {k: v for k, v in sets.items() if k.split(".")[0] in ("data", "model", "train")}
    if not relevant:
        return "base"
    return hashlib.sha256(json.dumps(relevant, sort_keys=True).encode()).hexdigest()[:8]


def job_folder(root: Path, variant: str, sets: dict[str, Any]) -> Path:
    """``<root>/<variant>/<model key>/``, its ``models`` linked to ``<root>/_shared/models-<key>`` and
    its ``datasets`` to ``<root>/_shared/datasets``.

    The model cache has one folder per task, method and seed, so runs whose models differ (another
    solver, another V) must not share one; runs of the same model do, across variants.
    """
    key = _model_key(sets)
    folder = root / variant / key
    folder.mkdir(parents=True, exist_ok=True)
    for name, target in (("models", f"models-{key}"), ("datasets", "datasets")):
        shared = root / "_shared" / target
        shared.mkdir(parents=True, exist_ok=True)
        link = folder / name
        if not link.exists():
            try:
                link.symlink_to(os.path.relpath(shared, folder), target_is_directory=True)
            except FileExistsError:
                pass
    return folder


def _worker_init() -> None:
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    import torch

    torch.set_num_threads(1)


def _collect_job(args: tuple[str, dict, int, str]) -> dict:
    """Stage 0: collect (or reuse) one dataset, so that no two trainings collect it at once."""
    task, data_cfg, seed, root = args
    from linn_bench.data import get_dataset

    try:
        get_dataset(task, data_cfg, seed, job_folder(Path(root), "_train", {}), progress=False)
        return {"ok": True}
    except Exception as err:
        return {"ok": False, "error": f"{type(err).__name__}: {err}"}


def _dataset_keys(jobs: list[Job], root: Path) -> list[tuple[str, dict, int, str]]:
    from linn_bench import config
    from linn_bench.methods import get_method

    seen, out = set(), []
    for job in jobs:
        if not get_method(job.method).learned:
            continue
        cfg = config.resolve(job.task, job.method, job.sets)
        key = json.dumps([job.task, cfg["data"], job.seed], sort_keys=True)
        if key not in seen:
            seen.add(key)
            out.append((job.task, cfg["data"], job.seed, str(root)))
    return out


def _train_job(args: tuple[str, str, int, dict, str]) -> dict:
    """Stage 1: train (or reuse) the model of one run's configuration."""
    task, method, seed, sets, root = args
    from linn_bench import config, training
    from linn_bench.methods import get_method

    try:
        cfg = config.resolve(task, method, sets)
        spec = get_method(method)
        t0 = time.perf_counter()
        folder = job_folder(Path(root), "_train", sets)
        _, train_json = training.train_and_save(task, spec.model_method, seed, cfg, folder, progress=False)
        return {"ok": True, "train_json": train_json, "wall_s": time.perf_counter() - t0}
    except Exception as err:  # a failed training is a recorded result
        return {"ok": False, "error": f"{type(err).__name__}: {err}", "trace": traceback.format_exc(limit=3)}


def _run_job(args: tuple) -> dict | None:
    """Stage 2/3: one tracking run; returns its result (or the error that stopped it).

    A run whose run directory already holds a ``result.json`` (same configuration, same seed: an
    earlier, interrupted reproduction) is read back instead of run again.
    """
    job, root = args[:2]
    reuse_only = len(args) > 2 and args[2]
    from linn_bench import config, experiment, paths, warmstart

    folder = job_folder(Path(root), job.variant, job.sets)
    try:
        cfg = config.resolve(job.task, job.method, {**job.sets, "episode.duration": job.duration})
        warmstart.resolve_init(cfg)
        done = paths.run_dir(folder, job.task, job.method, job.seed, cfg) / "result.json"
        if not done.is_file() and reuse_only:
            # one configuration per (variant, task, method) in a job folder: an earlier code version's hash
            found = sorted((folder / "runs" / job.task / job.method).glob(f"*/seed{job.seed}/result.json"))
            done = found[0] if len(found) == 1 else done
        if done.is_file():
            try:
                result = json.loads(done.read_text())
                result["_reused"] = True
            except (OSError, ValueError):
                result = None
        else:
            result = None
        if result is None and reuse_only:
            return None
        if result is None:
            result = experiment.run(job.task, job.method, job.seed, job.sets, job.duration, folder, progress=False)
        result["_run_dir"] = str(folder / result["run_dir"])
        result["_folder"] = str(folder)
        return result
    except Exception as err:
        return {"status": "error", "error": f"{type(err).__name__}: {err}", "trace": traceback.format_exc(limit=4)}


def _tier(plan: Plan, job: Job) -> int:
    """Run order: 0 the paper's runs at their default period (then the refit and warm starts),
    1 the LNN / DeLaN costs, 2 the other period and the beyond-the-paper presets, 3 the V sweep
    (nine more Adam-trained models), 4 the gain study."""
    if job.variant.startswith("gain-"):
        return 4
    if job.variant.startswith("V"):
        return 3
    if job.variant == "cost":
        return 1
    if job.variant.startswith("paper-"):
        period = dict(job.overrides).get("control.period")
        return 0 if period == default_period_of(job.task, job.method, plan.periods) else 2
    return 2


def _longest_first(jobs: list[Job]) -> list[Job]:
    return sorted(jobs, key=lambda j: (dict(j.overrides).get("control.period", 0.01), j.task != "three_joint"))


def _run_into(res: "Results", pool, jobs: list[Job], root: Path, label: str, deadline: float | None,
              reuse_only: bool = False, keep_order: bool = False) -> None:
    ordered = list(jobs) if keep_order else _longest_first(jobs)
    items = [(j, str(root), reuse_only) for j in ordered]
    for job, result in zip(ordered, _map(pool, _run_job, items, label, deadline)):
        if result is not None:
            res.add(job, result)
    res.planned += len(jobs)


def _pool(workers: int):
    if workers <= 1:
        return None
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                                  initializer=_worker_init)


def _map(pool, fn, items: list, label: str, deadline: float | None = None) -> list:
    """``fn`` over ``items`` (in the pool when there is one), in order, with a progress line.

    Past ``deadline`` (a ``time.monotonic()`` value) no new item is started; the items that did not
    run are None.
    """
    out: list = [None] * len(items)
    t0 = time.perf_counter()

    def show(done: int) -> None:
        print(f"\r{label}: {done}/{len(items)} ({time.perf_counter() - t0:.0f} s)", end="", file=sys.stderr)

    if pool is None:
        for i, item in enumerate(items):
            if deadline is not None and time.monotonic() > deadline:
                break
            out[i] = fn(item)
            show(i + 1)
    else:
        futures = {pool.submit(fn, item): i for i, item in enumerate(items)}
        pending, done = set(futures), 0
        while pending:
            timeout = None if deadline is None else max(0.0, deadline - time.monotonic())
            finished, pending = concurrent.futures.wait(pending, timeout=timeout,
                                                        return_when=concurrent.futures.FIRST_COMPLETED)
            for fut in finished:
                if not fut.cancelled():
                    out[futures[fut]] = fut.result()
                    done += 1
            show(done)
            if deadline is not None and time.monotonic() > deadline and pending:
                for fut in pending:
                    fut.cancel()
                deadline = None  # wait for the ones already running
                pending = {f for f in pending if not f.cancelled()}
    print(file=sys.stderr)
    return out


def _train_keys(jobs: list[Job], root: Path) -> list[tuple[str, str, int, dict, str]]:
    """One training job per distinct model (task, model method, seed, data/model/train sections)."""
    from linn_bench import config
    from linn_bench.methods import get_method

    seen, out = set(), []
    for job in jobs:
        spec = get_method(job.method)
        if not spec.learned:
            continue
        cfg = config.resolve(job.task, job.method, job.sets)
        key = json.dumps([job.task, spec.model_method, job.seed, cfg["data"], cfg["model"], cfg["train"]], sort_keys=True)
        if key in seen:
            continue
        seen.add(key)
        sets = {k: v for k, v in job.sets.items() if k.split(".")[0] in ("data", "model", "train")}
        out.append((job.task, job.method, job.seed, sets, str(root)))
    return out


# ---------------------------------------------------------------------------------------------
# Results


class Results:
    """Results by (variant, task, method) → {seed: result}."""

    def __init__(self) -> None:
        self.by: dict[tuple[str, str, str], dict[int, dict]] = {}
        self.jobs: dict[tuple[str, str, str], Job] = {}
        self.planned = 0

    def add(self, job: Job, result: dict) -> None:
        self.by.setdefault((job.variant, job.task, job.method), {})[job.seed] = result
        self.jobs.setdefault((job.variant, job.task, job.method), job)

    def get(self, variant: str, task: str, method: str) -> dict[int, dict]:
        return self.by.get((variant, task, method), {})

    def command(self, variant: str, task: str, method: str) -> str:
        job = self.jobs.get((variant, task, method))
        if job is None:
            return "—"
        seeds = sorted(self.get(variant, task, method))
        cmd = job.command().replace(f"--seed {job.seed}", f"--seed {{{','.join(map(str, seeds))}}}" if len(seeds) > 1
                                    else f"--seed {job.seed}")
        return cmd


def metric(results: dict[int, dict], key: str, section: str = "metrics", ok_only: bool = True) -> np.ndarray:
    """(seeds, joints) array of one metric over the seeds (NaN where absent; diverged runs NaN if ok_only)."""
    rows = []
    for seed in sorted(results):
        r = results[seed]
        value = (r.get(section) or {}).get(key)
        if value is None or (ok_only and r.get("status") != "ok"):
            rows.append(None)
            continue
        rows.append(np.atleast_1d(np.asarray(value, dtype=float)))
    width = max((len(r) for r in rows if r is not None), default=1)
    return np.array([r if r is not None else np.full(width, np.nan) for r in rows]) if rows else np.full((0, 1), np.nan)


def ms(x: np.ndarray, fmt: str = ".3g") -> str:
    """Per-joint mean ± std (ddof = 1) over seeds, joints separated by " / "."""
    x = np.atleast_2d(np.asarray(x, dtype=float))
    if x.size == 0:
        return "—"
    parts = []
    for col in x.T:
        col = col[np.isfinite(col)]
        if not len(col):
            parts.append("—")
        elif len(col) == 1:
            parts.append(format(col[0], fmt))
        else:
            parts.append(f"{format(col.mean(), fmt)} ± {format(col.std(ddof=1), fmt)}")
    return " / ".join(parts)


def n_diverged(results: dict[int, dict]) -> tuple[int, int]:
    """(diverged or failed, total)."""
    return sum(r.get("status") != "ok" for r in results.values()), len(results)


def diverged_text(results: dict[int, dict]) -> str:
    bad = [r for r in results.values() if r.get("status") != "ok"]
    if not bad:
        return f"0/{len(results)} diverged"
    times = [r.get("diverged_at_s") for r in bad if r.get("diverged_at_s") is not None]
    when = f" (at {', '.join(f'{t:.2f}' for t in times)} s)" if times else ""
    errors = [r.get("error") for r in bad if r.get("status") == "error"]
    return f"{len(bad)}/{len(results)} diverged{when}" + (f"; error: {errors[0]}" if errors else "")


# ---------------------------------------------------------------------------------------------
# The reproduction


def reproduce(results_dir: Path = Path("results"), quick: bool = False, workers: int = 2,
              out_dir: Path | None = None, budget_min: float | None = None, report_only: bool = False) -> Path:
    """Run every experiment and write ``REPRODUCTION.md`` and ``reproduction/``.

    Args:
        results_dir: root of the results tree; runs go to ``<results_dir>/reproduction-work/``.
        quick: 1 seed, 3 s episodes, 3-epoch training of the Adam-trained models (tests).
        workers: process pool size.
        out_dir: where the report and figures go (default ``results_dir``).
        budget_min: after this many minutes no new run is started; the report is written from the
            runs that finished (it says how many), and a rerun picks up the rest from their run dirs.
        report_only: run nothing; write the report from the runs an earlier reproduction finished.

    Returns:
        The report's path.
    """
    t_start = time.perf_counter()
    deadline = None if budget_min is None else time.monotonic() + 60.0 * budget_min
    results_dir = Path(results_dir)
    out_dir = Path(out_dir) if out_dir is not None else results_dir
    root = results_dir / WORK_DIR
    root.mkdir(parents=True, exist_ok=True)
    plan = make_plan(quick)
    pool = None if report_only else _pool(workers)
    try:
        if report_only:
            collected = []
        else:
            collected = _map(pool, _collect_job, _dataset_keys(plan.jobs, root), "datasets", deadline)
        for t in collected:
            if t is not None and not t["ok"]:
                print(f"data collection failed: {t['error']}", file=sys.stderr)
        # Models are trained by the first run that needs them (under the cache's lock), so that the
        # runs of the claims, which come first, do not wait for the models of the later studies.
        trained: list[dict] = []
        early = [j for j in plan.jobs if _tier(plan, j) == 0]
        late = sorted((j for j in plan.jobs if _tier(plan, j) > 0), key=lambda j: _tier(plan, j))
        res = Results()
        _run_into(res, pool, early, root, "runs (paper settings)", deadline, report_only)
        stage3 = _closed_loop_jobs(plan, res, root)
        refits = []
        if stage3:
            specs = [{**spec, "reuse_only": report_only} for spec, _ in stage3]
            refits = [r for r in _map(pool, _refit_job, specs, "refit", deadline) if r is not None]
            _run_into(res, pool, _warm_jobs(plan, res, stage3, refits), root, "warm-start runs", deadline, report_only)
        _run_into(res, pool, late, root, "runs (costs, other period, presets, V sweep, gain study)", deadline,
                  report_only, keep_order=True)
    finally:
        if pool is not None:
            pool.shutdown()
    fig_dir = out_dir / FIG_DIR
    fig_dir.mkdir(parents=True, exist_ok=True)
    heldout = _heldout_scores(plan, res, root)
    elapsed = time.perf_counter() - t_start
    report = render_report(plan, res, refits, heldout, trained, elapsed, fig_dir, out_dir)
    summary = {"elapsed_s": elapsed, "quick": quick, "workers": workers, "periods": plan.periods,
               "seeds": plan.seeds, "duration": plan.duration,
               "runs": {f"{v}|{t}|{m}": {str(s): _slim(r) for s, r in d.items()} for (v, t, m), d in res.by.items()},
               "heldout": heldout, "refits": refits}
    write_bytes_atomically(fig_dir / "summary.json", json.dumps(jsonable(summary), indent=1).encode())
    path = out_dir / REPORT
    write_bytes_atomically(path, report.encode())
    return path


def _slim(result: dict) -> dict:
    """A result without its config and traceback (for summary.json)."""
    return {k: v for k, v in result.items() if k not in ("config", "trace")}


# --- stage 3: refit on closed-loop data and warm starts ----------------------------------------


def _main_period(plan: Plan, task: str, method: str) -> float | None:
    return default_period_of(task, method, plan.periods)


def _closed_loop_jobs(plan: Plan, res: Results, root: Path) -> list[tuple[dict | None, Job]]:
    """For each seed: a refit of three_joint linn on its adaptive run's episode (preset data + episode)."""
    period = _main_period(plan, "three_joint", "linn")
    variant = f"paper-{_pname(period)}"
    out = []
    for seed, result in sorted(res.get(variant, "three_joint", "linn").items()):
        run_dir = result.get("_run_dir")
        if not run_dir or not (Path(run_dir) / "episode.mcap").is_file():
            continue
        sets = dict(_period_sets(period))
        spec = {"task": "three_joint", "method": "linn", "seed": seed, "sets": {}, "episodes": [run_dir],
                "root": str(job_folder(root, "_train", {})), "out": str(root / "refit" / f"seed{seed}")}
        out.append((spec, Job(variant, "three_joint", "linn", seed, tuple(sets.items()), plan.duration)))
    return out


def _refit_job(spec: dict) -> dict | None:
    from linn_bench import config, refit

    done = Path(spec["out"]) / "train.json"
    if done.is_file():  # an earlier reproduction's refit
        try:
            return {"ok": True, "seed": spec["seed"], "folder": spec["out"], "train_json": json.loads(done.read_text())}
        except (OSError, ValueError):
            pass
    if spec.get("reuse_only"):
        return None
    try:
        cfg = config.resolve(spec["task"], spec["method"], spec["sets"])
        _, train_json, folder = refit.refit(spec["task"], spec["method"], spec["seed"], cfg,
                                            [Path(p) for p in spec["episodes"]], Path(spec["root"]),
                                            out_dir=Path(spec["out"]), progress=False)
        return {"ok": True, "seed": spec["seed"], "folder": str(folder), "train_json": train_json}
    except Exception as err:
        return {"ok": False, "seed": spec["seed"], "error": f"{type(err).__name__}: {err}"}


def _warm_jobs(plan: Plan, res: Results, stage3: list, refits: list[dict]) -> list[Job]:
    """Runs from the refit model (offline and adaptive) and from the adaptive run's final weights."""
    jobs = []
    by_seed = {r["seed"]: r for r in refits}
    for spec, base in stage3:
        ps = tuple(base.overrides)
        seed = base.seed
        refit_out = by_seed.get(seed, {})
        if refit_out.get("ok"):
            for method in ("linn-offline", "linn"):
                jobs.append(Job(f"refit-{_pname(_main_period(plan, 'three_joint', 'linn'))}", "three_joint", method,
                                seed, tuple(sorted(ps + (("control.init_from", refit_out["folder"]),))),
                                plan.duration))
        final = Path(spec["episodes"][0]) / "final_model"
        if final.is_dir():
            jobs.append(Job(f"warm-{_pname(_main_period(plan, 'three_joint', 'linn'))}", "three_joint", "linn-offline",
                            seed, tuple(sorted(ps + (("control.init_from", str(final.parent)),))), plan.duration))
    return jobs


# --- held-out closed-loop trajectory ----------------------------------------------------------


def _heldout_scores(plan: Plan, res: Results, root: Path) -> dict:
    """Headline BFRs on the dataset's held-out closed-loop trajectory (three_joint: T = 12 s)."""
    from linn_bench import checkpoint, config, metrics, training
    from linn_bench.data import get_dataset

    out: dict[str, dict[str, Any]] = {}
    for variant_prefix in ("paper", "refit", "warm"):
        for (variant, task, method), by_seed in res.by.items():
            if not variant.startswith(variant_prefix) or task != "three_joint" or method not in ("linn", "linn-offline"):
                continue
            for seed, result in by_seed.items():
                cfg = result.get("config")
                if cfg is None:
                    continue
                shared = Path(result.get("_folder", root))
                try:
                    data = get_dataset(task, cfg["data"], seed, shared, progress=False).part("test")
                    final = Path(result.get("_run_dir", "")) / "final_model"
                    if method == "linn" and final.is_dir():
                        model = checkpoint.load(final)
                    elif cfg["control"].get("init_from"):
                        from linn_bench import warmstart

                        model = warmstart.load_initial(cfg, task, "linn")
                    else:
                        model, _ = training.load_trained(task, "linn", seed, cfg, shared)
                    scores = metrics.dataset_headline_bfr(model.control_model(), data, cfg["episode"]["sim_window_s"])
                except Exception as err:
                    scores = {"error": f"{type(err).__name__}: {err}"}
                out.setdefault(f"{variant}|{task}|{method}", {})[str(seed)] = scores
    return out


def heldout(heldout_scores: dict, variant: str, method: str, key: str) -> np.ndarray:
    rows = []
    for seed, scores in sorted(heldout_scores.get(f"{variant}|three_joint|{method}", {}).items()):
        value = scores.get(key)
        rows.append(np.asarray(value, dtype=float) if value is not None else None)
    width = max((len(r) for r in rows if r is not None), default=1)
    return np.array([r if r is not None else np.full(width, np.nan) for r in rows]) if rows else np.full((0, 1), np.nan)


from linn_bench.reproduce_report import render_report  # noqa: E402  (the report lives in its own module)
