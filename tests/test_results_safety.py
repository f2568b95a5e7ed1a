"""Results that can never be lost or mixed: interrupted, failed and concurrent runs, damaged caches,
stale files."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from linn_bench.cli import main
from linn_bench.core import paths
from linn_bench.core.fileio import remove_stale_temps
from linn_bench.data import get_dataset
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.sim.recording import read_episode
from linn_bench.training import train as training

SMALL = {"data.n_samples": 300, "data.n_train": 250}
SMALL_ARGS = ["--set", "data.n_samples=300", "--set", "data.n_train=250"]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


def tree(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "linn_bench", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV)


def assert_consistent(run_dir: Path) -> dict:
    """result.json and episode.mcap of one run describe the same run, and nothing else is there."""
    result = json.loads((run_dir / "result.json").read_text())
    episode = read_episode(run_dir / "episode.mcap")
    assert episode.complete and episode.end["status"] == "complete"
    assert episode.metadata["config"] == result["config"]
    assert episode.metadata["config_hash"] == result["config_hash"] == paths.config_hash(result["config"])
    steps = int(round(result["config"]["episode"]["duration"] / result["config"]["control"]["period"]))
    assert len(episode.channels["/joint_state"]["t"]) == steps
    extra = ["final_model"] if result["config"]["control"]["adapt"] else []  # an adaptive run's final weights
    assert sorted(p.name for p in run_dir.iterdir()) == sorted(["episode.mcap", "result.json", *extra])
    return result


# --- interrupted and failed runs ---------------------------------------------------------------


def _start_and_catch_recording(args: list[str], group: Path) -> subprocess.Popen:
    """Start a run and return once its temporary recording holds data."""
    proc = cli(*args)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        temps = [p for d in group.glob(".seed0.*.tmp") for p in d.glob(".episode.mcap.*.tmp")]
        if temps and temps[0].stat().st_size > 20_000:
            return proc
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before it could be interrupted: {proc.communicate()}")
        time.sleep(0.005)
    proc.kill()
    raise AssertionError("no recording appeared")


@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGTERM, marks=pytest.mark.slow), signal.SIGKILL],
                         ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_an_interrupted_run_leaves_the_earlier_result_and_recording_intact(tmp_path: Path, sig):
    args = ["run", "two_joint", "--method", "pd", "--duration", "40", "--quiet", "--results-dir", str(tmp_path)]
    assert main(args) == 0
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 40.0})
    run_dir = paths.run_dir(tmp_path, "two_joint", "pd", 0, cfg)
    before = tree(run_dir)
    proc = _start_and_catch_recording(args, run_dir.parent)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=60)
    assert tree(run_dir) == before
    assert_consistent(run_dir)
    leftovers = sorted(p.name for p in run_dir.parent.iterdir())
    if sig == signal.SIGKILL:
        assert proc.returncode == -signal.SIGKILL
        temps = [p for p in run_dir.parent.iterdir() if p.name.startswith(".seed0.") and p.name.endswith(".tmp")]
        assert len(temps) == 1 and str(proc.pid) in temps[0].name
        with pytest.warns(UserWarning, match="truncated"):
            killed = read_episode(next(temps[0].glob(".episode.mcap.*.tmp")))
        assert 0 < len(killed.channels["/joint_state"]["t"]) < 4000
        assert remove_stale_temps(run_dir.parent) == temps  # its process is gone
        assert sorted(p.name for p in run_dir.parent.iterdir()) == [".seed0.lock", "seed0"]
    else:
        assert proc.returncode == 130 and err.strip().splitlines() == ["linn-bench: interrupted"]
        assert leftovers == [".seed0.lock", "seed0", "seed0.partial"]
        partial = read_episode(run_dir.parent / "seed0.partial" / "episode.partial.mcap")
        assert partial.complete and partial.end["status"] == "interrupted"
        assert 0 < len(partial.channels["/joint_state"]["t"]) < 4000
        assert [p.name for p in (run_dir.parent / "seed0.partial").iterdir()] == ["episode.partial.mcap"]


def test_a_run_that_fails_keeps_the_earlier_run_and_its_partial_recording(tmp_path: Path, monkeypatch):
    experiment.run("two_joint", "pd", 0, {"episode.duration": 0.5}, results_dir=tmp_path, progress=False)
    cfg = config.resolve("two_joint", "pd", {"episode.duration": 0.5})
    run_dir = paths.run_dir(tmp_path, "two_joint", "pd", 0, cfg)
    before = tree(run_dir)
    real = experiment.run_tracking

    def broken(task, cfg, controller, seed, recorder=None, predictor=None):
        for k in range(7):
            recorder.record("/joint_state", 0.01 * k, {"q": np.zeros(2), "qd": np.zeros(2)})
        raise RuntimeError("the plant caught fire")

    monkeypatch.setattr(experiment, "run_tracking", broken)
    with pytest.raises(RuntimeError, match="caught fire"):
        experiment.run("two_joint", "pd", 0, {"episode.duration": 0.5}, results_dir=tmp_path, progress=False)
    assert tree(run_dir) == before
    partial = read_episode(run_dir.with_name("seed0.partial") / "episode.partial.mcap")
    assert partial.end["status"] == "exception" and "caught fire" in partial.end["error"]
    assert len(partial.channels["/joint_state"]["t"]) == 7
    # the next complete run replaces the run and clears the stale partial
    monkeypatch.setattr(experiment, "run_tracking", real)
    experiment.run("two_joint", "pd", 0, {"episode.duration": 0.5}, results_dir=tmp_path, progress=False)
    assert sorted(p.name for p in run_dir.parent.iterdir()) == [".seed0.lock", "seed0"]
    assert_consistent(run_dir)


def test_record_false_leaves_no_old_recording(tmp_path: Path):
    first = experiment.run("two_joint", "pd", 0, {"episode.duration": 0.3}, results_dir=tmp_path, progress=False)
    second = experiment.run("two_joint", "pd", 0, {"episode.duration": 0.3, "episode.record": False},
                            results_dir=tmp_path, progress=False)
    assert first["run_dir"] == second["run_dir"]  # episode.record is cosmetic: the same configuration
    assert sorted(p.name for p in (tmp_path / second["run_dir"]).iterdir()) == ["result.json"]
    assert second["files"]["episode"] is None


def test_plot_writes_all_figures_or_none_and_removes_stale_ones(tmp_path: Path, monkeypatch):
    from linn_bench.reports import plots

    result = experiment.run("two_joint", "linn", 0, {**SMALL, "episode.duration": 0.5}, results_dir=tmp_path,
                            progress=False)
    out = tmp_path / "figs"
    assert sorted(p.name for p in plots.plot(tmp_path / result["run_dir"], out)) == ["simulation.png", "tracking.png"]
    before = tree(out)
    monkeypatch.setattr(plots, "simulation_figure", lambda episode, result=None: (_ for _ in ()).throw(RuntimeError("half-way")))
    with pytest.raises(RuntimeError):
        plots.plot(tmp_path / result["run_dir"], out, force=True)  # replacing them (asked for) fails half-way
    assert tree(out) == before  # tracking.png was not replaced alone
    monkeypatch.undo()
    pd = experiment.run("two_joint", "pd", 0, {"episode.duration": 0.3}, results_dir=tmp_path, progress=False)
    assert [p.name for p in plots.plot(tmp_path / pd["run_dir"], out, force=True)] == ["tracking.png"]
    assert sorted(p.name for p in out.iterdir()) == ["tracking.png"]  # no stale simulation.png


# --- self-healing caches -----------------------------------------------------------------------


def _damage_npz_truncate(npz: Path) -> None:
    npz.write_bytes(npz.read_bytes()[: npz.stat().st_size // 2])


def _damage_npz_crc(npz: Path) -> None:
    import zipfile

    with zipfile.ZipFile(npz) as zf:
        info = zf.getinfo("tau.npy")
    data = bytearray(npz.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + info.compress_size // 2
    data[start] ^= 0xFF
    npz.write_bytes(bytes(data))


def _damage_meta_split(npz: Path) -> None:
    meta = json.loads(npz.with_suffix(".json").read_text())
    del meta["split"]
    npz.with_suffix(".json").write_text(json.dumps(meta))


def _damage_meta_garbage(npz: Path) -> None:
    npz.with_suffix(".json").write_bytes(b"\x00garbage")


@pytest.mark.parametrize("damage", [_damage_npz_truncate, _damage_npz_crc, _damage_meta_split, _damage_meta_garbage],
                         ids=["truncated", "bad-crc", "no-split", "garbled-meta"])
def test_a_damaged_dataset_is_reported_once_and_collected_again(tmp_path: Path, damage, capsys):
    data = config.resolve("two_joint", "linn", SMALL)["data"]
    first = get_dataset("two_joint", data, 0, tmp_path, progress=False, record=False)
    npz = paths.dataset_path(tmp_path, "two_joint", data, 0)
    damage(npz)
    capsys.readouterr()
    again = get_dataset("two_joint", data, 0, tmp_path, progress=False, record=False)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged dataset cache" in err[0] and str(npz) in err[0]
    np.testing.assert_array_equal(again.tau, first.tau)
    get_dataset("two_joint", data, 0, tmp_path, progress=False, record=False)
    assert capsys.readouterr().err == ""  # healed: served from the cache, silently


@pytest.mark.parametrize("damage", ["truncate-tensors", "delete-train-json", "garble-model-json"])
def test_a_damaged_model_is_reported_once_and_trained_again(tmp_path: Path, damage, capsys):
    cfg = config.resolve("two_joint", "linn", SMALL)
    model, info, reused = training.ensure_trained("two_joint", "linn", 0, cfg, tmp_path, progress=False)
    assert reused is False
    folder = paths.model_dir(tmp_path, "two_joint", "linn", 0, cfg)
    if damage == "truncate-tensors":
        blob = folder / "model.safetensors"
        blob.write_bytes(blob.read_bytes()[:100])
    elif damage == "delete-train-json":
        (folder / "train.json").unlink()
    else:
        (folder / "model.json").write_text('{"format": "linn-bench-checkpoint/1", "method": "linn", "task": "two_joint"}')
    capsys.readouterr()
    again, _, reused = training.ensure_trained("two_joint", "linn", 0, cfg, tmp_path, progress=False)
    err = capsys.readouterr().err.strip().splitlines()
    assert reused is False and len(err) == 1 and "damaged model cache" in err[0]
    for key, value in model.state_dict().items():
        assert np.array_equal(value.numpy(), again.state_dict()[key].numpy())  # same seed, same weights
    assert training.ensure_trained("two_joint", "linn", 0, cfg, tmp_path, progress=False)[2] is True
    assert capsys.readouterr().err == ""


def test_train_and_run_say_whether_they_reused_the_model(tmp_path: Path, capsys):
    args = ["--results-dir", str(tmp_path), *SMALL_ARGS]
    assert main(["train", "two_joint", "--method", "linn", *args]) == 0
    assert "model trained and cached" in capsys.readouterr().out
    assert main(["train", "two_joint", "--method", "linn", *args]) == 0
    assert "model reused from the cache" in capsys.readouterr().out
    assert main(["run", "two_joint", "--method", "linn-offline", "--duration", "0.2", "--quiet", *args]) == 0
    out = capsys.readouterr().out
    assert "model reused from the cache" in out and "configuration" in out


# --- concurrency -------------------------------------------------------------------------------


@pytest.mark.slow
def test_two_runs_at_once_cold_and_warm_same_and_different_configurations(tmp_path: Path):
    base = ["run", "two_joint", "--method", "linn", "--results-dir", str(tmp_path), *SMALL_ARGS]
    # cold cache, the same configuration: one collects and trains, the other waits and reuses
    procs = [cli(*base, "--duration", "0.5") for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    stderr = "".join(err for _, err in outs)
    assert stderr.count("collecting two_joint dataset") == 1 and stderr.count("training linn") == 1
    said = sorted("reused" in out for out, _ in outs)
    assert said == [False, True]
    cfg = config.resolve("two_joint", "linn", {**SMALL, "episode.duration": 0.5})
    run_dir = paths.run_dir(tmp_path, "two_joint", "linn", 0, cfg)
    assert_consistent(run_dir)
    # warm cache, different configurations (the reproduction, shorter): two run directories
    procs = [cli(*base, "--duration", "1", "--quiet"),
             cli(*base, "--duration", "0.5", "--quiet", "--set", "reference.amplitude=0.2")]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    a = assert_consistent(paths.run_dir(tmp_path, "two_joint", "linn", 0,
                                        config.resolve("two_joint", "linn", {**SMALL, "episode.duration": 1.0})))
    b = assert_consistent(paths.run_dir(tmp_path, "two_joint", "linn", 0, config.resolve(
        "two_joint", "linn", {**SMALL, "episode.duration": 0.5, "reference.amplitude": 0.2})))
    assert a["config_hash"] != b["config_hash"] and a["config"]["reference"]["amplitude"] == [0.1, 0.1]
    # warm cache, the same configuration at once: both finish, one complete run remains, no temporaries
    procs = [cli(*base, "--duration", "0.5", "--quiet") for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    assert_consistent(run_dir)
    leftovers = [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    assert leftovers == []
