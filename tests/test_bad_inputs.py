"""A hostile user's inputs: each gives a one-line error with exit code 2, or a recorded result, and
never changes a file of the results tree it was pointed at.

The results tree is seeded with real completed runs (pd, and linn with its dataset and model) before
the first case; every case hashes the whole tree before and after.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from linn_bench.cli import main
from linn_bench.experiment import run as experiment
from linn_bench.reports.board import collect

SMALL = ["--set", "data.n_samples=300", "--set", "data.n_train=250"]


def tree(root: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every file under ``root``."""
    out = {}
    for dirpath, _, files in os.walk(root):
        for name in files:
            path = Path(dirpath) / name
            out[path.relative_to(root).as_posix()] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def seeded(tmp_path_factory) -> Path:
    """A results tree holding a completed pd run and a completed linn run (dataset, model, MCAP)."""
    root = tmp_path_factory.mktemp("seeded")
    results = root / "results"
    assert main(["run", "two_joint", "--method", "pd", "--duration", "0.5", "--results-dir", str(results),
                 "--quiet"]) == 0
    assert main(["run", "two_joint", "--method", "linn", "--duration", "0.5", "--results-dir", str(results),
                 "--quiet", *SMALL]) == 0
    (root / "a_file").write_text("not a directory\n")
    garbled = root / "garbled.mcap"
    garbled.write_bytes(np.random.default_rng(0).bytes(4000))
    _foreign_mcap(root / "foreign.mcap")
    (root / "readonly").mkdir()
    os.chmod(root / "readonly", 0o500)
    return root


def _foreign_mcap(path: Path) -> None:
    """A valid MCAP written by another tool: a /joint_state channel whose payloads are not JSON."""
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        writer = Writer(fh)
        writer.start()
        schema = writer.register_schema("raw", "ros2msg", b"")
        channel = writer.register_channel("/joint_state", "cdr", schema)
        for k in range(5):
            writer.add_message(channel, k, b"\x00\x01\xffbinary", k)
        writer.finish()


