"""Offline training: lstsq and Adam, seeded determinism, early stopping, the results/models cache."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from linn_bench.core.errors import UsageError
from linn_bench.models import analytic
from linn_bench.models.linn import build
from linn_bench.training import train as training
from linn_bench.training.adam import Adam
from tasks import closed_form

SMALL_MLP = {"variant": "mlp", "features": "eq21", "hidden": [16, 16]}
FAST_ADAM = {"solver": "adam", "epochs": 15, "lr": 1e-2, "batch_size": 128, "patience": 5}


def test_lstsq_fit_recovers_eq20_through_fit() -> None:
    data = analytic.random_dataset("two_joint", 1000, seed=0)
    model = build("two_joint", 2, {"variant": "linear", "features": "augmented"})
    info = training.fit(model, data, {"solver": "lstsq"}, seed=0, progress=False)
    assert info["solver"] == "lstsq" and info["train_loss"] < 1e-16 and info["n_train"] == 800
    test = data.part("test")
    with torch.no_grad():
        G = model.components(torch.as_tensor(test.q), torch.as_tensor(test.qd)).G.numpy()
    np.testing.assert_allclose(G, closed_form.two_joint_G(test.q), rtol=1e-6, atol=1e-6)


def test_lstsq_refuses_nonlinear_model() -> None:
    data = analytic.random_dataset("two_joint", 50, seed=0)
    with pytest.raises(UsageError, match="linear in its weights"):
        training.fit(build("two_joint", 2, SMALL_MLP), data, {"solver": "lstsq"}, seed=0, progress=False)


def test_adam_reduces_loss_and_reports_timing() -> None:
    data = analytic.random_dataset("two_joint", 600, seed=1)
    model = build("two_joint", 2, {"variant": "linear", "features": "augmented"})
    t = {k: torch.as_tensor(getattr(data.part("train"), k)) for k in ("q", "qd", "qdd", "tau")}
    torch.manual_seed(0)
    start = float(model.training_loss(t["q"], t["qd"], t["qdd"], t["tau"]).detach())
    info = training.fit(model, data, {**FAST_ADAM, "epochs": 60, "patience": 60, "lr": 0.05}, seed=0, progress=False)
    assert info["train_loss"] < 0.2 * start
    assert info["n_val"] == 48 and info["epochs"] >= 1 and info["train_s"] > 0 and info["seconds_per_epoch"] > 0
    assert 0 < info["train_cpu_s"] <= 1.5 * info["train_s"] + 0.05  # one thread: CPU time is at most about the wall time


def test_same_seed_same_weights() -> None:
    data = analytic.random_dataset("two_joint", 300, seed=2)
    states = []
    for seed in (7, 7, 8):
        model = build("two_joint", 2, SMALL_MLP)
        training.fit(model, data, FAST_ADAM, seed=seed, progress=False)
        states.append(model.state_dict())
    for key in states[0]:
        assert torch.equal(states[0][key], states[1][key])
    assert any(not torch.equal(states[0][k], states[2][k]) for k in states[0])


def test_early_stopping() -> None:
    data = analytic.random_dataset("two_joint", 300, seed=3)
    model = build("two_joint", 2, SMALL_MLP)
    info = training.fit(model, data, {**FAST_ADAM, "epochs": 500, "lr": 0.5, "patience": 2}, seed=0, progress=False)
    assert info["stopped_early"] and info["epochs"] < 500


@pytest.mark.parametrize("cfg,match", [({"solver": "sgd"}, "solver"), ({"epochs": 0}, "epochs"),
                                       ({"val_fraction": 1.5}, "val_fraction"), ({"learning_rate": 1}, "learning_rate")])
def test_bad_train_config(cfg: dict, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        training.resolve_train_config(cfg)


def test_train_and_save_caches(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Writes results/models/<task>/<method>/<hash>/seed<k>/, reuses it for the same config, adds an entry otherwise."""
    calls = []

    def fake_get_dataset(task, data_config, seed, results_dir, progress=True):
        calls.append(seed)
        return analytic.random_dataset(task, 200, seed=seed)

    from linn_bench.training import train as train_mod

    monkeypatch.setattr(train_mod, "get_dataset", fake_get_dataset)
    config = {"model": {"variant": "linear", "features": "augmented"}, "train": {"solver": "lstsq"},
              "data": {"preset": "paper"}, "control": {"ignored": 1}}
    model, info = training.train_and_save("two_joint", "linn-aug", 3, config, tmp_path, progress=False)
    from linn_bench.core import paths

    folder = tmp_path / "models" / "two_joint" / "linn-aug" / paths.model_key(config) / "seed3"
    stored = json.loads((folder / "train.json").read_text())
    assert stored["config"] == {k: config[k] for k in ("model", "train", "data")}
    assert {"metrics", "timing"} <= set(stored) and stored["metrics"]["test_tau_mse"][0] < 1e-12
    assert (folder / "model.safetensors").is_file()
    again, info2 = training.load_trained("two_joint", "linn-aug", 3, config, tmp_path)
    assert info2 == stored and len(calls) == 1
    assert training.ensure_trained("two_joint", "linn-aug", 3, config, tmp_path, progress=False)[2] is True
    assert len(calls) == 1  # cached
    changed = {**config, "train": {"solver": "adam", "epochs": 2}}
    assert training.load_trained("two_joint", "linn-aug", 3, changed, tmp_path) is None
    assert training.ensure_trained("two_joint", "linn-aug", 3, changed, tmp_path, progress=False)[2] is False
    assert len(calls) == 2
    # one entry per configuration: switching back reuses the first, without training again
    assert training.ensure_trained("two_joint", "linn-aug", 3, config, tmp_path, progress=False)[2] is True
    assert len(calls) == 2 and (folder / "train.json").is_file()
    table = training.format_train_table(info)
    assert "test_tau_mse" in table and "joint 2" in table and "timing.train_s" in table


