"""identify: config resolution, a short real run writing result.json, and errors."""

from __future__ import annotations

import json

import pytest

from linn_bench.core.errors import UsageError
from linn_bench.experiment import identify


def test_unknown_dataset_lists_the_valid_ones(tmp_path):
    with pytest.raises(UsageError, match="delan_character"):
        identify.identify("mnist", "delan", 0, tmp_path)


def test_method_without_model_and_bad_override_are_usage_errors(tmp_path):
    with pytest.raises(UsageError):
        identify.identify("delan_character", "pd", 0, tmp_path)
    with pytest.raises(UsageError):
        identify.resolve_identify_config("delan_character", "delan", {"control.Kv": 1})


def test_config_uses_the_delan_character_tables_with_overrides():
    cfg = identify.resolve_identify_config("delan_character", "delan", {"train.epochs": 7})
    assert cfg["train"]["epochs"] == 7
    assert (cfg["train"]["lr"], cfg["train"]["batch_size"], cfg["train"]["weight_decay"]) == (1e-4, 512, 1e-5)
    assert (cfg["train"]["optimizer"], cfg["train"]["patience"], cfg["train"]["val_fraction"]) == ("adamw", 0, 0.0)
    assert cfg["model"]["friction"] is False and cfg["model"]["input_transform"] == "cos_sin"
    assert cfg["model"]["normalise_loss"] is True
    lnn = identify.resolve_identify_config("delan_character", "lnn")
    assert (lnn["model"]["config"], lnn["model"]["input"], lnn["model"]["loss"]) == ("fair", "cos_sin", "torque")
    assert (lnn["train"]["epochs"], lnn["train"]["batch_size"], lnn["train"]["lr_milestones"]) == (400, 128, [0.5, 0.8])
    ref = identify.resolve_identify_config("delan_character", "lnn", {"model.config": "reference"})
    assert ref["model"]["solver"] == "pinv" and ref["model"]["input"] == "wrap"
    assert (ref["train"]["batch_size"], ref["train"]["lr_milestones"]) == (100, [1 / 3, 2 / 3])


def test_short_run_writes_the_result(tmp_path):
    result = identify.identify("delan_character", "delan", 0, tmp_path, {"train.epochs": 2}, progress=False)
    path = tmp_path / "identify" / "delan_character" / "delan" / "seed0" / "result.json"
    stored = json.loads(path.read_text())
    assert stored["metrics"]["tau_sq_err_mean"] == pytest.approx(result["metrics"]["tau_sq_err_mean"])
    assert stored["n_train"] == 2459 and stored["n_test"] == 454
    # the reference protocol: no validation split, every epoch on all 2,459 training samples
    assert (stored["training"]["n_val"], stored["training"]["epochs"], stored["training"]["stopped_early"]) == (0, 2, False)
    assert len(stored["metrics"]["test_tau_mse"]) == 2
    # the authors' metric sums over joints: it is n times the per-joint mean
    assert stored["metrics"]["tau_sq_err_mean"] == pytest.approx(sum(stored["metrics"]["test_tau_mse"]))
    for key in ("train_s", "seconds_per_epoch", "us_per_inference_sample", "us_per_control_step"):
        assert stored["timing"][key] > 0
    assert "delan_character" in identify.format_identify_table(stored)
