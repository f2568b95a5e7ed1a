"""Run identity and cache keys: where runs and models go, and what their hashes depend on."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.training import train as training


def test_config_hash_is_ten_hex_digits_of_the_canonical_json():
    import hashlib

    cfg = config.resolve("two_joint", "pd")
    expected = hashlib.sha256(paths.canonical_json(paths.identity(cfg)).encode()).hexdigest()[:10]
    assert paths.config_hash(cfg) == expected and len(expected) == 10
    # key order does not matter, any value does
    reordered = json.loads(json.dumps(cfg, sort_keys=True))
    assert paths.config_hash(dict(reversed(list(reordered.items())))) == expected
    changed = config.resolve("two_joint", "pd", {"reference.amplitude": 0.2})
    assert paths.config_hash(changed) != expected
    assert paths.config_hash(config.resolve("two_joint", "pd", {"episode.duration": 2.0})) != expected


def test_cosmetic_keys_do_not_change_the_hash():
    cfg = config.resolve("two_joint", "pd")
    quiet = config.resolve("two_joint", "pd", {"episode.record": False})
    assert paths.config_hash(cfg) == paths.config_hash(quiet)


def test_run_dir_layout_and_names(tmp_path: Path):
    cfg = config.resolve("two_joint", "linn")
    h = paths.config_hash(cfg)
    assert paths.run_dir(tmp_path, "two_joint", "linn", 3, cfg) == tmp_path / "runs" / "two_joint" / "linn" / h / "seed3"
    assert paths.run_dir(tmp_path, "two_joint", "linn", 0, cfg, name="probe-1") == (
        tmp_path / "runs" / "two_joint" / "linn" / "probe-1" / "seed0")
    assert paths.partial_dir(tmp_path / "seed0") == tmp_path / "seed0.partial"
    for bad in ("../x", "a/b", "", ".hidden", "seed0", "0123456789", "x" * 65):
        with pytest.raises(UsageError, match="--name takes"):
            paths.run_dir(tmp_path, "two_joint", "linn", 0, cfg, name=bad)
    for seed in (-1, 2 ** 32, True, 1.5):
        with pytest.raises(UsageError, match=r"\[0, 2\^32\)"):
            paths.run_dir(tmp_path, "two_joint", "linn", seed, cfg)


def test_model_dir_depends_on_data_model_train_only(tmp_path: Path):
    cfg = config.resolve("two_joint", "linn")
    other_control = config.resolve("two_joint", "linn", {"control.Kv": 5.0, "episode.duration": 3.0})
    other_train = config.resolve("two_joint", "linn", {"data.n_samples": 600, "data.n_train": 500})
    a = paths.model_dir(tmp_path, "two_joint", "linn", 0, cfg)
    assert a.parent.parent == tmp_path / "models" / "two_joint" / "linn" and a.name == "seed0"
    assert paths.model_dir(tmp_path, "two_joint", "linn", 0, other_control) == a
    assert paths.model_dir(tmp_path, "two_joint", "linn", 0, other_train) != a
    # linn-offline uses linn's model and resolves the same sections
    offline = config.resolve("two_joint", "linn-offline")
    assert paths.model_key(offline) == paths.model_key(cfg)


def test_run_returns_its_identity_and_ensure_trained_reports_reuse(tmp_path: Path):
    small = {"data.n_samples": 300, "data.n_train": 250}
    result = experiment.run("two_joint", "linn", 0, {**small, "episode.duration": 0.2}, results_dir=tmp_path,
                            progress=False)
    cfg = config.resolve("two_joint", "linn", {**small, "episode.duration": 0.2})
    h = paths.config_hash(cfg)
    assert result["config_hash"] == h and result["run_dir"] == f"runs/two_joint/linn/{h}/seed0"
    assert result["model_cache"]["reused"] is False
    on_disk = json.loads((tmp_path / result["run_dir"] / "result.json").read_text())
    assert on_disk["config_hash"] == h and on_disk["run_dir"] == result["run_dir"]
    model, train_json, reused = training.ensure_trained("two_joint", "linn-offline", 0, cfg, tmp_path, progress=False)
    assert reused is True and train_json["config"]["data"]["n_samples"] == 300
    named = experiment.run("two_joint", "linn", 0, {**small, "episode.duration": 0.2}, results_dir=tmp_path,
                           progress=False, name="mine")
    assert named["run_dir"] == "runs/two_joint/linn/mine/seed0" and named["config_hash"] == h
    assert named["model_cache"]["reused"] is True
    # an adaptive run also keeps its final weights (issue 9)
    assert sorted(p.name for p in (tmp_path / result["run_dir"]).iterdir()) == ["episode.mcap", "final_model",
                                                                                 "result.json"]
