"""Checkpoints: round trip, and a clear UsageError for corrupted, truncated or mismatched files."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from linn_bench.core.errors import UsageError
from linn_bench.models.linn import build
from linn_bench.training import checkpoint

SMALL = {"base_hidden": [8, 8, 8], "cg_hidden": [8, 8], "hidden": [8, 8]}


@pytest.mark.parametrize("method,cfg", [("linn", {"variant": "linear"}), ("linn-mlp", {"variant": "mlp", **SMALL}),
                                        ("linn-convex", {"variant": "convex", **SMALL})])
def test_round_trip(tmp_path: Path, method: str, cfg: dict) -> None:
    torch.manual_seed(5)
    model = build("two_joint", 2, cfg)
    checkpoint.save(model, tmp_path, method=method, task="two_joint")
    loaded = checkpoint.load(tmp_path, method=method, task="two_joint", n_joints=2)
    assert loaded.config() == model.config()
    q = torch.tensor([[0.3, -0.2], [1.0, 2.0]], dtype=torch.float64)
    with torch.no_grad():
        np.testing.assert_array_equal(loaded.inverse_dynamics(q, q, q).numpy(), model.inverse_dynamics(q, q, q).numpy())
    meta = json.loads((tmp_path / "model.json").read_text())
    assert meta["method"] == method and meta["task"] == "two_joint" and "torch" in meta["versions"]
    assert meta["n_joints"] == 2 and len(meta["tensors_sha256"]) == 64


@pytest.fixture
def saved(tmp_path: Path) -> Path:
    checkpoint.save(build("two_joint", 2, {"variant": "linear"}), tmp_path, method="linn", task="two_joint")
    return tmp_path


def test_mismatched_method_and_task(saved: Path) -> None:
    with pytest.raises(UsageError, match="method 'linn'.*not 'linn-mlp'"):
        checkpoint.load(saved, method="linn-mlp")
    with pytest.raises(UsageError, match="task"):
        checkpoint.load(saved, task="three_joint")


def test_corrupted_tensor_file(saved: Path) -> None:
    path = saved / checkpoint.TENSOR_FILE
    data = bytearray(path.read_bytes())
    data[-3] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(UsageError, match="corrupted"):
        checkpoint.load(saved)


def test_truncated_tensor_file(saved: Path) -> None:
    path = saved / checkpoint.TENSOR_FILE
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(UsageError, match="corrupted or truncated"):
        checkpoint.load(saved)


def test_unreadable_tensors_with_matching_hash(saved: Path) -> None:
    """A garbage file whose hash was (maliciously or by accident) recorded still fails cleanly."""
    path = saved / checkpoint.TENSOR_FILE
    path.write_bytes(b"not a safetensors file")
    meta = json.loads((saved / checkpoint.CONFIG_FILE).read_text())
    meta["tensors_sha256"] = checkpoint.file_sha256(path)
    (saved / checkpoint.CONFIG_FILE).write_text(json.dumps(meta))
    with pytest.raises(UsageError, match="cannot read"):
        checkpoint.load(saved)


def test_shape_mismatch(saved: Path) -> None:
    """A config that builds a different architecture than the stored tensors."""
    meta = json.loads((saved / checkpoint.CONFIG_FILE).read_text())
    meta["model_config"]["features"] = "augmented"
    (saved / checkpoint.CONFIG_FILE).write_text(json.dumps(meta))
    with pytest.raises(UsageError, match="tensor nets"):
        checkpoint.load(saved)


def test_missing_and_broken_config(tmp_path: Path, saved: Path) -> None:
    with pytest.raises(UsageError, match="no checkpoint"):
        checkpoint.load(tmp_path / "nowhere")
    (saved / checkpoint.CONFIG_FILE).write_text("{ not json")
    with pytest.raises(UsageError, match="unreadable"):
        checkpoint.load(saved)


def test_no_pickle_in_tensor_file(saved: Path) -> None:
    from safetensors.torch import load_file

    assert set(load_file(str(saved / checkpoint.TENSOR_FILE))) == set(build("two_joint", 2, {}).state_dict())
