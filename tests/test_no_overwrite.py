"""Nothing a user has is overwritten (issue 21), and the smaller defects found with it.

Every refusal is one line on stderr, exit code 2, no traceback, and the user's file as it was:
each test compares the file's bytes (or line count) before and after, never output the code under
test wrote as its own reference.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from linn_bench.cli import main
from linn_bench.experiment import run as experiment

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = ROOT / "results"
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
       "PYTHONPATH": str(ROOT)}


def sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): sha(p) for p in sorted(Path(root).rglob("*")) if p.is_file()}


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "linn_bench", *args], capture_output=True, text=True, env=ENV,
                          timeout=timeout, cwd=ROOT)


def spec_file(folder: Path, text: str, name: str = "spec.toml") -> Path:
    path = Path(folder) / name
    path.write_text(textwrap.dedent(text))
    return path


@pytest.fixture(scope="module")
def pd_run(tmp_path_factory) -> Path:
    """A finished 1 s pd run (episode.mcap with /joint_state and /command)."""
    results = tmp_path_factory.mktemp("pd")
    result = experiment.run("two_joint", "pd", 0, {}, duration=1.0, results_dir=results, progress=False)
    return results / result["run_dir"]


# --- A: train --out ---------------------------------------------------------------------------


@pytest.mark.parametrize("what", ["final_model", "unrelated"])
def test_train_out_into_a_folder_that_holds_files_is_refused(pd_run, tmp_path, capsys, what):
    out = tmp_path / "run2" / "final_model" if what == "final_model" else tmp_path / "notes"
    out.mkdir(parents=True)
    if what == "final_model":  # another run's final weights
        (out / "model.json").write_text('{"weights": "mine"}')
        (out / "model.safetensors").write_bytes(b"my weights")
    else:
        (out / "notes.txt").write_text("my notes\n")
    before = tree(out)
    code = main(["train", "two_joint", "--method", "linn", "--episodes", str(pd_run), "--episodes-only",
                 "--out", str(out), "--results-dir", str(tmp_path / "results")])
    assert code == 2
    err = one_line_error(capsys)
    assert str(out) in err and "--force" in err
    assert tree(out) == before  # nothing written into it, nothing replaced


# --- A: a sweep of the same name from another spec ----------------------------------------------


def _committed_robustness(results: Path) -> Path:
    """The committed robustness sweep's table, copied into ``results``."""
    folder = results / "sweeps" / "robustness"
    shutil.copytree(COMMITTED / "sweeps" / "robustness", folder)
    return folder


def test_a_different_spec_of_the_same_name_leaves_the_committed_sweep_table(tmp_path, capsys):
    results = tmp_path / "results"
    folder = _committed_robustness(results)
    before = tree(folder)
    lines = len((folder / "runs.csv").read_text().splitlines())
    assert lines == 307
    spec = spec_file(tmp_path, """
        name = "robustness"
        tasks = ["two_joint"]
        methods = ["pd"]
        seeds = [0]
        [set]
        "episode.duration" = 1.0
    """)
    code = main(["sweep", str(spec), "--results-dir", str(results), "--workers", "1", "--quiet"])
    assert code == 2
    err = one_line_error(capsys)
    assert "robustness" in err and "--force" in err
    assert len((folder / "runs.csv").read_text().splitlines()) == 307
    assert tree(folder) == before
    assert not (results / "runs").exists()  # refused before anything ran


def test_the_same_spec_resumes_and_the_committed_spec_is_recognised(tmp_path, capsys):
    from linn_bench.sweeps.spec import load_spec
    from linn_bench.sweeps.table import check_same_spec

    results = tmp_path / "results"
    _committed_robustness(results)
    check_same_spec(load_spec("robustness"), results)  # the built-in that made it: a resume, not a clash
    spec = spec_file(tmp_path, """
        name = "mine"
        tasks = ["two_joint"]
        methods = ["pd"]
        seeds = [0]
        [set]
        "episode.duration" = 1.0
    """)
    args = ["sweep", str(spec), "--results-dir", str(results), "--workers", "1", "--quiet"]
    assert main(args) == 0
    stored = json.loads((results / "sweeps" / "mine" / "sweep.json").read_text())
    assert stored["spec_sha256"] == load_spec(spec).identity
    capsys.readouterr()
    assert main(args) == 0  # the same spec again: resumed
    assert "1 already done" in capsys.readouterr().out
    spec.write_text(spec.read_text().replace("seeds = [0]", "seeds = [0, 1]"))  # now a different spec
    assert main(args) == 2
    one_line_error(capsys)
    assert main([*args, "--force"]) == 0  # asked for: the table is replaced, the runs stay
    rows = list(csv.DictReader(open(results / "sweeps" / "mine" / "runs.csv")))
    assert [r["seed"] for r in rows] == ["0", "1"]


# --- A: filtered leaderboards -------------------------------------------------------------------


