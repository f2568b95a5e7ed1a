"""Running the reproduction group by group through the sweep executor, with per-group timings.

A :class:`Runner` turns a group's :class:`~linn_bench.reproduction.plan.Job` list into sweep jobs,
runs those whose run directory is not complete (through :func:`linn_bench.sweeps.schedule.run_sweep`
on one local pool), reads every result back into its :class:`~linn_bench.reproduction.results.Results`
and records each group's wall time, machine load and counts.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any

from linn_bench.core import paths
from linn_bench.experiment import config
from linn_bench.experiment.run import EPISODE_FILE
from linn_bench.methods.registry import get_method
from linn_bench.reproduction.plan import GROUPS, Job
from linn_bench.reproduction.results import Results
from linn_bench.sweeps import executors
from linn_bench.sweeps import jobs as sweep_jobs
from linn_bench.sweeps.jobs import is_complete, read_result
from linn_bench.sweeps.cost import COLLECT_S, train_cost
from linn_bench.sweeps.schedule import estimate_wall_s, run_sweep
from linn_bench.sweeps.spec import GridBlock, SweepSpec


def _sweep_job(job: Job, results_dir: Path) -> sweep_jobs.Job:
    """The :class:`linn_bench.sweeps.jobs.Job` of a reproduction run (its configuration resolved now)."""
    overrides = job.run_overrides()
    cfg = config.resolve(job.task, job.method, overrides)
    chash = paths.config_hash(cfg)
    spec = get_method(job.method)
    train_key = None
    if spec.learned:
        train_key = paths.model_dir(results_dir, job.task, spec.model_method, job.seed, cfg).relative_to(results_dir).as_posix()
    run = paths.run_dir(results_dir, job.task, job.method, job.seed, cfg).relative_to(results_dir).as_posix()
    return sweep_jobs.Job(job.task, job.method, job.seed, overrides, overrides, cfg, chash, run, train_key)


def _group_spec(name: str, sjobs: list[sweep_jobs.Job]) -> SweepSpec:
    """A sweep spec naming the group (its table goes to ``sweeps/reproduction-<group>/``)."""
    keys: dict[str, list] = {}
    for j in sjobs:
        for k, v in j.overrides.items():
            values = keys.setdefault(k, [])
            if v not in values:
                values.append(v)
    tasks = tuple(dict.fromkeys(j.task for j in sjobs))
    methods = tuple(dict.fromkeys(j.method for j in sjobs))
    seeds = tuple(sorted({j.seed for j in sjobs}))
    return SweepSpec(name=f"reproduction-{name}", tasks=tasks, methods=methods, seeds=seeds, set={},
                           grid=(GridBlock(keys),), description=GROUPS.get(name, name))


def load_average() -> list[float] | None:
    """The 1, 5 and 15 min load averages (what ``uptime`` shows), or None where unknown."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on Linux
        return None


