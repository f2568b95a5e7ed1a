"""Sweeps: specs, jobs, the pool and Ray executors, resume, failures, the table and its rendering."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from linn_bench.cli import main
from linn_bench.core.errors import UsageError
from linn_bench.sweeps import cost, executors, schedule, table
from linn_bench.sweeps.jobs import expand
from linn_bench.sweeps.spec import builtin_specs, load_spec, parse_spec

TINY = """
name = "tiny"
tasks = ["two_joint"]
methods = ["pd", "oracle", "linn"]
seeds = [0]
[set]
"episode.duration" = 1.0
[grid]
"plant.payload_kg" = [0.0, 0.5]
"""


def write_spec(tmp_path: Path, text: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


# ---------------------------------------------------------------------------------------------
# Specs and jobs (fast)


def test_jobs_are_tasks_by_methods_by_seeds_by_the_grid_product(tmp_path):
    spec = load_spec(write_spec(tmp_path, """
        name = "product"
        tasks = ["two_joint", "three_joint"]
        methods = ["pd", "oracle"]
        seeds = [0, 1, 2]
        [set]
        "episode.duration" = 2.0
        [grid]
        "plant.payload_kg" = [0.0, 0.5]
        "plant.friction_scale" = [1.0, 2.0, 3.0]
    """))
    jobs = expand(spec, tmp_path)
    assert len(jobs) == 2 * 2 * 3 * 2 * 3
    assert len({(j.task, j.method, j.seed, j.config_hash) for j in jobs}) == len(jobs)
    for job in jobs:
        assert job.overrides["episode.duration"] == 2.0
        assert job.cfg["plant"]["payload_kg"] == job.point["plant.payload_kg"]
        assert job.cfg["plant"]["friction_scale"] == job.point["plant.friction_scale"]
        assert job.run_dir.startswith(f"runs/{job.task}/{job.method}/{job.config_hash}/seed{job.seed}")
        assert job.train_key is None


def test_grid_blocks_are_a_union_and_repeated_configurations_are_one_job(tmp_path):
    spec = load_spec(write_spec(tmp_path, """
        name = "axes"
        tasks = ["two_joint", "three_joint"]
        methods = ["pd"]
        [[grid]]
        plant.payload_kg = [0.0, 1.0]
        [[grid]]
        "plant.friction_scale" = [1.0, 2.0]
        [[grid]]
        tasks = ["two_joint"]
        "reference.omega" = [1.0, 2.0]
    """))
    jobs = expand(spec, tmp_path)
    # per task: payload {0 (= default), 1} + friction {1 (= default, repeated), 2}; two_joint also omega {1 (default), 2}
    assert sorted((j.task, json.dumps(j.point)) for j in jobs) == sorted([
        ("two_joint", '{"plant.payload_kg": 0.0}'), ("two_joint", '{"plant.payload_kg": 1.0}'),
        ("two_joint", '{"plant.friction_scale": 2.0}'), ("two_joint", '{"reference.omega": 2.0}'),
        ("three_joint", '{"plant.payload_kg": 0.0}'), ("three_joint", '{"plant.payload_kg": 1.0}'),
        ("three_joint", '{"plant.friction_scale": 2.0}'),
    ])
    assert spec.grid_keys == ["plant.payload_kg", "plant.friction_scale", "reference.omega"]


def test_learned_methods_sharing_a_model_share_its_cache_entry(tmp_path):
    spec = parse_spec({"name": "m", "tasks": ["two_joint"], "methods": ["linn", "linn-offline"], "seeds": [0, 1],
                       "grid": {"plant.payload_kg": [0.0, 0.5]}})
    jobs = expand(spec, tmp_path)
    assert len(jobs) == 8
    assert len({j.train_key for j in jobs}) == 2  # one per seed: the grid and linn-offline reuse linn's model


@pytest.mark.parametrize("data,needle", [
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pd"], "colour": 1}, "unknown key(s) colour"),
    ({"name": "a b", "tasks": ["two_joint"], "methods": ["pd"]}, "name must be"),
    ({"name": "x", "tasks": ["four_joint"], "methods": ["pd"]}, "unknown task 'four_joint'"),
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pdq"]}, "unknown method 'pdq'; choose from"),
    ({"name": "x", "tasks": ["two_joint"], "methods": []}, "methods must be a non-empty list"),
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pd"], "seeds": [-1]}, "seeds must be"),
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pd"], "grid": {"plant.payload_kg": []}}, "non-empty list"),
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pd"], "grid": {"plant.payload_kg": 1.0}}, "non-empty list"),
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pd"], "set": {"plant.payload_kg": 1.0},
      "grid": {"plant.payload_kg": [0.0]}}, "both in [set] and in [grid]"),
    ({"name": "x", "tasks": ["two_joint"], "methods": ["pd"], "grid": [{"tasks": ["three_joint"], "a.b": [1]}]},
     "tasks must be a non-empty list of the spec's tasks"),
])
def test_bad_specs_are_usage_errors(data, needle):
    with pytest.raises(UsageError) as err:
        parse_spec(data, "t")
    assert needle in str(err.value)


def test_a_bad_job_configuration_names_the_job_before_anything_runs(tmp_path):
    spec = parse_spec({"name": "x", "tasks": ["two_joint"], "methods": ["pd", "linn"],
                       "grid": {"plant.payload_kg": [0.0, -1.0]}})
    with pytest.raises(UsageError) as err:
        expand(spec, tmp_path)
    assert "job two_joint/pd" in str(err.value) and "payload_kg" in str(err.value)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("args,needle", [
    (["sweep", "no-such-sweep"], "unknown sweep 'no-such-sweep'"),
    (["sweep", "missing.toml"], "is not a file; built-in sweeps: arms, benchmark, realism, realism-remedies, robustness"),
    (["sweep", "benchmark", "--workers", "0"], "--workers takes a whole number >= 1"),
    (["sweep", "benchmark", "--address", "127.0.0.1:6379"], "--address is for --executor ray"),
    (["plot"], "plot takes a run (PATH) or --sweep NAME"),
    (["leaderboard", "--sweep", "nothing-here"], "no table of sweep 'nothing-here'"),
])
def test_bad_sweep_command_lines_are_one_line_and_exit_code_2(args, needle, tmp_path, capsys):
    if "--results-dir" not in args and args[0] in ("sweep", "leaderboard"):
        args = [*args, "--results-dir", str(tmp_path)]
    assert main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], lines


def test_a_spec_with_an_unknown_config_key_is_one_line_and_exit_code_2(tmp_path, capsys):
    path = write_spec(tmp_path, TINY.replace('"episode.duration"', '"episode.durashun"'))
    assert main(["sweep", str(path), "--results-dir", str(tmp_path / "r")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "episode.durashun" in lines[0] and "job two_joint/pd" in lines[0]


def test_builtin_specs_expand(tmp_path):
    assert set(builtin_specs()) >= {"benchmark", "robustness"}
    bench = load_spec("benchmark")
    jobs = expand(bench, tmp_path)
    # two arms; seven learned methods at seeds 0-4, the three seed-independent ones at seed 0
    from linn_bench.methods.registry import get_method

    once = {m for m in bench.methods if get_method(m).seed_independent}
    assert once == {"pd", "oracle", "slotine-li"} and bench.seed_independent_once
    assert len(jobs) == 2 * (7 * 5 + 3 * 1) and bench.leaderboard
    assert {j.seed for j in jobs if j.method in once} == {0}
    assert {j.seed for j in jobs if j.method not in once} == {0, 1, 2, 3, 4}
    robust = load_spec("robustness")
    keys = set(robust.grid_keys)
    assert {"plant.payload_kg", "plant.friction_scale", "reference.omega"} <= keys
    assert len(expand(robust, tmp_path)) > 0


def test_seed_independent_once_is_a_boolean_and_off_by_default(tmp_path):
    base = {"name": "x", "tasks": ["two_joint"], "methods": ["pd", "linn"], "seeds": [0, 1]}
    assert len(expand(parse_spec(base), tmp_path)) == 4
    once = expand(parse_spec({**base, "seed_independent_once": True}), tmp_path)
    assert sorted((j.method, j.seed) for j in once) == [("linn", 0), ("linn", 1), ("pd", 0)]
    with pytest.raises(UsageError, match="seed_independent_once must be true or false"):
        parse_spec({**base, "seed_independent_once": "yes"})


def test_files_travel_back_atomically_and_stay_inside_the_results_dir(tmp_path):
    written = executors.write_outputs(tmp_path, {"runs/a/result.json": b"{}", "datasets/x.npz": b"123"})
    assert (tmp_path / "runs/a/result.json").read_bytes() == b"{}" and len(written) == 2
    with pytest.raises(ValueError):
        executors.write_outputs(tmp_path, {"../escape.txt": b"no"})
    assert not (tmp_path.parent / "escape.txt").exists()
    assert executors.read_inputs(tmp_path, ["runs/a", "datasets/x.npz", "nothing"]) == {
        "runs/a/result.json": b"{}", "datasets/x.npz": b"123"}


# ---------------------------------------------------------------------------------------------
# End to end: the pool, Ray, resume, failures, the table


REFERENCE = """
import json, sys
from pathlib import Path
from linn_bench.experiment import run as experiment
jobs = json.loads(sys.argv[1])
out = {}
for job in jobs:
    r = experiment.run(job["task"], job["method"], job["seed"], job["overrides"], results_dir=Path(sys.argv[2]),
                       progress=False)
    out[r["run_dir"]] = r["metrics"]