@pytest.mark.parametrize("view", ["--config", "--all"])
def test_a_filtered_leaderboard_is_written_beside_the_main_table(tmp_path, capsys, view):
    results = tmp_path / "results"
    results.mkdir()
    shutil.copytree(COMMITTED / "reference", results / "reference")
    for name in ("LEADERBOARD.md", "leaderboard.csv"):
        shutil.copy(COMMITTED / name, results / name)
    main_md, main_csv = sha(results / "LEADERBOARD.md"), sha(results / "leaderboard.csv")
    n_lines = len((results / "LEADERBOARD.md").read_text().splitlines())
    chash = sorted(p.name for p in (results / "reference" / "runs" / "two_joint" / "pd").iterdir())[0]
    args = ["--config", chash] if view == "--config" else ["--all"]
    assert main(["leaderboard", *args, "--results-dir", str(results)]) == 0
    out = capsys.readouterr().out
    assert sha(results / "LEADERBOARD.md") == main_md and sha(results / "leaderboard.csv") == main_csv
    assert len((results / "LEADERBOARD.md").read_text().splitlines()) == n_lines
    suffix = f".config-{chash}" if view == "--config" else ".all"
    md, table = results / f"LEADERBOARD{suffix}.md", results / f"leaderboard{suffix}.csv"
    assert md.is_file() and table.is_file() and str(md) in out
    if view == "--config":
        assert {r["config_hash"] for r in csv.DictReader(open(table))} == {chash}


# --- A: plot and replay --save ------------------------------------------------------------------


def test_plot_refuses_to_replace_a_figure_unless_forced(pd_run, tmp_path, capsys):
    out = tmp_path / "figs"
    out.mkdir()
    mine = out / "tracking.png"
    mine.write_bytes(b"my own figure")
    assert main(["plot", str(pd_run), "--out-dir", str(out)]) == 2
    err = one_line_error(capsys)
    assert str(mine) in err and "--force" in err
    assert mine.read_bytes() == b"my own figure"
    assert main(["plot", str(pd_run), "--out-dir", str(out), "--force"]) == 0
    assert mine.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_save_refuses_to_replace_a_file_unless_forced(pd_run, tmp_path, capsys):
    target = tmp_path / "mine.rrd"
    target.write_bytes(b"my recording")
    assert main(["replay", str(pd_run), "--save", str(target)]) == 2
    err = one_line_error(capsys)
    assert str(target) in err and "--force" in err
    assert target.read_bytes() == b"my recording"
    assert main(["replay", str(pd_run), "--save", str(target), "--force"]) == 0
    assert target.read_bytes() != b"my recording" and target.stat().st_size > 100


def test_plot_sweep_refuses_to_replace_the_committed_plots(tmp_path, capsys):
    results = tmp_path / "results"
    folder = _committed_robustness(results)
    before = tree(folder / "plots")
    assert main(["plot", "--sweep", "robustness", "--results-dir", str(results)]) == 2
    assert "--force" in one_line_error(capsys)
    assert tree(folder / "plots") == before


# --- B1: a port in TIME-WAIT --------------------------------------------------------------------


def test_a_port_in_time_wait_is_free_for_the_web_viewer():
    from linn_bench.viewer.webviewer import claim_port

    server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the viewer's own servers (Rust) do
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    client = socket.create_connection(("127.0.0.1", port))
    conn, _ = server.accept()
    conn.close()  # the server side closes first: its end of the connection stays in TIME-WAIT
    time.sleep(0.05)
    client.close()
    server.close()
    time.sleep(0.05)
    assert claim_port("127.0.0.1", port, "--port") == port


def test_a_port_someone_listens_on_is_still_refused():
    from linn_bench.core.errors import UsageError
    from linn_bench.viewer.webviewer import claim_port

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as server:
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        with pytest.raises(UsageError, match="not available"):
            claim_port("127.0.0.1", server.getsockname()[1], "--port")


# --- B2: leaderboard --sweep of an unknown name ------------------------------------------------


def test_an_unknown_sweep_lists_the_sweep_names(tmp_path, capsys):
    for name in ("alpha", "beta"):
        (tmp_path / "sweeps" / name).mkdir(parents=True)
        (tmp_path / "sweeps" / name / "runs.parquet").write_bytes(b"")
    assert main(["leaderboard", "--sweep", "nosuch", "--results-dir", str(tmp_path)]) == 2
    err = one_line_error(capsys)
    assert err.endswith("sweeps there: alpha, beta") and "runs.parquet," not in err


# --- B3 + B9: an interrupted sweep --------------------------------------------------------------