class Runner:
    """Runs groups of jobs through one sweep executor and keeps the results and the timings.

    Args:
        results_dir: root of the results tree.
        workers: pool size of the executor (made on first use).
        deadline: ``time.monotonic()`` after which no group starts anything, or None.
        report_only: start nothing; only read back complete runs.
        progress: progress on stderr.
    """

    def __init__(self, results_dir: Path, workers: int, deadline: float | None, report_only: bool,
                 progress: bool = True):
        self.results_dir = Path(results_dir).resolve()
        self.workers = workers
        self.deadline = deadline
        self.report_only = report_only
        self.progress = progress
        self.executor: executors.PoolExecutor | None = None
        self.res = Results()
        self.groups: list[dict[str, Any]] = []
        self.made_now: set[str] = set()   # run dirs run by this command
        self.seen: set[str] = set()       # run dirs of every group so far

    def _executor(self) -> executors.PoolExecutor:
        """The pool, started on first use."""
        if self.executor is None:
            self.executor = executors.PoolExecutor(self.workers)
        return self.executor

    def close(self) -> None:
        """Stop the pool if it was started."""
        if self.executor is not None:
            self.executor.close()
            self.executor = None

    def past_deadline(self) -> bool:
        """Whether the time budget has run out."""
        return self.deadline is not None and time.monotonic() > self.deadline

    def fits_budget(self, entry: dict[str, Any], sjobs: list[sweep_jobs.Job]) -> bool:
        """Whether the unfinished ``sjobs`` are estimated to finish within the budget left
        (:func:`linn_bench.sweeps.schedule.estimate_wall_s`); if not, the group is marked skipped."""
        if self.deadline is None:
            return True
        left = self.deadline - time.monotonic()
        estimate = estimate_wall_s(sjobs, self.results_dir, self.workers)
        if estimate <= left:
            return True
        entry["skipped_budget"] = True
        entry["skipped_reason"] = f"estimated {estimate:.0f} s, {max(left, 0.0):.0f} s of the budget left"
        if self.progress:
            print(f"reproduce: group {entry['group']} not started ({entry['skipped_reason']})", file=sys.stderr)
        return False

    def start_group(self, name: str) -> dict[str, Any]:
        """Open a group's timing entry (in :attr:`groups`); ``skipped_budget`` says whether it may start runs."""
        entry = {"group": name, "description": GROUPS.get(name, name), "workers": self.workers,
                 "load_before": load_average(),
                 "t0": time.perf_counter(), "started": time.strftime("%H:%M:%S", time.gmtime()),
                 "skipped_budget": bool(self.report_only or self.past_deadline()), "report_only": self.report_only}
        self.groups.append(entry)
        return entry

    def end_group(self, entry: dict[str, Any]) -> None:
        """Close a group's timing entry: wall time and load after."""
        entry["wall_s"] = round(time.perf_counter() - entry.pop("t0"), 2)
        entry["load_after"] = load_average()
        if self.progress:
            print(f"reproduce: group {entry['group']}: {entry['wall_s']:.0f} s "
                  f"(load {entry['load_before']} → {entry['load_after']})", file=sys.stderr)

    def run_group(self, name: str, jobs: list[Job], needs_episode: list[Job] = (),
                  entry: dict[str, Any] | None = None) -> dict[str, Any]:
        """Run the unfinished jobs of one group, then read every job's result back.

        Args:
            name: the group.
            jobs: its jobs.
            needs_episode: complete runs among ``jobs`` to run again if their episode file is missing.
            entry: the group's timing entry when :meth:`start_group` was called already.

        Returns:
            The group's timing entry.
        """
        entry = self.start_group(name) if entry is None else entry
        sjobs = {job: _sweep_job(job, self.results_dir) for job in jobs}
        unique: dict[str, Any] = {}
        for sj in sjobs.values():
            unique.setdefault(sj.run_dir, sj)
        complete = {rd for rd, sj in unique.items() if is_complete(self.results_dir, sj)}
        within = complete & self.seen
        entry.update(runs=len(unique), reused_before=len(complete - within), reused_within=len(within),
                     run_now=0, failed=0, models_trained=0, rerecorded=0)
        if (not entry["skipped_budget"] and len(complete) < len(unique)
                and self.fits_budget(entry, list(unique.values()))):
            # the group's table is the reproduction's own (sweeps/reproduction-<group>/): a --quick and
            # a full reproduction replace each other's
            report = run_sweep(_group_spec(name, list(unique.values())), self.results_dir, self._executor(),
                               progress=self.progress, command=f"linn-bench reproduce (group {name})",
                               jobs=list(unique.values()), replace=True)
            entry.update(run_now=report.done, failed=report.failed, models_trained=report.trained)
            entry["failures"] = [f"{f['kind']} {f['job']}: {f['error']}" for f in report.failures]
            self.made_now |= set(unique) - complete
        if not entry["skipped_budget"] and needs_episode:
            entry["rerecorded"] = self._rerecord([sjobs[j] for j in needs_episode])
        self.seen |= set(unique)
        for job, sj in sjobs.items():
            result = read_result(self.results_dir / sj.run_dir)
            if result is None:
                continue
            result["_run_dir"] = str(self.results_dir / sj.run_dir)
            result["_folder"] = str(self.results_dir)
            result["_reused"] = sj.run_dir not in self.made_now
            self.res.add(job, result)
        self.res.planned = len(self.seen)
        self.end_group(entry)
        return entry

    def _rerecord(self, sjobs: list[sweep_jobs.Job]) -> int:
        """Run again the complete runs whose ``episode.mcap`` is missing (a fresh clone holds their
        result.json, not their recordings): same configuration and seed, so the same numbers."""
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

    def ensure_models(self, jobs: list[Job], model_methods: tuple[str, ...] = ("linn", "linn-aug"),
                      entry: dict[str, Any] | None = None) -> int:
        """Train (through the executor) the models of ``jobs`` whose train.json is missing, for the
        model methods whose train.json the report reads (cheap fits); returns how many were trained.

        Nothing starts with ``--report-only``, past the budget, or when the trainings' estimated cost
        (:func:`linn_bench.sweeps.cost.train_cost`, plus a collection per missing dataset, over the
        workers) exceeds the budget left; ``entry`` (the group's timing entry) then says why."""
        todo: dict[str, Any] = {}
        for job in jobs:
            if get_method(job.method).model_method not in model_methods:
                continue
            sj = _sweep_job(job, self.results_dir)
            if sj.train_key and not (self.results_dir / sj.train_key / "train.json").is_file():
                todo.setdefault(sj.train_key, sj)
        if not todo or self.report_only or self.past_deadline():
            return 0
        if self.deadline is not None:
            datasets = {paths.dataset_path(self.results_dir, sj.task, sj.cfg["data"], sj.seed) for sj in todo.values()}
            estimate = (sum(train_cost(sj.cfg, get_method(sj.method).model_method) for sj in todo.values())
                        + COLLECT_S * sum(not d.is_file() for d in datasets)) / max(1, self.workers)
            left = self.deadline - time.monotonic()
            if estimate > left:
                reason = f"estimated {estimate:.0f} s, {max(left, 0.0):.0f} s of the budget left"
                if entry is not None:
                    entry.update(skipped_budget=True, skipped_reason=reason)
                if self.progress:
                    print(f"reproduce: {len(todo)} model trainings not started ({reason})", file=sys.stderr)
                return 0
        ex = self._executor()
        pending = [ex.submit("train", sj.payload(), [], self.results_dir) for sj in todo.values()]
        n = 0
        while pending:
            for handle, outcome in ex.wait(pending):
                pending.remove(handle)
                n += bool(outcome.get("ok"))
        return n
