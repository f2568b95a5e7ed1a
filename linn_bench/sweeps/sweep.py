"""``linn-bench sweep``: many runs from one spec, on a local process pool or a Ray cluster.

A spec (TOML; a file or a built-in name from ``linn_bench/sweeps/``)::

    name = "tiny"
    tasks = ["two_joint"]
    methods = ["pd", "oracle", "linn"]
    seeds = [0, 1]
    [set]                        # applied to every job
    "episode.duration" = 5.0
    [grid]                       # the product of these
    "plant.payload_kg" = [0.0, 0.5]

``grid`` may also be an array of tables (``[[grid]]``): the jobs are then the union of each table's
product (one axis at a time, say), and a table may name the ``tasks`` it applies to (a reference
frequency differs per arm). Jobs = tasks × methods × seeds × grid points, each with ``[set]`` and its
grid point as overrides; jobs that resolve to the same configuration are one job. With
``seed_independent_once = true`` a method whose runs ignore the seed (pd, oracle, slotine-li) runs at
the first seed only (its other seeds give the same numbers; the leaderboard shows one value for it).

A job is a pure function of its configuration that writes its normal run directory
(:func:`linn_bench.core.paths.run_dir`). The sweep

1. resolves every job's configuration up front (a bad spec is a one-line error before anything runs);
2. skips jobs whose run directory holds a complete ``result.json`` with the same config hash (resume);
3. trains every model the remaining jobs need, once per model cache entry (task, model method, seed
   and the data + model + train sections), longest first; a run starts as soon as its model exists;
4. records a job that raises as failed (with its error) and goes on;
5. writes ``<results>/sweeps/<name>/runs.csv`` and ``runs.parquet`` (one row per job) and
   ``sweep.json`` (the spec, the base value of every grid key per task, failures, timings).

The executors (:mod:`linn_bench.sweeps.executors`) only run ``execute(kind, payload, results_dir)``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import json
import math
import os
import re
import sys
import time
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import tasks as task_registry
from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.core.failures import metric_failures
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.experiment import config
from linn_bench.methods.registry import METHODS, get_method
from linn_bench.reports import leaderboard
from linn_bench.sweeps import executors

SPEC_KEYS = ("name", "description", "tasks", "methods", "seeds", "set", "grid", "leaderboard", "seed_independent_once")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
#: Fixed columns of a sweep's table, before the override keys and the metrics.
BASE_COLUMNS = ("task", "method", "seed", "status", "run_dir")
#: Estimated seconds per training epoch of each Adam-fitted model method on a two-joint arm, one
#: quiet core (issue 12's measurements); scaled by n_joints / 2 and the configured epochs.
TRAIN_EPOCH_S = {"lnn": 0.15, "delan": 0.075, "linn-convex": 0.15, "linn-mlp": 0.15, "linn": 0.02}
#: Seconds a training spends besides its epochs (data, the identification metrics of train.json).
TRAIN_FIXED_S = 5.0
#: Estimated seconds per control step of a run's episode (with its model), by method.
RUN_STEP_S = {"lnn": 1.0e-3, "delan": 6e-4, "linn-mlp": 4e-4, "linn-convex": 2.5e-4, "linn-aug": 1.2e-4,
              "linn": 1.2e-4, "linn-offline": 1.2e-4, "oracle": 2e-4, "pd": 7e-5}
#: Seconds a run spends besides its episode's control steps (model loading, metrics, files).
RUN_FIXED_S = 3.0


def train_cost(cfg: dict[str, Any], model_method: str) -> float:
    """Estimated seconds of one training (the scheduler starts the longest chains first)."""
    train = cfg.get("train", {})
    if train.get("solver") == "lstsq":
        return TRAIN_FIXED_S
    n_joints = len(cfg.get("initial", {}).get("q", [0, 0]))
    epochs = float(train.get("epochs", 300))
    return TRAIN_FIXED_S + TRAIN_EPOCH_S.get(model_method, 0.15) * epochs * n_joints / 2


def run_cost(cfg: dict[str, Any], method: str) -> float:
    """Estimated seconds of one run: its control steps times the method's cost per step."""
    steps = float(cfg["episode"]["duration"]) / float(cfg.get("control", {}).get("period", 0.01))
    return RUN_FIXED_S + RUN_STEP_S.get(method, 4e-4) * steps


