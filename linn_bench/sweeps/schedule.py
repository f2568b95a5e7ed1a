"""Running a sweep: plan its tasks, keep the executor's slots busy, write its table.

:func:`run_sweep`

1. takes every job's configuration resolved up front (:func:`linn_bench.sweeps.jobs.expand`: a bad
   spec is a one-line error before anything runs);
2. skips jobs whose run directory holds a complete ``result.json`` with the same config hash (resume);
3. trains every model the remaining jobs need, once per model cache entry (task, model method, seed
   and the data + model + train sections), longest first (:mod:`linn_bench.sweeps.cost`); a run
   starts as soon as its model exists;
4. records a job that raises as failed (with its error) and goes on; when the sweep itself is
   stopped (Ctrl-C, SIGTERM), the jobs running then are recorded as ``interrupted`` and the others
   as ``not run``;
5. writes ``<results>/sweeps/<name>/runs.csv`` and ``runs.parquet`` (one row per job) and
   ``sweep.json`` (the spec, the base value of every grid key per task, failures, timings; see
   :mod:`linn_bench.sweeps.table`).

The executors (:mod:`linn_bench.sweeps.executors`) only run ``execute(kind, payload, results_dir)``.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from linn_bench.core import paths
from linn_bench.methods.registry import get_method
from linn_bench.reports import leaderboard
from linn_bench.sweeps import executors
from linn_bench.sweeps.cost import COLLECT_S, run_cost, train_cost
from linn_bench.sweeps.jobs import Job, expand, is_complete
from linn_bench.sweeps.spec import SweepSpec
from linn_bench.sweeps.table import check_same_spec, write_table

#: Ties (equal chains) go to the task that unlocks others: datasets, then models, then runs.
_KIND_ORDER = {"collect": 0, "train": 1, "run": 2}


@dataclasses.dataclass
class Task:
    """A unit the scheduler hands to an executor: a dataset collection, a training or a run.

    Attributes:
        kind: ``collect``, ``train`` or ``run``.
        key: what it makes, relative to the results directory (dataset file, model cache entry, run directory).
        payload: what the worker needs (:meth:`linn_bench.sweeps.jobs.Job.payload`).
        cost: its estimated seconds (:mod:`linn_bench.sweeps.cost`).
        needs: the key of the task that must finish first, or None.
        inputs: the files or folders under the results directory it reads (shipped by a Ray executor).
        chain: its cost plus the longest chain of the tasks that need it (set by :func:`_set_chain_costs`).
    """

    kind: str
    key: str
    payload: dict[str, Any]
    cost: float
    needs: str | None = None
    inputs: list[str] = dataclasses.field(default_factory=list)
    chain: float = 0.0


@dataclasses.dataclass
class SweepReport:
    """What :func:`run_sweep` did."""

    name: str
    jobs: int
    skipped: int
    done: int
    failed: int
    trained: int
    wall_s: float
    table_csv: Path
    table_parquet: Path
    failures: list[dict[str, Any]]


def run_sweep(spec: SweepSpec, results_dir: Path, executor: executors.Executor | None = None, progress: bool = True,
              command: str | None = None, jobs: list[Job] | None = None, replace: bool = False) -> SweepReport:
    """Run every unfinished job of ``spec`` on ``executor`` and write the sweep's table.

    Args:
        spec: the sweep.
        results_dir: root of the results tree (run directories, model cache, ``sweeps/<name>/``).
        executor: a :class:`linn_bench.sweeps.executors.Executor`; a local pool over every core by default.
        progress: a tqdm bar on stderr (done, running, failed, time left).
        command: the command line, for ``sweep.json`` and the leaderboard's header.
        jobs: ``expand(spec, results_dir)`` when the caller has it already.
        replace: replace the table of a sweep of the same name that a different spec made (by default
            that is refused: :func:`linn_bench.sweeps.table.check_same_spec`).

    Returns:
        The counts, the failures and the table's paths.

    Raises:
        UsageError: when ``sweeps/<name>/`` holds a different spec's table and ``replace`` is False.
    """
    results_dir = Path(results_dir).resolve()
    if not replace:
        check_same_spec(spec, results_dir)
    t0 = time.perf_counter()
    jobs = expand(spec, results_dir) if jobs is None else jobs
    pending = [j for j in jobs if not is_complete(results_dir, j)]
    outcomes: dict[str, dict[str, Any]] = {}
    tasks_ = _plan(pending, results_dir)
    own = executor is None
    if own:
        executor = executors.PoolExecutor()
    try:
        _schedule(tasks_, executor, outcomes, results_dir, progress, spec.name, len(jobs) - len(pending))
    finally:
        if own:
            executor.close()
        table_csv, table_parquet, failures = write_table(spec, jobs, outcomes, results_dir,
                                                         wall_s=time.perf_counter() - t0, command=command)
    if spec.leaderboard:
        leaderboard.write_leaderboard(results_dir, command or f"linn-bench sweep {spec.name}")
    runs = [o for o in outcomes.values() if o["kind"] == "run" and not o.get("interrupted")]
    return SweepReport(
        name=spec.name, jobs=len(jobs), skipped=len(jobs) - len(pending),
        done=sum(o["ok"] for o in runs), failed=sum(not o["ok"] for o in runs),
        trained=sum(o["ok"] and not o.get("reused", True) for o in outcomes.values() if o["kind"] == "train"),
        wall_s=time.perf_counter() - t0, table_csv=table_csv, table_parquet=table_parquet, failures=failures)


def estimate_wall_s(jobs: list[Job], results_dir: Path, slots: int) -> float:
    """Estimated wall seconds of the unfinished ``jobs`` on ``slots`` slots (:mod:`linn_bench.sweeps.cost`):
    the longer of the longest chain (a training and its longest run) and the total cost spread over
    the slots; 0 when every job is complete."""
    results_dir = Path(results_dir).resolve()
    tasks_ = _plan([j for j in jobs if not is_complete(results_dir, j)], results_dir)
    if not tasks_:
        return 0.0
    return max(max(t.chain for t in tasks_), sum(t.cost for t in tasks_) / max(1, int(slots)))


def _plan(pending: list[Job], results_dir: Path) -> list[Task]:
    """The tasks of the pending jobs: one collection per missing dataset, one training per model cache
    entry (needing its dataset), and the runs (each needing its model)."""

    collects: dict[str, Task] = {}
    trains: dict[str, Task] = {}
    runs: list[Task] = []
    for job in pending:
        if job.train_key is not None and job.train_key not in trains:
            model_method = get_method(job.method).model_method
            data_file = paths.dataset_path(results_dir, job.task, job.cfg["data"], job.seed)
            data_key = paths.relative(data_file, results_dir)
            inputs = [data_key, paths.relative(data_file.with_suffix(".json"), results_dir)]
            needs = None
            if not (data_file.is_file() and data_file.with_suffix(".json").is_file()):
                needs = data_key
                if data_key not in collects:
                    collects[data_key] = Task("collect", data_key, job.payload(), COLLECT_S)
            trains[job.train_key] = Task("train", job.train_key, job.payload(), train_cost(job.cfg, model_method),
                                         needs=needs, inputs=inputs)
        runs.append(Task("run", job.run_dir, job.payload(), run_cost(job.cfg, job.method), needs=job.train_key,
                         inputs=[job.train_key] if job.train_key else []))
    tasks_ = [*collects.values(), *trains.values(), *runs]
    _set_chain_costs(tasks_)
    return tasks_


def _set_chain_costs(tasks_: list[Task]) -> None:
    """Give every task the length of the longest chain it starts (its cost plus the longest chain of
    the tasks that need it): the list-scheduling priority that keeps the cores busy until the end."""
    by_need: dict[str, list[Task]] = {}
    for t in tasks_:
        if t.needs is not None:
            by_need.setdefault(t.needs, []).append(t)
    for kind in ("run", "train", "collect"):  # dependants before what they need
        for t in tasks_:
            if t.kind == kind:
                t.chain = t.cost + max((d.chain for d in by_need.get(t.key, [])), default=0.0)


def _priority(task: Task) -> tuple[float, int]:
    """Ready tasks start longest chain first (a training and its runs count as one chain)."""
    return -task.chain, _KIND_ORDER[task.kind]


def _schedule(tasks_: list[Task], executor: executors.Executor, outcomes: dict[str, dict[str, Any]], results_dir: Path,
              progress: bool, name: str, skipped: int) -> None:
    """Keep the executor's slots busy: a task starts once the task it needs has finished.

    A task whose needed task failed fails too, without running.

    Args:
        tasks_: every task to run (:func:`_plan`), chain costs set.
        executor: where they run.
        outcomes: filled with every task's outcome, by task key.
        results_dir: root of the results tree.
        progress: a tqdm bar on stderr.
        name: the sweep's name, for the bar.
        skipped: how many runs were done before (the bar shows them).
    """
    from tqdm import tqdm

    keys = {t.key for t in tasks_}
    ready = sorted((t for t in tasks_ if t.needs is None or t.needs not in keys), key=_priority)
    waiting: dict[str, list[Task]] = {}
    for t in tasks_:
        if t.needs is not None and t.needs in keys:
            waiting.setdefault(t.needs, []).append(t)
    n_runs = sum(t.kind == "run" for t in tasks_)
    n_prep = len(tasks_) - n_runs
    running: dict[Any, Task] = {}
    counts = {"runs": 0, "prep": 0, "failed": 0}
    bar = tqdm(total=len(tasks_), desc=f"sweep {name}", unit="task", file=sys.stderr, disable=not progress,
               dynamic_ncols=True)

    def postfix() -> None:
        bar.set_postfix_str(f"runs {counts['runs']}/{n_runs} (+{skipped} done before), datasets+models "
                            f"{counts['prep']}/{n_prep}, running {len(running)}, failed {counts['failed']}")

    def finish(task: Task, outcome: dict[str, Any]) -> None:
        outcomes[task.key] = outcome
        bar.update(1)
        counts["runs" if task.kind == "run" else "prep"] += 1
        if not outcome["ok"]:
            counts["failed"] += 1
        dependants = waiting.pop(task.key, [])
        if outcome["ok"]:
            ready.extend(dependants)
            ready.sort(key=_priority)
            return
        for dep in dependants:
            finish(dep, {"kind": dep.kind, "ok": False, "key": dep.key, "wall_s": 0.0,
                         "error": f"{task.kind} {task.key} failed: {outcome.get('error')}"})

    postfix()
    try:
        while ready or running:
            while ready and len(running) < executor.slots:
                task = ready.pop(0)
                running[executor.submit(task.kind, task.payload, task.inputs, results_dir)] = task
                postfix()
            for handle, outcome in executor.wait(list(running)):
                task = running.pop(handle)
                if not outcome["ok"]:
                    bar.write(f"failed: {task.kind} {task.key}: {outcome.get('error')}")
                finish(task, {**outcome, "key": task.key, "kind": task.kind})
                postfix()
    except BaseException:
        for task in running.values():  # stopped, not failed: the table says "interrupted"
            outcomes[task.key] = {"kind": task.kind, "key": task.key, "ok": False, "interrupted": True, "wall_s": None}
        if running:
            executor.abort()
        raise
    finally:
        bar.close()


def format_report(report: SweepReport) -> str:
    """A few lines for the terminal: the counts, the table's paths and one line per failure."""
    lines = [(f"sweep {report.name}: {report.jobs} jobs, {report.skipped} already done, {report.done} run now, "
              f"{report.failed} failed, {report.trained} models trained, {report.wall_s:.1f} s"),
             f"wrote {report.table_csv} and {report.table_parquet}"]
    lines += [f"failed: {f['kind']} {f['job']}: {f['error']}" for f in report.failures]
    return "\n".join(lines)