def test_linn_offline_reuses_linn(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from linn_bench.training import train as train_mod

    monkeypatch.setattr(train_mod, "get_dataset", lambda task, cfg, seed, rd, progress=True:
                        analytic.random_dataset(task, 100, seed=seed))
    config = {"model": {"variant": "linear", "features": "eq21"}, "train": {"solver": "lstsq"}, "data": {}}
    training.train_and_save("two_joint", "linn", 0, config, tmp_path, progress=False)
    assert training.load_trained("two_joint", "linn-offline", 0, config, tmp_path) is not None


def test_no_validation_trains_every_epoch_on_the_whole_training_part() -> None:
    data = analytic.random_dataset("two_joint", 300, seed=4)
    for off in ({"patience": 0}, {"val_fraction": 0.0}):
        model = build("two_joint", 2, SMALL_MLP)
        seen = []
        model.prepare = lambda train, seen=seen: seen.append(train.n_samples)
        info = training.fit(model, data, {**FAST_ADAM, "epochs": 6, "lr": 0.5, **off}, seed=0, progress=False)
        assert (info["epochs"], info["n_val"], info["best_val_loss"], info["stopped_early"]) == (6, 0, None, False)
        assert seen == [240]  # the hook saw the whole training part, once, before training


def test_adamw_decay_is_decoupled() -> None:
    """With weight decay, AdamW and Adam (L2 in the gradient) give different weights; without, the same."""
    data = analytic.random_dataset("two_joint", 200, seed=5)
    states = {}
    for opt, wd in (("adam", 0.0), ("adamw", 0.0), ("adam", 0.1), ("adamw", 0.1)):
        model = build("two_joint", 2, SMALL_MLP)
        training.fit(model, data, {**FAST_ADAM, "epochs": 3, "patience": 0, "optimizer": opt, "weight_decay": wd},
                     seed=0, progress=False)
        states[opt, wd] = model.state_dict()
    same = all(torch.allclose(states["adam", 0.0][k], states["adamw", 0.0][k]) for k in states["adam", 0.0])
    differ = any(not torch.allclose(states["adam", 0.1][k], states["adamw", 0.1][k]) for k in states["adam", 0.1])
    assert same and differ


def test_step_lr_schedule() -> None:
    factors = [training.lr_factor(e, 9, [1 / 3, 2 / 3], 0.1) for e in range(9)]
    np.testing.assert_allclose(factors, [1, 1, 1, 0.1, 0.1, 0.1, 0.01, 0.01, 0.01])
    assert training.lr_factor(5, 9, [], 0.1) == 1.0
    data = analytic.random_dataset("two_joint", 100, seed=6)
    model = build("two_joint", 2, SMALL_MLP)
    lrs = []
    real_step = Adam.step

    def step(self, *args, **kwargs):
        lrs.append(self.lr)
        return real_step(self, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Adam, "step", step)
        training.fit(model, data, {**FAST_ADAM, "epochs": 4, "patience": 0, "lr": 1.0, "batch_size": 80,
                                   "lr_milestones": [0.5], "lr_gamma": 0.5}, seed=0, progress=False)
    assert lrs == [1.0, 1.0, 0.5, 0.5]


@pytest.mark.parametrize("cfg,match", [({"optimizer": "sgd"}, "optimizer"), ({"patience": -1}, "patience"),
                                       ({"lr_milestones": [0.6, 0.3]}, "lr_milestones"),
                                       ({"lr_milestones": [1.5]}, "lr_milestones"), ({"lr_gamma": 0}, "lr_gamma"),
                                       ({"val_fraction": -0.1}, "val_fraction")])
def test_bad_optimizer_and_schedule_config(cfg: dict, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        training.resolve_train_config(cfg)


def test_early_stopping_keeps_the_best_validation_weights() -> None:
    """After stopping on patience the model holds the weights of its best validation epoch, not the last."""
    data = analytic.random_dataset("two_joint", 300, seed=3)
    model = build("two_joint", 2, SMALL_MLP)
    info = training.fit(model, data, {**FAST_ADAM, "epochs": 500, "lr": 0.5, "patience": 2}, seed=0, progress=False)
    assert info["stopped_early"]
    t = training._tensors(data.part("train"))
    n = t["q"].shape[0]
    n_fit = n - info["n_val"]
    val = float(training._loss(model, t, slice(n_fit, n)).detach())
    assert val == pytest.approx(info["best_val_loss"], rel=1e-12)


def test_a_non_finite_gradient_anywhere_skips_the_step() -> None:
    params = [torch.nn.Parameter(torch.ones(3)), torch.nn.Parameter(torch.ones(2, 2))]
    assert training._grads_finite(params)  # no gradients yet
    params[0].grad, params[1].grad = torch.zeros(3), torch.zeros(2, 2)
    assert training._grads_finite(params)
    for bad in (math.nan, math.inf, -math.inf):
        params[1].grad[1, 0] = bad
        assert not training._grads_finite(params)
    params[1].grad[1, 0] = 1e30
    assert training._grads_finite(params)
    wide = torch.nn.Parameter(torch.ones(4, dtype=torch.float64))
    wide.grad = torch.tensor([1.0, 1e200, -1e200, 0.0], dtype=torch.float64)  # finite; its L2 norm overflows
    assert training._grads_finite([wide])
    wide.grad[3] = math.nan
    assert not training._grads_finite([wide])


def _reference_fit_adam(model, data, cfg: dict, seed: int) -> None:
    """The Adam loop as first written: a gather of every batch's rows, an element-wise test of all
    gradients concatenated, a deep copy of the best weights."""
    import copy

    training._reset_parameters(model, seed)
    model.prepare(data.part("train"))
    t = training._tensors(data.part("train"))
    n = t["q"].shape[0]
    n_val = max(1, int(round(cfg["val_fraction"] * n)))
    n_fit = n - n_val
    fit_data = {k: v[:n_fit] for k, v in t.items()}
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(model.parameters(), lr=cfg["lr"], fused=cfg["fused"] or None)
    params = [p for p in model.parameters() if p.requires_grad]
    best, best_state, since = math.inf, copy.deepcopy(model.state_dict()), 0
    for epoch in range(cfg["epochs"]):
        for group in opt.param_groups:
            group["lr"] = cfg["lr"] * training.lr_factor(epoch, cfg["epochs"], cfg["lr_milestones"], 0.1)
        model.train()
        order = torch.randperm(n_fit, generator=gen)
        for start in range(0, n_fit, cfg["batch_size"]):
            rows = order[start:start + cfg["batch_size"]]
            opt.zero_grad(set_to_none=True)
            loss = training._loss(model, fit_data, rows)
            if not torch.isfinite(loss):
                continue
            loss.backward()
            if not bool(torch.isfinite(torch.cat([p.grad.reshape(-1) for p in params if p.grad is not None])).all()):
                continue
            opt.step()
        model.eval()
        val = float(training._loss(model, t, slice(n_fit, n)).detach())
        if val < best:
            best, best_state, since = val, copy.deepcopy(model.state_dict()), 0
        else:
            since += 1
        if since >= cfg["patience"]:
            break
    model.load_state_dict(best_state)


@pytest.mark.parametrize("method,fused", [("linn-mlp", True), ("linn-convex", False), ("delan", False), ("lnn", True)])
def test_fit_gives_the_reference_loops_weights(method: str, fused: bool) -> None:
    """The trainer's batches (slices of a once-per-epoch shuffled copy) and its gradient test give
    bit for bit the weights of the plain loop (a gather per batch, an element-wise test)."""
    from linn_bench.methods.registry import get_method
    from tests.linn_variants import SMALL

    task = "three_joint"
    data = analytic.random_dataset(task, 700, seed=4, qd_range=1.0)
    config = {"features": "eq21", **SMALL} if method.startswith("linn") else {}
    cfg = {"solver": "adam", "epochs": 6, "lr": 3e-3, "lr_milestones": [0.5], "batch_size": 96, "patience": 3,
           "val_fraction": 0.15, "fused": fused}
    if method == "linn-mlp":
        config["variant"] = "mlp"
    elif method == "linn-convex":
        config["variant"] = "convex"
    models = [get_method(method).build_model(task, 3, config) for _ in range(2)]
    training.fit(models[0], data, cfg, seed=3, progress=False)
    _reference_fit_adam(models[1], data, training.resolve_train_config(cfg), seed=3)
    a, b = models[0].state_dict(), models[1].state_dict()
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
