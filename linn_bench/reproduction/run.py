"""``linn-bench reproduce``: the paper's experiments claim by claim, and the reproduction report.

Runs every experiment the claims need (seeds 0–2, the paper's settings, at the 10 ms and the 1 ms
control period), then writes ``REPRODUCTION.md`` (one row per claim: the paper's statement and
number, ours as mean ± std over seeds, a verdict with one line of why, and the command that
measures it) and paper-style figures into ``reproduction/``.

Every run is an ordinary run directory of the results tree (``runs/<task>/<method>/<config
hash>/seed<k>/``) and every model an entry of its model cache, so the runs of the benchmark sweep
(``linn-bench sweep benchmark``: every method's default configuration) are the reproduction's
``paper`` runs and are read back, not run again, and a run two groups share is run once. The runs go
through the sweep executor (:func:`linn_bench.sweeps.sweep.run_sweep`, a local pool of ``--workers``
processes) group by group, in this order:

``paper``    the paper's experiments at their defaults (= the benchmark's runs of these methods);
``period``   every paper experiment at the other control period;
``presets``  three_joint: exact least squares on the paper's data, and the ``identifiable`` preset;
``vsweep``   E4 with V = 1, 2, 8 (V = 4 is the paper run);
``gains``    the E1 gain study (f, κ, leak, control period) beyond the paper;
``refit``    the offline refit on the adaptive three_joint episodes, and runs from it and from the
             adaptive runs' final weights;
``scores``   held-out identification scores (and any model whose train.json the report reads);
``report``   the report and its figures.

Each group's wall time, machine load and counts (runs reused from before this command, runs shared
with an earlier group, runs run now, models trained) go into ``reproduction/summary.json`` and the
report. After ``--budget-min`` minutes no new group starts (a group past it only reads back runs
that are complete); ``--report-only`` starts nothing.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import json
import multiprocessing
import os
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.fileio import jsonable, write_bytes_atomically

FIG_DIR = "reproduction"
REPORT = "REPRODUCTION.md"
PERIODS = (0.01, 0.001)
SEEDS = (0, 1, 2)
DURATION = 20.0  # the default episode (s): runs of this length share the benchmark's run directories

#: The paper's methods per arm (the ``paper`` group; with lnn and delan for the cost claim).
PAPER_METHODS = {"two_joint": ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle", "lnn", "delan"),
                 "three_joint": ("linn", "linn-offline", "oracle", "lnn", "delan")}
#: The methods reported at both control periods.
TWO_JOINT_METHODS = ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle")
THREE_JOINT_METHODS = ("linn", "linn-offline", "oracle")
V_VALUES = (1, 2, 4, 8)
#: The E1 gain study, per control period: (f, kappa, leak). Chosen from a seed-0 scan (20 s episodes):
#: at 10 ms f in {1, 3, 10, 20, 50, 100} x kappa in {0.1, 0.01, 0.001} x leak in {zero, offline}; at
#: 1 ms f in {1, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000} (kappa 0.01) and f in {200, 500} at
#: kappa 0.1 with both leaks. kappa = 0.001 tracks as 0.01; the leak matters only at kappa = 0.1; the
#: reference is lost from f = 50 at 10 ms and f = 5000 at 1 ms (one point each marks that edge).
GAIN_GRID: dict[float, list[tuple[float, float, str]]] = {
    0.01: [(1.0, 0.1, "zero"), (1.0, 0.01, "zero"), (3.0, 0.01, "zero"), (10.0, 0.1, "zero"), (10.0, 0.01, "zero"),
           (20.0, 0.1, "zero"), (20.0, 0.01, "zero"), (50.0, 0.01, "zero"), (1.0, 0.1, "offline"),
           (10.0, 0.1, "offline")],
    0.001: [(1.0, 0.1, "zero"), (1.0, 0.01, "zero"), (10.0, 0.01, "zero"), (100.0, 0.01, "zero"),
            (500.0, 0.01, "zero"), (2000.0, 0.01, "zero"), (5000.0, 0.01, "zero"), (500.0, 0.1, "zero"),
            (500.0, 0.1, "offline"), (2000.0, 0.01, "offline")],
}
QUICK_GAIN_GRID = {0.01: [(1.0, 0.1, "zero"), (20.0, 0.01, "zero")], 0.001: [(20.0, 0.01, "zero")]}
#: Adam-trained models whose epochs ``--quick`` cuts to a few (the machinery, not the numbers).
QUICK_TRAIN = {(t, m): {"train.epochs": 3, "train.patience": 0} for t in ("two_joint", "three_joint")
               for m in ("linn-mlp", "linn-convex")} | {("three_joint", "linn"): {"train.epochs": 30, "train.patience": 0}}
#: ``--quick`` leaves LNN and DeLaN out (claim 13 is then not testable): their training dominates it.
QUICK_SKIP = ("lnn", "delan")
GROUPS: dict[str, str] = {
    "paper": "the paper's experiments at their default settings (the benchmark sweep's runs of these methods)",
    "period": "every paper experiment at the other control period",
    "presets": "three_joint: exact least squares on the paper's data; the identifiable preset (both periods)",
    "vsweep": "E4 (linn-convex) with V = 1, 2, 8; V = 4 is the paper run",
    "gains": "E1 gain study (f, κ, leak, control period)",
    "refit": "refit on the adaptive three_joint episodes; runs from the refit and from the final weights",
    "scores": "held-out identification scores (and models whose train.json the report reads)",
    "report": "the report and the figures",
}


@dataclasses.dataclass(frozen=True)
class Job:
    """One tracking run: ``linn-bench run TASK --method METHOD --seed SEED [--duration D] --set K=V ...``.

    Attributes:
        group: the group it belongs to (:data:`GROUPS`).
        variant: a name for the run's settings in the report (e.g. ``paper-10ms``, ``V8-10ms``).
        task, method, seed: the run.
        overrides: ``--set`` keys.
        duration: episode length (s).
    """

    group: str
    variant: str
    task: str
    method: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    duration: float = DURATION

    @property
    def sets(self) -> dict[str, Any]:
        return dict(self.overrides)

    def run_overrides(self) -> dict[str, Any]:
        """The overrides the run gets (the duration among them when it is not the default)."""
        out = self.sets
        if self.duration != DURATION:
            out["episode.duration"] = self.duration
        return out

    def command(self) -> str:
        parts = [f"linn-bench run {self.task} --method {self.method} --seed {self.seed}"]
        if self.duration != DURATION:
            parts.append(f"--duration {self.duration:g}")
        parts += [f"--set {k}={json.dumps(v)}" for k, v in self.overrides if not k.startswith("train.")]
        return " ".join(parts)


def _sets(**kw: Any) -> tuple[tuple[str, Any], ...]:
    return tuple(sorted((k.replace("__", "."), v) for k, v in kw.items()))


def _period_sets(period: float | None) -> tuple[tuple[str, Any], ...]:
    return () if period is None else (("control.period", period),)


def _pname(period: float | None) -> str:
    return "default" if period is None else f"{period * 1000:g}ms"


def gain_variant(f: float, kappa: float, leak: str, period: float | None) -> str:
    return f"gain-f{f:g}-k{kappa:g}-{leak}-{_pname(period)}"


def default_period_of(task: str, method: str, periods: tuple[float | None, ...]) -> float | None:
    """The period this method runs at by default (``control.toml``), if it is one of ``periods``."""
    from linn_bench.experiment import config

    value = config.resolve(task, method)["control"].get("period")
    return value if value in periods else periods[0]


# ---------------------------------------------------------------------------------------------
# The plan


@dataclasses.dataclass
class Plan:
    """Every run of the reproduction but those that depend on earlier results (the refit group)."""

    seeds: tuple[int, ...]
    duration: float
    periods: tuple[float | None, ...]
    quick: bool
    jobs: list[Job] = dataclasses.field(default_factory=list)
    #: extra ``--set`` keys per (task, model method), e.g. ``--quick``'s short trainings
    train_overrides: dict[tuple[str, str], dict[str, Any]] = dataclasses.field(default_factory=dict)
    gain_grid: dict[float, list[tuple[float, float, str]]] = dataclasses.field(default_factory=dict)

    def add(self, group: str, variant: str, task: str, method: str, sets: tuple = (),
            seeds: tuple[int, ...] | None = None) -> None:
        from linn_bench.methods.registry import get_method

        extra = tuple(self.train_overrides.get((task, get_method(method).model_method), {}).items())
        for seed in seeds if seeds is not None else self.seeds:
            self.jobs.append(Job(group, variant, task, method, seed, tuple(sorted(sets + extra)), self.duration))

    def group(self, name: str) -> list[Job]:
        return [j for j in self.jobs if j.group == name]


def make_plan(quick: bool = False) -> Plan:
    """The runs of every group but ``refit`` (whose runs start from the ``paper`` group's results)."""
    periods = PERIODS
    plan = Plan(seeds=(0,) if quick else SEEDS, duration=3.0 if quick else DURATION, periods=periods, quick=quick,
                train_overrides=QUICK_TRAIN if quick else {}, gain_grid=QUICK_GAIN_GRID if quick else GAIN_GRID)
    for task, methods in PAPER_METHODS.items():
        for method in methods:
            if quick and method in QUICK_SKIP:
                continue
            p = default_period_of(task, method, periods)
            plan.add("paper", f"paper-{_pname(p)}", task, method, _period_sets(p))
    for task, methods in (("two_joint", TWO_JOINT_METHODS), ("three_joint", THREE_JOINT_METHODS)):
        for method in methods:
            for p in periods:
                if p != default_period_of(task, method, periods):
                    plan.add("period", f"paper-{_pname(p)}", task, method, _period_sets(p))
    for p in periods:
        ps = _period_sets(p)
        # exact least squares on the paper's (undithered) three_joint data
        plan.add("presets", f"lstsq-{_pname(p)}", "three_joint", "linn-offline", ps + (("train.solver", "lstsq"),))
        # beyond the paper: the identifiable preset (dither + exact least squares)
        for method in ("linn", "linn-offline"):
            plan.add("presets", f"identifiable-{_pname(p)}", "three_joint", method, ps + (("data.preset", "identifiable"),))
    pV = default_period_of("two_joint", "linn-convex", periods)
    for V in V_VALUES:
        if V != 4:
            plan.add("vsweep", f"V{V}-{_pname(pV)}", "two_joint", "linn-convex", _period_sets(pV) + (("model.V", V),))
    for p, grid in plan.gain_grid.items():
        for f, kappa, leak in grid:
            sets = _period_sets(p) + _sets(control__f=f, control__kappa=kappa, control__leak=leak,
                                           episode__record=False)
            plan.add("gains", gain_variant(f, kappa, leak, p), "two_joint", "linn", sets)
    return plan


def episode_jobs(plan: Plan) -> list[Job]:
    """The ``paper`` runs whose recorded episode the reproduction reads: the adaptive three_joint runs
    (the refit), and seed 0 of E1–E4 and of three_joint linn (the figures)."""
    out = []
    first = min(plan.seeds)
    for job in plan.group("paper"):
        if job.task == "three_joint" and job.method == "linn":
            out.append(job)
        elif job.seed == first and job.task == "two_joint" and job.method in ("linn", "linn-mlp", "linn-aug", "linn-convex"):
            out.append(job)
    return out


# ---------------------------------------------------------------------------------------------
# Running, group by group, through the sweep executor


def _sweep_job(job: Job, results_dir: Path):
    """The :class:`linn_bench.sweeps.sweep.Job` of a reproduction run (its configuration resolved now)."""
    from linn_bench.core import paths
    from linn_bench.experiment import config
    from linn_bench.methods.registry import get_method
    from linn_bench.sweeps import sweep

    overrides = job.run_overrides()
    cfg = config.resolve(job.task, job.method, overrides)
    chash = paths.config_hash(cfg)
    spec = get_method(job.method)
    train_key = None
    if spec.learned:
        train_key = paths.model_dir(results_dir, job.task, spec.model_method, job.seed, cfg).relative_to(results_dir).as_posix()
    run = paths.run_dir(results_dir, job.task, job.method, job.seed, cfg).relative_to(results_dir).as_posix()
    return sweep.Job(job.task, job.method, job.seed, overrides, overrides, cfg, chash, run, train_key)


def _group_spec(name: str, sjobs: list):
    """A sweep spec naming the group (its table goes to ``sweeps/reproduction-<group>/``)."""
    from linn_bench.sweeps import sweep

    keys: dict[str, list] = {}
    for j in sjobs:
        for k, v in j.overrides.items():
            values = keys.setdefault(k, [])
            if v not in values:
                values.append(v)
    tasks = tuple(dict.fromkeys(j.task for j in sjobs))
    methods = tuple(dict.fromkeys(j.method for j in sjobs))
    seeds = tuple(sorted({j.seed for j in sjobs}))
    return sweep.SweepSpec(name=f"reproduction-{name}", tasks=tasks, methods=methods, seeds=seeds, set={},
                           grid=(sweep.GridBlock(keys),), description=GROUPS.get(name, name))


def load_average() -> list[float] | None:
    """The 1, 5 and 15 min load averages (what ``uptime`` shows), or None where unknown."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on Linux
        return None


class Runner:
    """Runs groups of jobs through one sweep executor and keeps the results and the timings."""

    def __init__(self, results_dir: Path, workers: int, deadline: float | None, report_only: bool,
                 progress: bool = True):
        self.results_dir = Path(results_dir).resolve()
        self.workers = workers
        self.deadline = deadline
        self.report_only = report_only
        self.progress = progress
        self.executor = None
        self.res = Results()
        self.groups: list[dict[str, Any]] = []
        self.made_now: set[str] = set()   # run dirs run by this command
        self.seen: set[str] = set()       # run dirs of every group so far

    def _executor(self):
        if self.executor is None:
            from linn_bench.sweeps import executors

            self.executor = executors.PoolExecutor(self.workers)
        return self.executor

    def close(self) -> None:
        if self.executor is not None:
            self.executor.close()
            self.executor = None

    def past_deadline(self) -> bool:
        return self.deadline is not None and time.monotonic() > self.deadline

    def start_group(self, name: str) -> dict[str, Any]:
        entry = {"group": name, "description": GROUPS.get(name, name), "workers": self.workers,
                 "load_before": load_average(),
                 "t0": time.perf_counter(), "started": time.strftime("%H:%M:%S", time.gmtime()),
                 "skipped_budget": bool(self.report_only or self.past_deadline())}
        self.groups.append(entry)
        return entry

    def end_group(self, entry: dict[str, Any]) -> None:
        entry["wall_s"] = round(time.perf_counter() - entry.pop("t0"), 2)
        entry["load_after"] = load_average()
        if self.progress:
            print(f"reproduce: group {entry['group']}: {entry['wall_s']:.0f} s "
                  f"(load {entry['load_before']} → {entry['load_after']})", file=sys.stderr)

    def run_group(self, name: str, jobs: list[Job], needs_episode: list[Job] = (),
                  entry: dict[str, Any] | None = None) -> dict[str, Any]:
        """Run the unfinished jobs of one group (and re-record ``needs_episode`` runs lacking their
        episode file), then read every job's result back.

        ``entry``: the group's timing entry when :meth:`start_group` was called already.
        """
        from linn_bench.sweeps import sweep

        entry = self.start_group(name) if entry is None else entry
        sjobs = {job: _sweep_job(job, self.results_dir) for job in jobs}
        unique: dict[str, Any] = {}
        for sj in sjobs.values():
            unique.setdefault(sj.run_dir, sj)
        complete = {rd for rd, sj in unique.items() if sweep.is_complete(self.results_dir, sj)}
        within = complete & self.seen
        entry.update(runs=len(unique), reused_before=len(complete - within), reused_within=len(within),
                     run_now=0, failed=0, models_trained=0, rerecorded=0)
        if not entry["skipped_budget"] and len(complete) < len(unique):
            report = sweep.run_sweep(_group_spec(name, list(unique.values())), self.results_dir, self._executor(),
                                     progress=self.progress, command=f"linn-bench reproduce (group {name})",
                                     jobs=list(unique.values()))
            entry.update(run_now=report.done, failed=report.failed, models_trained=report.trained)
            entry["failures"] = [f"{f['kind']} {f['job']}: {f['error']}" for f in report.failures]
            self.made_now |= set(unique) - complete
        if not entry["skipped_budget"] and needs_episode:
            entry["rerecorded"] = self._rerecord([sjobs[j] for j in needs_episode])
        self.seen |= set(unique)
        for job, sj in sjobs.items():
            result = sweep.read_result(self.results_dir / sj.run_dir)
            if result is None:
                continue
            result["_run_dir"] = str(self.results_dir / sj.run_dir)
            result["_folder"] = str(self.results_dir)
            result["_reused"] = sj.run_dir not in self.made_now
            self.res.add(job, result)
        self.res.planned = len(self.seen)
        self.end_group(entry)
        return entry

    def _rerecord(self, sjobs: list) -> int:
        """Run again the complete runs whose ``episode.mcap`` is missing (a fresh clone holds their
        result.json, not their recordings): same configuration and seed, so the same numbers."""
        from linn_bench.experiment.run import EPISODE_FILE

        todo = [sj for sj in sjobs if (self.results_dir / sj.run_dir / "result.json").is_file()
                and not (self.results_dir / sj.run_dir / EPISODE_FILE).is_file()]
        if not todo:
            return 0
        ex = self._executor()
        handles = {ex.submit("run", sj.payload(), [sj.train_key] if sj.train_key else [], self.results_dir): sj
                   for sj in todo}
        pending = list(handles)
        if self.progress:
            print(f"reproduce: re-recording {len(todo)} complete runs whose episode.mcap is missing "
                  "(their models are trained if the cache lacks them)", file=sys.stderr)
        while pending:
            for handle, outcome in ex.wait(pending):
                pending.remove(handle)
                if not outcome["ok"]:
                    print(f"reproduce: re-recording {handles[handle].run_dir} failed: {outcome.get('error')}",
                          file=sys.stderr)
        self.made_now |= {sj.run_dir for sj in todo}
        return len(todo)

    def ensure_models(self, jobs: list[Job], model_methods: tuple[str, ...] = ("linn", "linn-aug")) -> int:
        """Train (through the executor) the models of ``jobs`` whose train.json is missing, for the
        model methods whose train.json the report reads (cheap fits); returns how many were trained."""
        from linn_bench.methods.registry import get_method

        todo: dict[str, Any] = {}
        for job in jobs:
            if get_method(job.method).model_method not in model_methods:
                continue
            sj = _sweep_job(job, self.results_dir)
            if sj.train_key and not (self.results_dir / sj.train_key / "train.json").is_file():
                todo.setdefault(sj.train_key, sj)
        if not todo or self.report_only:
            return 0
        ex = self._executor()
        pending = [ex.submit("train", sj.payload(), [], self.results_dir) for sj in todo.values()]
        n = 0
        while pending:
            for handle, outcome in ex.wait(pending):
                pending.remove(handle)
                n += bool(outcome.get("ok"))
        return n


def _worker_init() -> None:
    from linn_bench.sweeps import executors

    os.environ.update(executors.THREAD_ENV)
    import torch

    torch.set_num_threads(1)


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
        return job.command().replace(f"--seed {job.seed}", f"--seed {{{','.join(map(str, seeds))}}}" if len(seeds) > 1
                                     else f"--seed {job.seed}")

    def n_runs(self) -> int:
        return len({r.get("_run_dir") for d in self.by.values() for r in d.values()})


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
              out_dir: Path | None = None, budget_min: float | None = None, report_only: bool = False,
              progress: bool = True) -> Path:
    """Run every experiment and write ``REPRODUCTION.md`` and ``reproduction/``.

    Args:
        results_dir: root of the results tree (the benchmark's: its runs and models are reused).
        quick: 1 seed, 3 s episodes, short training of the Adam-trained models, no LNN/DeLaN (tests).
        workers: sweep executor pool size.
        out_dir: where the report and figures go (default ``results_dir``).
        budget_min: after this many minutes no new group starts; the report is written from the runs
            that finished (it says how many), and a rerun picks up the rest from their run dirs.
        report_only: run nothing; write the report from the runs that are complete.
        progress: progress on stderr.

    Returns:
        The report's path.
    """
    t_start = time.perf_counter()
    deadline = None if budget_min is None else time.monotonic() + 60.0 * budget_min
    results_dir = Path(results_dir)
    out_dir = Path(out_dir) if out_dir is not None else results_dir
    plan = make_plan(quick)
    runner = Runner(results_dir, workers, deadline, report_only, progress)
    refits: list[dict] = []
    try:
        runner.run_group("paper", plan.group("paper"), needs_episode=episode_jobs(plan))
        for name in ("period", "presets", "vsweep", "gains"):
            runner.run_group(name, plan.group(name))
        refits, _ = _refit_stage(plan, runner)
        entry = runner.start_group("scores")
        entry["models_trained"] = runner.ensure_models([j for j in plan.jobs if j.group in ("paper", "period", "presets")])
    finally:
        runner.close()
    heldout = _heldout_scores(runner.res, runner.results_dir)
    runner.end_group(entry)
    from linn_bench.reproduction.report import make_figures, render_report

    fig_dir = out_dir / FIG_DIR
    fig_dir.mkdir(parents=True, exist_ok=True)
    entry = runner.start_group("report")
    figs = make_figures(plan, runner.res, refits, heldout, fig_dir)
    runner.end_group(entry)
    elapsed = time.perf_counter() - t_start
    report = render_report(plan, runner.res, refits, heldout, runner.groups, elapsed, figs)
    summary = {"elapsed_s": elapsed, "quick": quick, "workers": workers, "periods": plan.periods,
               "seeds": plan.seeds, "duration": plan.duration, "groups": runner.groups,
               "runs": {f"{v}|{t}|{m}": {str(s): _slim(r) for s, r in d.items()} for (v, t, m), d in runner.res.by.items()},
               "heldout": heldout, "refits": refits}
    write_bytes_atomically(fig_dir / "summary.json", json.dumps(jsonable(summary), indent=1).encode())
    path = out_dir / REPORT
    write_bytes_atomically(path, report.encode())
    return path


def _slim(result: dict) -> dict:
    """A result without its config and traceback (for summary.json)."""
    return {k: v for k, v in result.items() if k not in ("config", "trace")}


# --- the refit group: refit on closed-loop data and warm starts ---------------------------------


def _refit_specs(plan: Plan, res: Results, results_dir: Path) -> list[dict]:
    """One refit per seed: three_joint linn on the preset data plus its adaptive run's episode."""
    from linn_bench.experiment.run import EPISODE_FILE
    from linn_bench.training import refit

    period = default_period_of("three_joint", "linn", plan.periods)
    out = []
    for seed, result in sorted(res.get(f"paper-{_pname(period)}", "three_joint", "linn").items()):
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
    from linn_bench.experiment import config
    from linn_bench.training import refit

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


def _refit_stage(plan: Plan, runner: Runner) -> tuple[list[dict], list[Job]]:
    """The ``refit`` group: the refits (in a pool of their own), then the runs that start from them."""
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
    from linn_bench.training import warmstart

    period = default_period_of("three_joint", "linn", plan.periods)
    ps = _period_sets(period)
    extra = tuple(plan.train_overrides.get(("three_joint", "linn"), {}).items())
    by_seed = {r["seed"]: r for r in refits}
    jobs = []
    for spec in specs:
        seed = spec["seed"]
        if by_seed.get(seed, {}).get("ok"):
            for method in ("linn-offline", "linn"):
                jobs.append(Job("refit", f"refit-{_pname(period)}", "three_joint", method, seed,
                                tuple(sorted(ps + extra + (("control.init_from", by_seed[seed]["folder"]),))),
                                plan.duration))
        if (Path(spec["run_dir"]) / warmstart.FINAL_MODEL_DIR).is_dir():
            jobs.append(Job("refit", f"warm-{_pname(period)}", "three_joint", "linn-offline", seed,
                            tuple(sorted(ps + extra + (("control.init_from", spec["run_dir"]),))), plan.duration))
    return jobs


# --- held-out closed-loop trajectory ----------------------------------------------------------


def _heldout_scores(res: Results, results_dir: Path) -> dict:
    """Headline BFRs on the dataset's held-out closed-loop trajectory (three_joint: T = 12 s)."""
    from linn_bench.data import get_dataset
    from linn_bench.metrics import episode as metrics
    from linn_bench.training import checkpoint, warmstart
    from linn_bench.training import train as training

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


def heldout(heldout_scores: dict, variant: str, method: str, key: str) -> np.ndarray:
    rows = []
    for seed, scores in sorted(heldout_scores.get(f"{variant}|three_joint|{method}", {}).items()):
        value = scores.get(key)
        rows.append(np.asarray(value, dtype=float) if value is not None else None)
    width = max((len(r) for r in rows if r is not None), default=1)
    return np.array([r if r is not None else np.full(width, np.nan) for r in rows]) if rows else np.full((0, 1), np.nan)