# ---------------------------------------------------------------------------------------------
# The spec


@dataclasses.dataclass(frozen=True)
class GridBlock:
    """One product of grid axes, for some tasks (None: every task of the spec)."""

    axes: dict[str, list[Any]]
    tasks: tuple[str, ...] | None = None


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring)."""

    name: str
    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    set: dict[str, Any]
    grid: tuple[GridBlock, ...]
    description: str = ""
    leaderboard: bool = False
    source: str = ""
    #: methods whose runs ignore the seed (``Method.seed_independent``: pd, oracle, slotine-li) run at
    #: the first seed only: their other seeds would repeat the same numbers
    seed_independent_once: bool = False

    @property
    def grid_keys(self) -> list[str]:
        """Every grid key, in spec order."""
        keys: list[str] = []
        for block in self.grid:
            keys += [k for k in block.axes if k not in keys]
        return keys

    @property
    def override_keys(self) -> list[str]:
        """The ``[set]`` keys then the grid keys: one table column each."""
        return list(self.set) + [k for k in self.grid_keys if k not in self.set]

    def to_json(self) -> dict[str, Any]:
        """A JSON form of the spec (``sweep.json``)."""
        return {"name": self.name, "description": self.description, "tasks": list(self.tasks),
                "methods": list(self.methods), "seeds": list(self.seeds), "set": self.set,
                "grid": [{"tasks": None if b.tasks is None else list(b.tasks), "axes": b.axes} for b in self.grid],
                "leaderboard": self.leaderboard, "seed_independent_once": self.seed_independent_once,
                "source": self.source}


def builtin_specs() -> list[str]:
    """Names of the built-in sweeps (``linn_bench/sweeps/*.toml``)."""
    folder = resources.files("linn_bench") / "sweeps"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_spec(spec: str | Path) -> SweepSpec:
    """Read a spec from a TOML file or a built-in name.

    Raises:
        UsageError: when the file is missing or unreadable, or the spec is invalid.
    """
    text_spec = str(spec)
    path = Path(text_spec)
    if path.is_file():
        source, label = path.read_bytes(), str(path)
    elif text_spec.endswith(".toml") or os.sep in text_spec:
        raise UsageError(f"sweep spec {text_spec!r} is not a file; built-in sweeps: {', '.join(builtin_specs())}")
    elif text_spec in builtin_specs():
        source = (resources.files("linn_bench") / "sweeps" / f"{text_spec}.toml").read_bytes()
        label = f"built-in {text_spec}"
    else:
        raise UsageError(f"unknown sweep {text_spec!r}: not a file and not a built-in sweep "
                         f"({', '.join(builtin_specs())})")
    try:
        data = tomllib.loads(source.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise UsageError(f"sweep spec {label} is not valid TOML: {err}") from None
    return parse_spec(data, label)


def parse_spec(data: dict[str, Any], label: str = "sweep spec") -> SweepSpec:
    """Validate a spec given as a dict (the parsed TOML).

    Raises:
        UsageError: naming the first thing wrong and what is allowed.
    """

    where = f"sweep spec {label}"
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(SPEC_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise UsageError(f"{where}: name must be a string of letters, digits, '_', '.', '-' (a folder name), "
                         f"got {name!r}")
    names_tasks = _str_list(data, "tasks", where, list(task_registry.DOMAINS))
    names_methods = _str_list(data, "methods", where, list(METHODS))
    seeds = data.get("seeds", [0])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise UsageError(f"{where}: seeds must be a non-empty list of whole numbers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"{where}: seeds repeat: {seeds!r}")
    overrides = data.get("set", {})
    if not isinstance(overrides, dict):
        raise UsageError(f"{where}: [set] must be a table of KEY = VALUE, got {overrides!r}")
    overrides = _flatten(overrides)
    grid = data.get("grid", {})
    tables = [grid] if isinstance(grid, dict) else grid
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise UsageError(f"{where}: grid must be a table ([grid]) or an array of tables ([[grid]]) of KEY = [values]")
    blocks = []
    for i, table in enumerate(tables):
        label_i = "[grid]" if isinstance(grid, dict) else f"[[grid]] #{i + 1}"
        table = dict(table)
        block_tasks = table.pop("tasks", None)
        if block_tasks is not None:
            if not isinstance(block_tasks, list) or not block_tasks or not all(t in names_tasks for t in block_tasks):
                raise UsageError(f"{where}: {label_i} tasks must be a non-empty list of the spec's tasks "
                                 f"({', '.join(names_tasks)}), got {block_tasks!r}")
            block_tasks = tuple(block_tasks)
        axes = _flatten(table)
        for key, values in axes.items():
            if not isinstance(values, list) or not values:
                raise UsageError(f"{where}: {label_i} {key} must be a non-empty list of values, got {values!r}")
            if key in overrides:
                raise UsageError(f"{where}: {key} is both in [set] and in {label_i}; keep it in one")
        if axes or block_tasks is not None:
            blocks.append(GridBlock(axes, block_tasks))
    if not blocks:
        blocks = [GridBlock({})]
    description = data.get("description", "")
    if not isinstance(description, str):
        raise UsageError(f"{where}: description must be a string")
    leaderboard = data.get("leaderboard", False)
    if not isinstance(leaderboard, bool):
        raise UsageError(f"{where}: leaderboard must be true or false, got {leaderboard!r}")
    once = data.get("seed_independent_once", False)
    if not isinstance(once, bool):
        raise UsageError(f"{where}: seed_independent_once must be true or false, got {once!r}")
    return SweepSpec(name=name, tasks=tuple(names_tasks), methods=tuple(names_methods), seeds=tuple(seeds),
                     set=overrides, grid=tuple(blocks), description=description, leaderboard=leaderboard,
                     source=label, seed_independent_once=once)


def _str_list(data: dict, key: str, where: str, allowed: list[str]) -> list[str]:
    value = data.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise UsageError(f"{where}: {key} must be a non-empty list of names from: {', '.join(allowed)}; got {value!r}")
    bad = [v for v in value if v not in allowed]
    if bad:
        raise UsageError(f"{where}: unknown {key[:-1]} {bad[0]!r}; choose from: {', '.join(allowed)}")
    if len(set(value)) != len(value):
        raise UsageError(f"{where}: {key} repeat: {value!r}")
    return list(value)


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"plant": {"payload_kg": x}}`` and ``{"plant.payload_kg": x}`` alike to dotted keys."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{full}."))
        else:
            out[full] = value
    return out


# ---------------------------------------------------------------------------------------------
# Jobs


@dataclasses.dataclass
class Job:
    """One run of a sweep.

    Attributes:
        task, method, seed: what runs.
        overrides: ``[set]`` plus the grid point, as given to ``experiment.run``.
        point: the grid point alone.
        cfg: the resolved configuration.
        config_hash: :func:`linn_bench.core.paths.config_hash` of ``cfg``.
        run_dir: the run directory, relative to the results directory.
        train_key: the model cache entry it needs (relative path), or None for a method without a model.
    """

    task: str
    method: str
    seed: int
    overrides: dict[str, Any]
    point: dict[str, Any]
    cfg: dict[str, Any]
    config_hash: str
    run_dir: str
    train_key: str | None

    @property
    def label(self) -> str:
        """``task/method/seed<k>`` plus the grid point."""
        point = " ".join(f"{k}={json.dumps(v)}" for k, v in self.point.items())
        return f"{self.task}/{self.method}/seed{self.seed}" + (f" {point}" if point else "")

    def payload(self) -> dict[str, Any]:
        """What a worker needs to run it."""
        return {"task": self.task, "method": self.method, "seed": self.seed, "overrides": self.overrides}


def expand(spec: SweepSpec, results_dir: Path) -> list[Job]:
    """Every job of ``spec``, each configuration resolved (and so validated) now.

    Raises:
        UsageError: naming the first job whose configuration is invalid.
    """

    results_dir = Path(results_dir)
    jobs: list[Job] = []
    seen: set[tuple[str, str, int, str]] = set()
    for task in spec.tasks:
        for block in spec.grid:
            if block.tasks is not None and task not in block.tasks:
                continue
            keys = list(block.axes)
            for values in itertools.product(*(block.axes[k] for k in keys)):
                point = dict(zip(keys, values))
                for method in spec.methods:
                    overrides = {**spec.set, **point}
                    try:
                        cfg = config.resolve(task, method, overrides)
                        if cfg["episode"]["duration"] <= 0:
                            raise UsageError(f"episode.duration must be > 0, got {cfg['episode']['duration']}")
                    except UsageError as err:
                        shown = " ".join(f"{k}={json.dumps(v)}" for k, v in overrides.items())
                        raise UsageError(f"sweep {spec.name}: job {task}/{method} ({shown or 'defaults'}): {err}") from None
                    chash = paths.config_hash(cfg)
                    m = get_method(method)
                    seeds = spec.seeds[:1] if spec.seed_independent_once and m.seed_independent else spec.seeds
                    for seed in seeds:
                        if (task, method, seed, chash) in seen:
                            continue
                        seen.add((task, method, seed, chash))
                        run = paths.run_dir(results_dir, task, method, seed, cfg)
                        train_key = None
                        if m.learned:
                            train_key = _rel(paths.model_dir(results_dir, task, m.model_method, seed, cfg), results_dir)
                        jobs.append(Job(task, method, seed, overrides, point, cfg, chash, _rel(run, results_dir),
                                        train_key))
    return jobs


def _rel(path: Path, root: Path) -> str:
    return Path(path).relative_to(root).as_posix()


def is_complete(results_dir: Path, job: Job) -> bool:
    """True when the job's run directory holds a complete result.json of the same configuration."""
    result = read_result(Path(results_dir) / job.run_dir)
    if result is None or result.get("status") not in ("ok", "diverged"):
        return False
    stored = result.get("config_hash")
    if stored is None and isinstance(result.get("config"), dict):
        stored = paths.config_hash(result["config"])
    return stored == job.config_hash


def read_result(run_dir: Path) -> dict[str, Any] | None:
    """The run directory's result.json, or None when it is missing or not a complete JSON object."""
    try:
        result = json.loads((Path(run_dir) / "result.json").read_text())
    except (OSError, ValueError):
        return None
    return result if isinstance(result, dict) and "status" in result else None


# ---------------------------------------------------------------------------------------------
# The driver


@dataclasses.dataclass
class Task:
    """A unit the scheduler hands to an executor: a training or a run."""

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


def run_sweep(spec: SweepSpec, results_dir: Path, executor=None, progress: bool = True,
              command: str | None = None, jobs: list[Job] | None = None) -> SweepReport:
    """Run every unfinished job of ``spec`` on ``executor`` and write the sweep's table.

    Args:
        spec: the sweep.
        results_dir: root of the results tree (run directories, model cache, ``sweeps/<name>/``).
        executor: a :class:`linn_bench.sweeps.executors.Executor`; a local pool over every core by default.
        progress: a tqdm bar on stderr (done, running, failed, time left).
        command: the command line, for ``sweep.json`` and the leaderboard's header.
        jobs: ``expand(spec, results_dir)`` when the caller has it already.

    Returns:
        The counts, the failures and the table's paths.
    """
    results_dir = Path(results_dir).resolve()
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
    runs = [o for o in outcomes.values() if o["kind"] == "run"]
    return SweepReport(
        name=spec.name, jobs=len(jobs), skipped=len(jobs) - len(pending),
        done=sum(o["ok"] for o in runs), failed=sum(not o["ok"] for o in runs),
        trained=sum(o["ok"] and not o.get("reused", True) for o in outcomes.values() if o["kind"] == "train"),
        wall_s=time.perf_counter() - t0, table_csv=table_csv, table_parquet=table_parquet, failures=failures)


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
            data_key = _rel(data_file, results_dir)
            inputs = [data_key, _rel(data_file.with_suffix(".json"), results_dir)]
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


#: Estimated seconds of one dataset collection.
COLLECT_S = 5.0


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


#: Ties (equal chains) go to the task that unlocks others: datasets, then models, then runs.
_KIND_ORDER = {"collect": 0, "train": 1, "run": 2}


def _priority(task: Task) -> tuple[float, int]:
    """Ready tasks start longest chain first (a training and its runs count as one chain)."""
    return -task.chain, _KIND_ORDER[task.kind]


def _schedule(tasks_: list[Task], executor, outcomes: dict[str, dict[str, Any]], results_dir: Path,
              progress: bool, name: str, skipped: int) -> None:
    """Keep the executor's slots busy: a task starts once the task it needs has finished."""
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
        if running:
            executor.abort()
        raise
    finally:
        bar.close()


# ---------------------------------------------------------------------------------------------
# The table


def table_rows(spec: SweepSpec, jobs: list[Job], outcomes: dict[str, dict[str, Any]],
               results_dir: Path) -> list[dict[str, Any]]:
    """One row per job: task, method, seed, status, run_dir, the override keys, the metrics."""
    rows = []
    keys = spec.override_keys
    for job in jobs:
        row: dict[str, Any] = {"task": job.task, "method": job.method, "seed": job.seed}
        outcome = outcomes.get(job.run_dir)
        result = read_result(results_dir / job.run_dir)
        if outcome is not None and not outcome["ok"]:
            row["status"], error = "failed", outcome.get("error")
        elif result is not None and is_complete(results_dir, job):
            row["status"], error = str(result["status"]), None
        else:
            row["status"], error = ("not run" if outcome is None else "failed"), None
        row["run_dir"] = job.run_dir
        for key in keys:
            row[key] = _cell_value(job.overrides[key]) if key in job.overrides else _cell_value(_lookup(job.cfg, key))
        row["config_hash"] = job.config_hash
        row["error"] = error
        if row["status"] in ("ok", "diverged") and result is not None:
            row["diverged_at_s"] = result.get("diverged_at_s")
            for section in ("metrics", "timing"):
                for name, value in (result.get(section) or {}).items():
                    _put_metric(row, name, value)
            for name, failure in metric_failures(result).items():  # a metric that could not be computed
                row[f"{name}_failure"] = failure.describe()
        rows.append(row)
    return rows


def _lookup(cfg: dict, key: str) -> Any:
    node: Any = cfg
    for part in key.split("."):
        node = node.get(part) if isinstance(node, dict) else None
    return node


def _cell_value(value: Any) -> Any:
    """A scalar as is; a list of equal numbers as that number; any other list or table as JSON."""
    if isinstance(value, list) and value and all(v == value[0] for v in value) and not isinstance(value[0], (list, dict)):
        return value[0]
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


def _put_metric(row: dict[str, Any], name: str, value: Any) -> None:
    if isinstance(value, list):
        for j, v in enumerate(value, start=1):
            row[f"{name}_j{j}"] = _number(v)
    elif isinstance(value, (int, float)) and not isinstance(value, bool) or value is None:
        row[name] = _number(value)
    elif isinstance(value, str):
        row[name] = value


def _number(v: Any) -> float | None:
    if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def columns(spec: SweepSpec, rows: list[dict[str, Any]]) -> list[str]:
    """The table's columns: fixed, override keys, config_hash and error, then the metrics in first-seen order."""
    head = [*BASE_COLUMNS, *spec.override_keys, "config_hash", "error"]
    rest: list[str] = []
    seen = set(head)
    for row in rows:
        for key in row:
            if key not in seen:
                seen.add(key)
                rest.append(key)
    return head + rest


def write_table(spec: SweepSpec, jobs: list[Job], outcomes: dict[str, dict[str, Any]], results_dir: Path,
                wall_s: float | None = None, command: str | None = None) -> tuple[Path, Path, list[dict]]:
    """Write ``sweeps/<name>/runs.csv``, ``runs.parquet`` and ``sweep.json`` (each atomically)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    folder = Path(results_dir) / "sweeps" / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    rows = table_rows(spec, jobs, outcomes, Path(results_dir))
    cols = columns(spec, rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: ("" if row.get(k) is None else row[k]) for k in cols})
    csv_path = write_bytes_atomically(folder / "runs.csv", buf.getvalue().encode())
    arrays = {k: _arrow_column([row.get(k) for row in rows]) for k in cols}
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(arrays), sink)
    parquet_path = write_bytes_atomically(folder / "runs.parquet", sink.getvalue().to_pybytes())
    failures = [{"job": o["key"], "kind": o["kind"], "error": o.get("error"), "traceback": o.get("traceback")}
                for o in outcomes.values() if not o["ok"]]
    meta = {
        "spec": spec.to_json(), "command": command, "results_dir": str(results_dir),
        "jobs": len(jobs), "statuses": _counts(r["status"] for r in rows), "wall_s": wall_s,
        "grid_keys": spec.grid_keys, "base": base_values(spec), "failures": failures,
        "tasks": [{k: v for k, v in o.items() if k != "traceback"} for o in outcomes.values()],
    }
    write_bytes_atomically(folder / "sweep.json", json.dumps(meta, indent=2, default=str).encode())
    return csv_path, parquet_path, failures


def _arrow_column(values: list[Any]):
    """A pyarrow array of one column: numbers as float64/int64, everything else as strings."""
    import pyarrow as pa

    present = [v for v in values if v is not None]
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.int64())
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.array([None if v is None else float(v) for v in values], type=pa.float64())
    if present and all(isinstance(v, bool) for v in present):
        return pa.array(values, type=pa.bool_())
    return pa.array([None if v is None else str(v) for v in values], type=pa.string())


def _counts(items) -> dict[str, int]:
    out: dict[str, int] = {}
    for item in items:
        out[item] = out.get(item, 0) + 1
    return out


def base_values(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """Per task, the value of every grid key when the grid does not set it ([set] applied).

    The plots of a one-axis-at-a-time sweep draw each axis with the other keys at these values.
    """
    out: dict[str, dict[str, Any]] = {}
    for task in spec.tasks:
        cfg = config.resolve(task, spec.methods[0], spec.set)
        out[task] = {k: _cell_value(_lookup(cfg, k)) for k in spec.grid_keys}
    return out


def load_table(results_dir: Path, name: str) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """A sweep's rows (from runs.parquet) and its sweep.json.

    Raises:
        UsageError: when the sweep has no table under ``results_dir``.
    """
    import pyarrow.parquet as pq

    folder = Path(results_dir) / "sweeps" / name
    try:
        rows = pq.read_table(folder / "runs.parquet").to_pylist()
        meta = json.loads((folder / "sweep.json").read_text())
    except (OSError, ValueError) as err:
        known = sorted(p.name for p in (Path(results_dir) / "sweeps").glob("*/runs.parquet"))
        raise UsageError(f"no table of sweep {name!r} under {folder} ({type(err).__name__}); "
                         f"sweeps there: {', '.join(p.split('/')[0] for p in known) or 'none'}") from None
    return rows, meta


def format_report(report: SweepReport) -> str:
    """A few lines for the terminal."""
    lines = [f"sweep {report.name}: {report.jobs} jobs, {report.skipped} already done, {report.done} run now, "
             f"{report.failed} failed, {report.trained} models trained, {report.wall_s:.1f} s",
             f"wrote {report.table_csv} and {report.table_parquet}"]
    lines += [f"failed: {f['kind']} {f['job']}: {f['error']}" for f in report.failures]
    return "\n".join(lines)