R = "{results}"
ROOT = "{root}"
PD_RUN = "{pd_run}"
# (id, argv, expected exit code, a piece of the one stderr line)
CASES = [
    # seeds and durations
    ("seed-2^32", ["run", "two_joint", "--method", "pd", "--seed", "4294967296"], 2, "[0, 2^32)"),
    ("seed-negative", ["run", "two_joint", "--method", "pd", "--seed", "-1"], 2, "[0, 2^32)"),
    ("seed-text", ["run", "two_joint", "--method", "pd", "--seed", "x"], 2, "--seed takes a whole number"),
    ("train-seed-2^32", ["train", "two_joint", "--method", "linn", "--seed", "4294967296"], 2, "[0, 2^32)"),
    ("duration-inf", ["run", "two_joint", "--method", "pd", "--duration", "inf"], 2, "episode.duration"),
    ("duration-1e9", ["run", "two_joint", "--method", "pd", "--duration", "1e9"], 2, "[0.01, 600]"),
    ("duration-below-one-step", ["run", "two_joint", "--method", "pd", "--duration", "0.004"], 2, "one control step"),
    ("duration-nan", ["run", "two_joint", "--method", "pd", "--duration", "nan"], 2, "episode.duration"),
    ("duration-negative", ["run", "two_joint", "--method", "pd", "--duration", "-3"], 2, "episode.duration"),
    ("duration-text", ["run", "two_joint", "--method", "pd", "--duration", "long"], 2, "number of seconds"),
    ("set-duration-0.001", ["run", "two_joint", "--method", "pd", "--set", "episode.duration=0.001"], 2,
     "episode.duration"),
    # non-finite and out-of-range settings
    ("amplitude-nan", ["run", "two_joint", "--method", "pd", "--set", "reference.amplitude=NaN"], 2,
     "reference.amplitude must hold finite numbers"),
    ("initial-qd-nan", ["run", "two_joint", "--method", "pd", "--set", "initial.qd=NaN"], 2, "initial.qd"),
    ("initial-q-inf", ["run", "two_joint", "--method", "pd", "--set", "initial.q=[Infinity,0]"], 2, "initial.q"),
    ("omega-negative", ["run", "two_joint", "--method", "pd", "--set", "reference.omega=-1"], 2, "reference.omega"),
    ("kv-infinity", ["run", "two_joint", "--method", "pd", "--set", "control.Kv=Infinity"], 2, "control.Kv"),
    ("kv-negative", ["run", "two_joint", "--method", "pd", "--set", "control.Kv=[-200,-200]"], 2, "control.Kv"),
    ("gamma-nan", ["run", "two_joint", "--method", "linn", "--set", "control.gamma=NaN"], 2, "control.gamma"),
    ("gamma-zero", ["run", "two_joint", "--method", "linn", "--set", "control.gamma=0"], 2, "control.gamma"),
    ("kappa-1e300", ["run", "two_joint", "--method", "linn", "--set", "control.kappa=1e300"], 2, "control.kappa"),
    ("f-negative", ["run", "two_joint", "--method", "linn", "--set", "control.f=-1"], 2, "control.f"),
    ("lambda-wrong-length", ["run", "two_joint", "--method", "pd", "--set", "control.Lambda=[1,2,3]"], 2,
     "control.Lambda"),
    ("eps-n-text", ["run", "two_joint", "--method", "pd", "--set", "control.eps_N=\"big\""], 2, "control.eps_N"),
    ("leak-sideways", ["run", "two_joint", "--method", "linn", "--set", "control.leak=\"sideways\""], 2,
     "control.leak must be one of"),
    ("robust-number", ["run", "two_joint", "--method", "pd", "--set", "control.robust=1"], 2, "control.robust"),
    ("adapt-pd", ["run", "two_joint", "--method", "pd", "--set", "control.adapt=true"], 2, "control.adapt"),
    ("adapt-lnn", ["run", "two_joint", "--method", "lnn", "--set", "control.adapt=true"], 2, "control.adapt"),
    ("adapt-delan", ["run", "three_joint", "--method", "delan", "--set", "control.adapt=true"], 2, "control.adapt"),
    ("sim-window-zero", ["run", "two_joint", "--method", "pd", "--set", "episode.sim_window_s=0"], 2,
     "episode.sim_window_s"),
    ("sim-window-negative", ["run", "two_joint", "--method", "pd", "--set", "episode.sim_window_s=-1"], 2,
     "episode.sim_window_s"),
    ("initial-q-past-the-bound", ["run", "two_joint", "--method", "pd", "--duration", "0.5", "--quiet", "--set",
                                  "initial.q=[7,0]"], 2, "initial.q: joint 1 = 7 rad is past episode.q_bound"),
    ("q-bound-zero", ["run", "two_joint", "--method", "pd", "--set", "episode.q_bound=0"], 2, "episode.q_bound"),
    ("record-number", ["run", "two_joint", "--method", "pd", "--set", "episode.record=3"], 2, "episode.record"),
    ("mass-scale-zero", ["run", "two_joint", "--method", "pd", "--set", "plant.mass_scale=0"], 2, "plant.mass_scale"),
    ("payload-nan", ["run", "two_joint", "--method", "pd", "--set", "plant.payload_kg=NaN"], 2, "plant.payload_kg"),
    # data presets
    ("bit-period-zero", ["run", "two_joint", "--method", "linn", "--set", "data.bit_period=0"], 2, "data.bit_period"),
    ("n-samples-negative", ["run", "two_joint", "--method", "linn", "--set", "data.n_samples=-5"], 2,
     "data.n_samples"),
    ("n-train-above-n-samples", ["run", "two_joint", "--method", "linn", "--set", "data.n_train=6000"], 2,
     "0 < n_train < data.n_samples"),
    ("n-train-zero", ["train", "two_joint", "--method", "linn", "--set", "data.n_train=0"], 2, "data.n_train"),
    ("levels-one-row", ["run", "two_joint", "--method", "linn", "--set", "data.levels=[[1,2]]"], 2,
     "data.levels must be 2 pairs"),
    ("levels-triples", ["run", "two_joint", "--method", "linn", "--set", "data.levels=[[1,2,3],[4,5,6]]"], 2,
     "data.levels"),
    ("collection-impossible", ["run", "two_joint", "--method", "linn", "--quiet", "--results-dir", f"{ROOT}/scratch",
                               "--set", "data.qd_bound=0.01", "--set", "data.n_samples=200", "--set", "data.n_train=150"],
     2, "data collection kept only 0 of 200 samples"),
    ("qd-bound-zero", ["collect", "two_joint", "--set", "data.qd_bound=0"], 2, "data.qd_bound"),
    ("collect-bit-period", ["collect", "two_joint", "--set", "data.bit_period=0.001"], 2, "data.bit_period"),
    ("collect-non-data-key", ["collect", "two_joint", "--set", "control.Kv=1"], 2, "only data.* keys"),
    ("three-joint-test-periods", ["run", "three_joint", "--method", "linn", "--set", "data.test_periods=[-1]"], 2,
     "data.test_periods"),
    ("preset-unknown", ["run", "two_joint", "--method", "linn", "--set", "data.preset=chirp"], 2,
     "choose from: paper, workspace"),
    # model and train options
    ("identify-gelu", ["identify", "delan_character", "--method", "delan", "--set", "model.activation=\"gelu\""], 2,
     "model.activation"),
    ("delan-gelu", ["run", "two_joint", "--method", "delan", "--set", "model.activation=\"gelu\""], 2,
     "model.activation"),
    ("lnn-relu", ["run", "two_joint", "--method", "lnn", "--set", "model.activation=\"relu\""], 2, "model.activation"),
    ("lnn-width-zero", ["train", "two_joint", "--method", "lnn", "--set", "model.width=0"], 2, "model.width"),
    ("delan-epsilon-negative", ["run", "two_joint", "--method", "delan", "--set", "model.diagonal_epsilon=-1"], 2,
     "model.diagonal_epsilon"),
    ("linn-mlp-gelu", ["run", "two_joint", "--method", "linn-mlp", "--set", "model.activation=\"gelu\""], 2,
     "model.activation"),
    ("linn-dictionary-two-joint", ["run", "two_joint", "--method", "linn", "--set", "model.features=\"dictionary\""],
     2, "model.features"),
    ("lstsq-on-mlp", ["run", "two_joint", "--method", "linn-mlp", "--set", "train.solver=\"lstsq\""], 2,
     "train.solver 'lstsq'"),
    ("epochs-zero", ["run", "two_joint", "--method", "delan", "--set", "train.epochs=0"], 2, "train.epochs"),
    ("lr-nan", ["train", "two_joint", "--method", "lnn", "--set", "train.lr=NaN"], 2, "train.lr"),
    ("control-period", ["run", "two_joint", "--method", "pd", "--set", "control.period=0.0015"], 2, "control.period"),
    # names, keys, commands
    ("unknown-key", ["run", "two_joint", "--method", "pd", "--set", "nokey=1"], 2, "unknown config key"),
    ("set-a-section", ["run", "two_joint", "--method", "pd", "--set", "episode=3"], 2, "episode"),
    ("name-path", ["run", "two_joint", "--method", "pd", "--name", "../evil"], 2, "--name takes"),
    ("name-hash", ["run", "two_joint", "--method", "pd", "--name", "0123456789"], 2, "--name takes"),
    ("name-seed", ["run", "two_joint", "--method", "pd", "--name", "seed3"], 2, "--name takes"),
    ("task-unknown", ["run", "four_joint", "--method", "pd"], 2, "invalid choice"),
    ("method-unknown", ["run", "two_joint", "--method", "nope"], 2, "invalid choice"),
    # files and directories
    ("results-dir-is-a-file", ["run", "two_joint", "--method", "pd", "--duration", "0.2", "--results-dir",
                               f"{ROOT}/a_file"], 2, "is a file"),
    ("results-dir-under-a-file", ["run", "two_joint", "--method", "pd", "--duration", "0.2", "--results-dir",
                                  f"{ROOT}/a_file/sub"], 2, "is a file"),
    ("results-dir-unwritable", ["run", "two_joint", "--method", "pd", "--duration", "0.2", "--results-dir",
                                "/sys/linn-bench-results"], 2, "cannot create"),
    ("train-results-dir-file", ["train", "two_joint", "--method", "linn", "--results-dir", f"{ROOT}/a_file"], 2,
     "is a file"),
    ("identify-results-dir-file", ["identify", "delan_character", "--method", "linn", "--results-dir", f"{ROOT}/a_file"],
     2, "is a file"),
    ("collect-results-dir-file", ["collect", "two_joint", "--results-dir", f"{ROOT}/a_file"], 2, "is a file"),
    ("leaderboard-results-dir-file", ["leaderboard", "--results-dir", f"{ROOT}/a_file"], 2, "is a file"),
    ("leaderboard-empty", ["leaderboard", "--results-dir", f"{ROOT}/nothing-here"], 2, "no result files"),
    ("leaderboard-unknown-config", ["leaderboard", "--config", "ffffffffff"], 2, "no result files of configuration"),
    ("plot-missing", ["plot", f"{ROOT}/missing.mcap"], 2, "no such file"),
    ("plot-garbled", ["plot", f"{ROOT}/garbled.mcap"], 2, "not an MCAP file"),
    ("plot-foreign", ["plot", f"{ROOT}/foreign.mcap", "--out-dir", f"{ROOT}/figs"], 2, "not JSON"),
    ("plot-out-dir-is-a-file", ["plot", PD_RUN, "--out-dir", f"{ROOT}/a_file"], 2, "--out-dir needs a directory"),
    ("plot-a-group-dir", ["plot", f"{R}/runs/two_joint/pd", "--out-dir", f"{ROOT}/figs"], 2, "holds no episode.mcap"),
    ("replay-garbled", ["replay", f"{ROOT}/garbled.mcap", "--save", f"{ROOT}/x.rrd"], 2, "not an MCAP file"),
    ("replay-save-not-rrd", ["replay", f"{ROOT}/garbled.mcap", "--save", f"{ROOT}/x.txt"], 2, ".rrd"),
    # recorded results: exit 0, a new run directory, nothing earlier touched
    ("probe-other-duration", ["run", "two_joint", "--method", "pd", "--duration", "0.3", "--quiet"], 0, None),
    ("probe-other-amplitude", ["run", "two_joint", "--method", "pd", "--duration", "0.5", "--quiet", "--set",
                               "reference.amplitude=0.2"], 0, None),
    ("probe-named", ["run", "two_joint", "--method", "pd", "--duration", "0.5", "--quiet", "--name", "probe"], 0, None),
    ("huge-gain-diverges", ["run", "two_joint", "--method", "pd", "--duration", "0.5", "--quiet", "--set",
                            "control.Kv=[1e5,1e5]"], 0, None),
    ("linn-probe-reuses-model", ["run", "two_joint", "--method", "linn", "--duration", "0.3", "--quiet", *SMALL], 0,
     None),
]