def test_an_interrupted_sweep_marks_its_jobs_not_failed_and_keeps_the_partial_recording(tmp_path):
    results = tmp_path / "results"
    spec = spec_file(tmp_path, """
        name = "stopped"
        tasks = ["two_joint"]
        methods = ["pd"]
        seeds = [0, 1, 2]
        [set]
        "episode.duration" = 600.0
    """)
    proc = subprocess.Popen([sys.executable, "-m", "linn_bench", "sweep", str(spec), "--results-dir", str(results),
                             "--workers", "1", "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=ENV, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        while not list(results.glob("runs/two_joint/pd/*/.seed*.tmp/.episode.mcap.*")):  # a run is recording
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.2)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    rows = list(csv.DictReader(open(results / "sweeps" / "stopped" / "runs.csv")))
    assert sorted(r["status"] for r in rows) == ["interrupted", "not run", "not run"]
    meta = json.loads((results / "sweeps" / "stopped" / "sweep.json").read_text())
    assert meta["failures"] == [] and "failed" not in meta["statuses"]
    # B9: the interrupted run keeps its recording as the docs say, and leaves no temporary folder
    config_dir = next((results / "runs" / "two_joint" / "pd").iterdir())
    stopped = next(r for r in rows if r["status"] == "interrupted")
    partial = config_dir / f"seed{stopped['seed']}.partial" / "episode.partial.mcap"
    assert partial.is_file()
    assert not list(config_dir.glob("*.tmp")), sorted(p.name for p in config_dir.iterdir())
    # the sweep's leaderboard counts them as not run, not as failed
    assert main(["leaderboard", "--sweep", "stopped", "--results-dir", str(results)]) == 0
    lines = (results / "sweeps" / "stopped" / "LEADERBOARD.md").read_text().splitlines()
    header = next(line for line in lines if line.startswith("| task |"))
    row = next(line for line in lines if line.startswith("| two_joint | pd |"))
    cells = dict(zip([c.strip() for c in header.split("|")], [c.strip() for c in row.split("|")]))
    assert cells["failed"] == "0" and cells["not run"] == "3"


# --- B4: plot --sweep with no finished run ------------------------------------------------------


def test_plot_sweep_without_a_finished_run_is_an_error(tmp_path, capsys):
    from linn_bench.sweeps import table
    from linn_bench.sweeps.jobs import expand
    from linn_bench.sweeps.spec import load_spec

    spec = load_spec(spec_file(tmp_path, """
        name = "unrun"
        tasks = ["two_joint"]
        methods = ["pd"]
        [grid]
        "plant.payload_kg" = [0.0, 0.5]
    """))
    table.write_table(spec, expand(spec, tmp_path), {}, tmp_path)  # every job "not run"
    assert main(["plot", "--sweep", "unrun", "--results-dir", str(tmp_path)]) == 2
    assert "no finished run" in one_line_error(capsys)
    assert not (tmp_path / "sweeps" / "unrun" / "plots").exists()


# --- B5: a huge spec ------------------------------------------------------------------------------


def test_a_spec_of_millions_of_jobs_is_refused_at_once(tmp_path):
    values = ", ".join(str(v) for v in range(100))
    spec = spec_file(tmp_path, f"""
        name = "huge"
        tasks = ["two_joint"]
        methods = ["pd", "oracle"]
        seeds = [0, 1]
        [set]
        "episode.duration" = -1.0
        [grid]
        "plant.payload_kg" = [{values}]
        "plant.friction_scale" = [{values}]
        "reference.omega" = [{", ".join(f"[{v}]" for v in range(1, 51))}]
    """)
    proc = cli("sweep", str(spec), "--results-dir", str(tmp_path / "results"), timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "2,000,000 jobs" in proc.stderr and "--max-jobs" in proc.stderr


# --- B6: an unreachable Ray address --------------------------------------------------------------


@pytest.mark.parametrize("address, host", [("nonsense:1", "nonsense"), ("127.0.0.1:1", "127.0.0.1")])
def test_an_unreachable_ray_address_is_one_line_naming_the_host(tmp_path, address, host):
    pytest.importorskip("ray")
    spec = spec_file(tmp_path, """
        name = "far"
        tasks = ["two_joint"]
        methods = ["pd"]
        [set]
        "episode.duration" = 1.0
    """)
    env = {k: v for k, v in ENV.items() if not k.startswith("RAY_")}
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "linn_bench", "sweep", str(spec), "--executor", "ray",
                           "--address", address, "--results-dir", str(tmp_path / "results"), "--quiet"],
                          capture_output=True, text=True, env=env, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and host in err and "token" not in err.lower(), err
    assert time.monotonic() - t0 < 45


# --- B7 + B8: reproduce on an empty results directory -------------------------------------------


def test_reproduce_report_only_without_runs_says_so_and_writes_nothing(tmp_path, capsys):
    results = tmp_path / "results"
    results.mkdir()
    assert main(["reproduce", "--quick", "--report-only", "--results-dir", str(results)]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # the groups' timing lines come first
    assert "no finished run" in err and "linn-bench reproduce" in err and "budget" not in err
    assert not (results / "REPRODUCTION.md").exists()


def test_reproduce_starts_no_group_that_does_not_fit_the_budget(tmp_path, capsys):
    results = tmp_path / "results"
    t0 = time.monotonic()
    assert main(["reproduce", "--quick", "--budget-min", "0.1", "--results-dir", str(results)]) == 0
    assert time.monotonic() - t0 < 30  # the quick groups are estimated at 13-33 s each: none starts
    assert not list(results.glob("runs/**/result.json")) and not list(results.glob("models/**/train.json"))
    summary = json.loads((results / "reproduction" / "summary.json").read_text())
    skipped = [g for g in summary["groups"] if g.get("skipped_reason")]
    assert {g["group"] for g in skipped} >= {"paper", "period", "presets", "vsweep", "gains", "scores"}