print(json.dumps(out))
"""


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny spec, its jobs, and their metrics run one by one in a fresh process (one thread)."""
    root = tmp_path_factory.mktemp("sweep")
    spec = load_spec(write_spec(root, TINY))
    ref_dir = root / "one-by-one"
    jobs = expand(spec, ref_dir)
    proc = subprocess.run([sys.executable, "-c", REFERENCE, json.dumps([j.payload() for j in jobs]), str(ref_dir)],
                          capture_output=True, text=True, timeout=900, env={**os.environ, **executors.THREAD_ENV})
    assert proc.returncode == 0, proc.stderr
    return {"root": root, "spec": spec, "jobs": jobs, "reference": json.loads(proc.stdout.strip().splitlines()[-1]),
            "datasets": ref_dir / "datasets"}


def _metrics(results_dir: Path, jobs) -> dict[str, dict]:
    return {j.run_dir: json.loads((results_dir / j.run_dir / "result.json").read_text())["metrics"] for j in jobs}


@pytest.mark.slow
def test_pool_sweep_equals_one_by_one_then_resumes_and_writes_its_table(tiny, capsys):
    out = tiny["root"] / "pool"
    pool = executors.PoolExecutor(2)
    try:
        report = schedule.run_sweep(tiny["spec"], out, pool, progress=False)
    finally:
        pool.close()
    assert (report.jobs, report.skipped, report.done, report.failed) == (6, 0, 6, 0)
    assert report.trained == 1  # linn, seed 0: one model for both payloads
    assert _metrics(out, tiny["jobs"]) == tiny["reference"]
    meta = json.loads((out / "sweeps/tiny/sweep.json").read_text())
    kinds = [t["kind"] for t in meta["tasks"]]
    assert kinds.count("collect") == 1 and kinds.count("train") == 1 and kinds.count("run") == 6

    # the table: one row per job, the override keys as columns, the metrics of result.json
    with open(out / "sweeps/tiny/runs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    assert list(rows[0])[:7] == ["task", "method", "seed", "status", "run_dir", "episode.duration", "plant.payload_kg"]
    for row in rows:
        result = json.loads((out / row["run_dir"] / "result.json").read_text())
        assert row["status"] == result["status"] == "ok"
        assert float(row["plant.payload_kg"]) == result["config"]["plant"]["payload_kg"]
        assert float(row["tracking_rmse_final_j2"]) == result["metrics"]["tracking_rmse_final"][1]
    parquet_rows, _ = table.load_table(out, "tiny")
    assert [r["run_dir"] for r in parquet_rows] == [r["run_dir"] for r in rows]
    assert all(isinstance(r["plant.payload_kg"], float) and isinstance(r["seed"], int) for r in parquet_rows)

    # resume: nothing runs again, nothing is rewritten
    stamps = {j.run_dir: (out / j.run_dir / "result.json").stat().st_mtime_ns for j in tiny["jobs"]}
    pool = executors.PoolExecutor(2)
    try:
        again = schedule.run_sweep(tiny["spec"], out, pool, progress=False)
    finally:
        pool.close()
    assert (again.skipped, again.done, again.failed, again.trained) == (6, 0, 0, 0)
    assert {j.run_dir: (out / j.run_dir / "result.json").stat().st_mtime_ns for j in tiny["jobs"]} == stamps

    # rendering: leaderboard and plots of the sweep
    assert main(["leaderboard", "--sweep", "tiny", "--results-dir", str(out)]) == 0
    board = (out / "sweeps/tiny/LEADERBOARD.md").read_text()
    assert board.count("| two_joint |") == 6 and "`plant.payload_kg`" in board
    assert main(["plot", "--sweep", "tiny", "--results-dir", str(out)]) == 0
    pngs = sorted(p.name for p in (out / "sweeps/tiny/plots").glob("*.png"))
    assert "tracking_rmse_final__plant.payload_kg.png" in pngs
    assert all((out / "sweeps/tiny/plots" / p).read_bytes()[:4] == b"\x89PNG" for p in pngs)


@pytest.mark.slow
def test_a_failing_job_is_recorded_and_the_others_go_on(tiny, capsys):
    out = tiny["root"] / "failing"
    shutil.copytree(tiny["datasets"], out / "datasets", ignore=shutil.ignore_patterns(".*.lock"))
    broken = next(j for j in tiny["jobs"] if j.method == "oracle" and j.point["plant.payload_kg"] == 0.5)
    (out / broken.run_dir).parent.mkdir(parents=True)
    (out / broken.run_dir).write_text("a file where the run directory belongs")
    spec_path = write_spec(tiny["root"], TINY, "failing.toml")
    code = main(["sweep", str(spec_path), "--workers", "2", "--results-dir", str(out), "--quiet"])
    assert code == 1
    text = capsys.readouterr().out
    assert "5 run now, 1 failed" in text and f"failed: run {broken.run_dir}" in text
    with open(out / "sweeps/tiny/runs.csv", newline="") as fh:
        rows = {r["run_dir"]: r for r in csv.DictReader(fh)}
    assert rows[broken.run_dir]["status"] == "failed" and "is a file" in rows[broken.run_dir]["error"]
    others = [j for j in tiny["jobs"] if j is not broken]
    assert all(rows[j.run_dir]["status"] == "ok" for j in others)
    assert _metrics(out, others) == {k: v for k, v in tiny["reference"].items() if k != broken.run_dir}


@pytest.mark.slow
def test_ray_sweep_equals_one_by_one_and_brings_the_files_back(tiny, monkeypatch):
    ray = pytest.importorskip("ray")
    out = tiny["root"] / "ray"
    shutil.copytree(tiny["datasets"], out / "datasets", ignore=shutil.ignore_patterns(".*.lock"))
    home = tiny["root"] / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    for var in executors.AUTH_VARS:
        monkeypatch.delenv(var, raising=False)
    executor = executors.RayExecutor(workers=2)  # starts a local instance: ray.init(num_cpus=2)
    try:
        assert ray.is_initialized() and ray.cluster_resources()["CPU"] == 2
        report = schedule.run_sweep(tiny["spec"], out, executor, progress=False)
    finally:
        executor.close()
    assert not ray.is_initialized()
    assert not (home / ".ray").exists()  # the local instance's token never touched ~/.ray
    assert "RAY_AUTH_TOKEN" not in os.environ
    assert (report.done, report.failed) == (6, 0)
    assert _metrics(out, tiny["jobs"]) == tiny["reference"]
    for job in tiny["jobs"]:  # the run files came back from the workers' scratch directories
        assert (out / job.run_dir / "episode.mcap").stat().st_size > 0
    model = next(j for j in tiny["jobs"] if j.train_key)
    assert (out / model.train_key / "train.json").is_file()
    assert not list(out.rglob("*.tmp")) and not list(out.rglob(".*.lock"))


# ---------------------------------------------------------------------------------------------
# Cheaper training of the Adam-fitted LINN variants


@pytest.mark.parametrize("model_cfg", [
    {"variant": "mlp", "features": "eq21", "hidden": [16, 16]},
    {"variant": "convex", "features": "eq21", "V": 2, "base_hidden": [16], "cg_hidden": [16]},
])
def test_fused_adam_is_the_same_training_up_to_round_off(model_cfg):
    import torch

    from linn_bench.models import analytic
    from linn_bench.models.linn import build
    from linn_bench.training import train as training

    data = analytic.random_dataset("two_joint", 400, seed=3)
    train = {"solver": "adam", "epochs": 12, "lr": 1e-2, "batch_size": 64, "patience": 4,
             "lr_milestones": [0.75], "lr_gamma": 0.1}
    runs = []
    for fused in (False, True):
        model = build("two_joint", 2, model_cfg)
        info = training.fit(model, data, {**train, "fused": fused}, seed=0, progress=False)
        runs.append((info, model.state_dict()))
    (plain, w_plain), (fused, w_fused) = runs
    assert plain["epochs"] == fused["epochs"]
    assert fused["train_loss"] == pytest.approx(plain["train_loss"], rel=1e-9)
    for key in w_plain:
        torch.testing.assert_close(w_fused[key], w_plain[key], rtol=1e-9, atol=1e-12)


def test_fused_must_be_a_boolean():
    from linn_bench.training import train as training

    with pytest.raises(UsageError, match="train.fused must be true or false"):
        training.resolve_train_config({"fused": "yes"})


def test_plots_of_a_one_axis_at_a_time_sweep_hold_the_other_keys_at_the_default(tmp_path):
    from linn_bench.sweeps import report as sweep_report

    spec = parse_spec({"name": "axes", "tasks": ["two_joint"], "methods": ["pd"], "seeds": [0],
                       "grid": [{"plant.payload_kg": [0.0, 1.0]}, {"reference.omega": [0.5, 2.0]}]})
    jobs = expand(spec, tmp_path)
    rows = table.table_rows(spec, jobs, {}, tmp_path)
    meta = {"spec": spec.to_json(), "grid_keys": spec.grid_keys, "base": table.base_values(spec)}
    assert meta["base"]["two_joint"] == {"plant.payload_kg": 0.0, "reference.omega": 1.0}
    along_payload = sweep_report.axis_rows(rows, meta, "two_joint", "plant.payload_kg")
    assert sorted(r["plant.payload_kg"] for r in along_payload) == [0.0, 1.0]
    assert {r["reference.omega"] for r in along_payload} == {1.0}  # the default, though not on its own axis
    along_omega = sweep_report.axis_rows(rows, meta, "two_joint", "reference.omega")
    assert sorted(r["reference.omega"] for r in along_omega) == [0.5, 1.0, 2.0]


def test_a_metric_that_could_not_be_computed_is_a_failure_column_not_a_number(tmp_path):
    from linn_bench.core import paths
    from linn_bench.sweeps import report as sweep_report

    spec = parse_spec({"name": "f", "tasks": ["two_joint"], "methods": ["linn"], "seeds": [0, 1]})
    jobs = expand(spec, tmp_path)
    for job, (value, failures) in zip(jobs, [([90.0, 80.0], {}),
                                             (None, {"bfr_qd_window": {"at_s": 3.58, "reason": "learned H is singular"}})]):
        folder = tmp_path / job.run_dir
        folder.mkdir(parents=True)
        result = {"task": job.task, "method": job.method, "seed": job.seed, "status": "ok",
                  "config_hash": paths.config_hash(job.cfg), "config": job.cfg,
                  "metrics": {"bfr_qd_window": value, "tracking_rmse_final": [0.1, 0.2], "failures": failures},
                  "timing": {"train_s": 1.0}}
        (folder / "result.json").write_text(json.dumps(result))
    rows = table.table_rows(spec, jobs, {}, tmp_path)
    assert rows[0]["bfr_qd_window_j1"] == 90.0 and rows[0].get("bfr_qd_window_failure") is None
    assert rows[1].get("bfr_qd_window_j1") is None and rows[1]["bfr_qd_window_failure"].startswith("failed at 3.58")
    meta = {"spec": spec.to_json(), "grid_keys": [], "statuses": {"ok": 2}}
    line = next(l for l in sweep_report.render_markdown(rows, meta, "t").splitlines() if l.startswith("| two_joint"))
    assert "90 / 80 (1 failed)" in line


# ---------------------------------------------------------------------------------------------
# Scheduling


class _Recorder:
    """An executor that finishes every task at once and records the order they were started in."""

    slots = 1

    def __init__(self):
        self.started: list[str] = []

    def submit(self, kind, payload, inputs, results_dir):
        self.started.append(payload["name"])
        return payload["name"]

    def wait(self, handles):
        return [(handles[0], {"ok": True})]

    def abort(self):
        pass


def test_ready_tasks_start_longest_chain_first_and_runs_follow_their_model(tmp_path):
    """A long run without a model goes before a short training whose run is short; a model's run starts
    as soon as the model is done when its chain is the longest left."""
    T = schedule.Task
    tasks_ = [T("train", "A", {"name": "A"}, 100.0), T("run", "a", {"name": "a"}, 5.0, needs="A"),
              T("train", "B", {"name": "B"}, 20.0), T("run", "b", {"name": "b"}, 10.0, needs="B"),
              T("run", "p", {"name": "p"}, 80.0), T("run", "c", {"name": "c"}, 60.0, needs="A")]
    schedule._set_chain_costs(tasks_)
    assert {t.key: t.chain for t in tasks_} == {"A": 160.0, "a": 5.0, "B": 30.0, "b": 10.0, "p": 80.0, "c": 60.0}
    rec, outcomes = _Recorder(), {}
    schedule._schedule(tasks_, rec, outcomes, tmp_path, False, "order", 0)
    assert rec.started == ["A", "p", "c", "B", "b", "a"]
    assert set(outcomes) == {"A", "a", "B", "b", "p", "c"}


def test_benchmark_plan_starts_the_costliest_trainings_and_estimates_from_the_config(tmp_path):
    jobs = expand(load_spec("benchmark"), tmp_path)
    tasks_ = schedule._plan(jobs, tmp_path)
    first = min(tasks_, key=schedule._priority)
    assert first.kind == "collect"  # nothing is collected yet: a dataset gates everything after it
    trains = {t.key: t for t in tasks_ if t.kind == "train"}
    by_method: dict[str, float] = {}
    for t in trains.values():
        task, method = t.key.split("/")[1:3]
        by_method[f"{task}/{method}"] = t.cost
    assert by_method["three_joint/delan"] > by_method["two_joint/delan"] > by_method["two_joint/linn"]
    three = next(j for j in jobs if j.task == "three_joint" and j.method == "pd")
    two = next(j for j in jobs if j.task == "two_joint" and j.method == "pd")
    # three_joint runs at 1 ms, two_joint pd at 10 ms: ten times the control steps
    assert cost.run_cost(three.cfg, "pd") - cost.RUN_FIXED_S == pytest.approx(
        10 * (cost.run_cost(two.cfg, "pd") - cost.RUN_FIXED_S))