def _fill(argv: list[str], results: Path, root: Path) -> list[str]:
    pd_run = str(next(results.glob("runs/two_joint/pd/*/seed0")))
    out = [a.replace(PD_RUN, pd_run).replace(R, str(results)).replace(ROOT, str(root)) for a in argv]
    if "--results-dir" not in out and out[0] in ("run", "train", "collect", "identify", "leaderboard"):
        out += ["--results-dir", str(results)]
    return out


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input(case, seeded: Path, capsys, monkeypatch):
    _, argv, code, needle = case
    results = seeded / "results"
    monkeypatch.chdir(seeded)  # a relative default results/ would land in the tmp tree, not the repo
    before = tree(results)
    assert main(_fill(argv, results, seeded)) == code
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    after = tree(results)
    assert {k: after.get(k) for k in before} == before, "a file of the results tree changed"
    if code == 2:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1, captured.err
        assert lines[0].startswith("linn-bench") and needle in lines[0]
        assert after == before, "an error left a new file in the results tree"
    else:
        assert captured.err.strip() == ""
        result_files = set(after) - set(before)
        assert any(k.endswith("result.json") for k in result_files)


def test_at_least_forty_cases():
    assert len(CASES) >= 40


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_read_only_results_dir(seeded: Path, capsys):
    assert main(["run", "two_joint", "--method", "pd", "--duration", "0.2", "--quiet",
                 "--results-dir", str(seeded / "readonly")]) == 2
    assert "cannot" in capsys.readouterr().err


