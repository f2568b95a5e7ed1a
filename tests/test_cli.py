"""The command line: listing, config resolution, and one-line usage errors with exit code 2."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from linn_bench.cli import main


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "linn_bench.cli", *args], capture_output=True, text=True, timeout=120)


def test_list_names_tasks_and_methods(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in ("two_joint", "three_joint", "linn", "linn-convex", "oracle", "pd", "delan", "lnn"):
        assert name in out


@pytest.mark.parametrize(
    "args,needle",
    [
        (["run", "four_joint", "--method", "linn"], "choose from 'two_joint', 'three_joint'"),
        (["run", "two_joint", "--method", "nope"], "choose from 'linn'"),
        (["collect", "two_joint", "--bogus"], "unrecognized arguments: --bogus"),
        (["run", "two_joint", "--method", "pd", "--set", "control.Kvv=3"], "keys of control:"),
        (["run", "two_joint", "--method", "pd", "--set", "control.Kv=\"x\""], "control.Kv takes one number"),
        (["run", "two_joint", "--method", "pd", "--set", "reference.omega=[1,2,3]"], "reference.omega takes"),
        (["run", "two_joint", "--method", "pd", "--set", "plant.payload_kg=-2"], "payload_kg must be"),
        (["run", "two_joint", "--method", "linn", "--set", "data.preset=chirp"], "choose from: paper, workspace"),
        (["run", "two_joint", "--method", "pd", "--set", "noequals"], "KEY=VALUE"),
        (["run", "two_joint", "--method", "pd", "--duration", "-3"], "episode.duration (--duration) must be"),
        (["collect", "two_joint", "--seed", "x"], "--seed takes a whole number"),
        (["config", "two_joint", "--method", "linn", "--set", "control.leak=\"sideways\""], "control.leak must be one of"),
    ],
)
def test_bad_input_is_one_line_and_exit_code_2(args, needle, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert needle in lines[0]


def test_a_usage_error_in_a_real_process_has_no_traceback():
    proc = run_cli("run", "two_joint", "--method", "pd", "--set", "control.nope=1")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr


def test_config_prints_the_papers_settings_and_applies_overrides(capsys):
    assert main(["config", "two_joint", "--method", "linn-mlp", "--set", "control.Kv=[7,8]",
                 "--set", "reference.amplitude=0.2", "--set", "plant.payload_kg=0.5"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["control"]["Lambda"] == [15.0, 15.0] and cfg["control"]["eps_N"] == [0.001, 0.001]
    assert cfg["control"]["f"] == 2.0 and cfg["control"]["robust"] is True
    assert cfg["control"]["Kv"] == [7.0, 8.0]
    assert cfg["reference"]["amplitude"] == [0.2, 0.2]
    assert cfg["plant"]["payload_kg"] == 0.5
    assert main(["config", "three_joint", "--method", "linn"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["control"]["Kv"] == [5.0, 60.0, 5.0] and cfg["control"]["eps_N"] == [0.01, 0.01, 0.001]
    assert cfg["initial"]["q"] == [0.0001, 0.01, 0.05]


def test_config_per_method_defaults_match_the_paper(capsys):
    expected = {"linn": (20.0, 1.0, 0.1, True), "linn-aug": (20.0, 10.0, 0.1, True),
                "linn-convex": (25.0, 1.0, 1.0, True), "linn-offline": (20.0, 1.0, 0.1, False)}
    for method, (kv, f, kappa, adapt) in expected.items():
        assert main(["config", "two_joint", "--method", method]) == 0
        c = json.loads(capsys.readouterr().out)["control"]
        assert (c["Kv"][0], c["f"], c["kappa"], c["adapt"], c["robust"]) == (kv, f, kappa, adapt, False)


def test_collect_from_the_cli(tmp_path):
    proc = run_cli("collect", "two_joint", "--seed", "3", "--results-dir", str(tmp_path), "--set", "data.n_samples=150",
                   "--set", "data.n_train=100")
    assert proc.returncode == 0, proc.stderr
    assert "samples   150 (train 100, test 50)" in proc.stdout
    assert list((tmp_path / "datasets" / "two_joint").glob("paper-seed3-*.npz"))
