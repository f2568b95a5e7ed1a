"""The committed results are a reference no run rewrites (issue 22, item 7).

A run writes into the user's tree (``results/runs/``, git-ignored); the reference
(``results/reference/runs/``) is written only when asked in so many words (``--into reference``).
The leaderboard reads both and shows a run of yours beside the reference's, with what it overrides.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import pytest

from linn_bench.cli import main
from linn_bench.core import paths
from linn_bench.experiment import config
from linn_bench.sweeps.jobs import expand
from linn_bench.sweeps.spec import GridBlock, SweepSpec

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "results" / "reference"


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _tree_digest(folder: Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): _sha(p) for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def results(tmp_path: Path) -> Path:
    """A results directory holding a copy of the reference's pd and oracle runs on two_joint."""
    out = tmp_path / "results"
    for method in ("pd", "oracle"):
        shutil.copytree(REFERENCE / "runs" / "two_joint" / method, out / "reference" / "runs" / "two_joint" / method)
    shutil.copy(REFERENCE / paths.REFERENCE_MACHINE_FILE, out / "reference" / paths.REFERENCE_MACHINE_FILE)
    return out


def test_the_committed_runs_are_the_reference_and_a_users_runs_are_git_ignored():
    if not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    tracked = subprocess.run(["git", "ls-files", "results/runs", "results/reference/runs"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
    assert tracked and all(p.startswith("results/reference/runs/") for p in tracked)
    ignored = subprocess.run(["git", "check-ignore", "-q", "results/runs/two_joint/linn/0123456789/seed0/result.json"],
                             cwd=ROOT)
    kept = subprocess.run(["git", "check-ignore", "-q", "results/reference/runs/two_joint/linn/x/seed0/result.json"],
                          cwd=ROOT)
    assert ignored.returncode == 0 and kept.returncode == 1


def test_a_run_writes_beside_the_reference_never_over_it(results: Path, capsys):
    before = _tree_digest(results / "reference")
    cfg = config.resolve("two_joint", "pd")
    reference_run = paths.run_dir(results, "two_joint", "pd", 0, cfg, reference=True)
    assert (reference_run / "result.json").is_file()  # the same configuration as the run below
    assert main(["run", "two_joint", "--method", "pd", "--results-dir", str(results), "--quiet"]) == 0
    mine = paths.run_dir(results, "two_joint", "pd", 0, cfg)
    assert str(mine) in capsys.readouterr().out
    assert _tree_digest(results / "reference") == before  # not one byte of the reference changed
    result = json.loads((mine / "result.json").read_text())
    assert result["run_dir"] == mine.relative_to(results).as_posix()
    machine = result["machine"]
    assert machine["cores"] >= 1 and machine["cpu"] and machine["platform"]
    assert paths.find_run_dir(results, "two_joint", "pd", 0, cfg) == mine  # yours first when you have one
    shutil.rmtree(results / "runs")
    assert paths.find_run_dir(results, "two_joint", "pd", 0, cfg) == reference_run  # else the reference's
    assert paths.find_run_dir(results, "two_joint", "pd", 1, cfg) is None


def test_the_leaderboard_shows_your_runs_beside_the_reference_with_their_overrides(results: Path, capsys):
    assert main(["leaderboard", "--results-dir", str(results)]) == 0
    assert (results / "LEADERBOARD.md").is_file()  # the reference alone: the main files
    reference_md = _sha(results / "LEADERBOARD.md")
    assert main(["run", "two_joint", "--method", "pd", "--results-dir", str(results), "--quiet", "--duration", "0.5",
                 "--set", "control.Kv=[30, 30]", "--name", "stiff"]) == 0
    capsys.readouterr()
    assert main(["leaderboard", "--results-dir", str(results)]) == 0
    assert "your runs beside the reference" in capsys.readouterr().out
    assert _sha(results / "LEADERBOARD.md") == reference_md  # the reference's leaderboard left as it was
    text = (results / "LEADERBOARD.yours.md").read_text()
    line = next(l for l in text.splitlines() if l.startswith("| pd · yours"))
    assert line.startswith("| pd · yours (stiff): control.Kv = [30.0, 30.0]; duration 0.5 s |")
    assert "Not shown" not in text
    rows = list(csv.DictReader(open(results / "leaderboard.yours.csv")))
    assert sorted((r["method"], r["origin"]) for r in rows) == [("oracle", "reference"), ("pd", "reference"),
                                                                ("pd", "yours")]
    # the timings of two machines are never mixed unnamed: the reference's machine is named once, and
    # a run of yours (made here) is named by its own record
    reference_machine = json.loads((results / "reference" / paths.REFERENCE_MACHINE_FILE).read_text())["cpu"]
    assert reference_machine in text.split("## Headline")[0]
    assert main(["leaderboard", "--results-dir", str(results), "--reference"]) == 0
    assert "· yours" not in (results / "LEADERBOARD.md").read_text()


def test_into_reference_is_the_deliberate_way_to_write_the_reference(results: Path):
    assert main(["run", "two_joint", "--method", "pd", "--results-dir", str(results), "--quiet", "--duration", "0.5",
                 "--into", "reference"]) == 0
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 0.5})
    folder = paths.run_dir(results, "two_joint", "pd", 0, cfg, reference=True)
    result = json.loads((folder / "result.json").read_text())
    assert result["run_dir"] == folder.relative_to(results / "reference").as_posix()  # relative to its tree's root
    assert not (results / "runs").exists()
    spec = SweepSpec(name="t", tasks=("two_joint",), methods=("pd",), seeds=(0,), set={}, grid=(GridBlock({}),))
    (job,) = expand(spec, results, reference=True)
    assert job.run_dir.startswith("reference/runs/two_joint/pd/") and job.payload()["reference"] is True
    (job,) = expand(spec, results)
    assert job.run_dir.startswith("runs/two_joint/pd/") and "reference" not in job.payload()