def test_full_disk_keeps_the_earlier_result(seeded: Path, capsys, monkeypatch):
    """ENOSPC while writing result.json: exit 2, one line, the earlier run and recording untouched."""
    results = seeded / "results"
    before = tree(results)

    def full(path, write):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(experiment, "atomic_write", full)
    assert main(["run", "two_joint", "--method", "pd", "--duration", "0.5", "--quiet",
                 "--results-dir", str(results)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0]
    assert tree(results) == before


@pytest.mark.parametrize("content", [b"\x00\xff random bytes", b'{"task": "two_joint", "method": "pd", "seed": "zero"}',
                                     b'{"task": "two_joint", "method": "pd", "seed": 0, "status": "ok", "config": {},'
                                     b' "metrics": {"eps_max": 3}}', b"[1, 2, 3]",
                                     b'{"task": "two_joint", "method": "pd", "seed": 0, "status": "ok", "config": {},'
                                     b' "metrics": [1, 2]}', b'{"task": "two_joint", "method": "pd", "seed": 0}'])
def test_leaderboard_skips_a_malformed_result_with_one_warning(seeded: Path, tmp_path: Path, content, capsys):
    import shutil

    results = tmp_path / "results"
    shutil.copytree(seeded / "results", results)
    bad = results / "runs" / "two_joint" / "pd" / "0123456789" / "seed0" / "result.json"
    bad.parent.mkdir(parents=True)
    bad.write_bytes(content)
    assert main(["leaderboard", "--results-dir", str(results), "--all"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "skipping" in lines[0] and str(bad) in lines[0]
    text = (results / "LEADERBOARD.all.md").read_text()  # --all: beside the main table
    assert "| two_joint | pd " in text and "| two_joint | linn " in text and "0123456789" not in text.split("|")[2]


def test_python_dash_m_works_and_errors_have_no_traceback(seeded: Path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    ok = subprocess.run([sys.executable, "-m", "linn_bench", "list"], capture_output=True, text=True, env=env,
                        timeout=120)
    assert ok.returncode == 0 and "two_joint" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "linn_bench", "run", "two_joint", "--method", "pd",
                          "--set", "control.kappa=1e300", "--results-dir", str(seeded / "results")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "Traceback" not in bad.stderr
    assert "control.kappa" in bad.stderr


def test_leaderboard_reads_the_seeded_runs_and_names_their_hashes(seeded: Path, tmp_path: Path):
    import shutil

    results = tmp_path / "results"
    shutil.copytree(seeded / "results", results)
    board = collect(results, every=True)
    pd = [r for r in board.rows if r.method == "pd"]
    hashes = {json.loads(p.read_text())["config_hash"] for p in results.glob("runs/two_joint/pd/*/seed0/result.json")}
    assert {r.config_hash for r in pd} == hashes and all(r.seed_independent for r in pd)
