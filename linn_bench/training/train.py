"""Offline training of a dynamics model (eq. (9) by default), its cache under results/models, and a
summary table.

Solvers (``train.solver``):

* ``"lstsq"`` — the exact minimiser of eq. (9) over the whole training part, for models linear in their
  weights (``model.linear_in_weights`` and ``model.fit_least_squares``: the LINN linear variant, i.e.
  methods ``linn`` and ``linn-aug``). It is their default because eq. (9) is then a convex quadratic
  with a closed-form minimum: Adam could only approach it, more slowly and depending on lr and epochs.
* ``"adam"`` — mini-batch gradient descent on ``model.training_loss`` (eq. (9) for LINN; baselines
  may override the loss, e.g. LNN's loss on qdd), with early stopping on a validation set. The
  validation set is the **contiguous tail** (``val_fraction``) of the training part: the samples form
  a time series, and a random split would put near-duplicates of validation samples (their
  neighbours 0.01 s away) in the training set. The best-validation weights are kept.

  ``optimizer``: ``"adam"`` (``weight_decay`` is L2 in the gradient, torch's ``Adam``) or ``"adamw"``
  (decoupled weight decay, torch's ``AdamW``, as optax's ``adamw``). ``lr_milestones``: fractions of
  ``epochs`` after which the learning rate is multiplied by ``lr_gamma`` (a step schedule; empty = a
  constant rate). ``fused = true``: torch's fused Adam/AdamW step (one kernel over all parameters
  instead of a few small ops per tensor; the same update up to round-off). The updates are
  ``torch.optim``'s bit for bit, done by :mod:`linn_bench.training.adam` (which spares the
  ``torch._dynamo`` import ``torch.optim`` makes on first use). ``patience = 0`` or
  ``val_fraction = 0`` turns validation off: no split, no early stopping, every epoch trains on the
  whole training part and the final weights are kept.
  A step whose loss or gradient is not finite is skipped (counted in ``skipped_steps``).

Before the first epoch (either solver) the trainer calls ``model.prepare(train_part)``, the hook for
statistics a model takes from its training data (e.g. DeLaN's torque variances); the default does nothing.

Every random draw comes from ``seed``: parameters are re-initialised under ``torch.manual_seed(seed)``
inside ``torch.random.fork_rng`` (the global RNG is left untouched) and batches are shuffled by a
``torch.Generator`` seeded with it, so the same seed gives identical weights.

Cache: :func:`ensure_trained` keeps one entry per data + model + train configuration and seed,
``<results>/models/<task>/<method>/<hash>/seed<k>/`` (checkpoint plus ``train.json``;
:func:`linn_bench.core.paths.model_dir`), trains under a file lock, writes a new entry into a temporary
folder that is swapped in whole, and rebuilds an entry that is damaged.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from linn_bench.core import paths
from linn_bench.core.dataset import Dataset
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import file_lock, jsonable, lock_path, remove_stale_temps, replace_dir, temp_path
from linn_bench.core.text import warn
from linn_bench.data import get_dataset
from linn_bench.methods.registry import get_method
from linn_bench.metrics import identification as metrics
from linn_bench.models.base import DynamicsModel
from linn_bench.training import checkpoint
from linn_bench.training.adam import Adam

SOLVERS = ("lstsq", "adam")
OPTIMIZERS = ("adam", "adamw")
TRAIN_DEFAULTS: dict[str, Any] = {
    "solver": "adam",
    "optimizer": "adam",
    "epochs": 300,
    "lr": 3e-3,
    "lr_milestones": [],
    "lr_gamma": 0.1,
    "batch_size": 256,
    "weight_decay": 0.0,
    "patience": 40,
    "val_fraction": 0.1,
    "threads": 1,
    "fused": False,
}


def resolve_train_config(train_config: dict | None) -> dict[str, Any]:
    """Train config with defaults filled in, validated.

    Raises:
        UsageError: on an unknown key or a bad value.
    """
    train_config = dict(train_config or {})
    unknown = sorted(set(train_config) - set(TRAIN_DEFAULTS))
    if unknown:
        raise UsageError(f"unknown train option(s) {', '.join(unknown)}; allowed: {', '.join(TRAIN_DEFAULTS)}")
    cfg = {**TRAIN_DEFAULTS, **train_config}
    if cfg["solver"] not in SOLVERS:
        raise UsageError(f"unknown train.solver {cfg['solver']!r}; choose from: {', '.join(SOLVERS)}")
    if cfg["optimizer"] not in OPTIMIZERS:
        raise UsageError(f"unknown train.optimizer {cfg['optimizer']!r}; choose from: {', '.join(OPTIMIZERS)}")
    for key in ("epochs", "batch_size", "threads"):
        if not _is_int(cfg[key]) or cfg[key] < 1:
            raise UsageError(f"train.{key} must be a positive integer, got {cfg[key]!r}")
    if not _is_int(cfg["patience"]) or cfg["patience"] < 0:
        raise UsageError(f"train.patience must be an integer >= 0 (0: no early stopping), got {cfg['patience']!r}")
    if not (_is_number(cfg["lr"]) and cfg["lr"] > 0):
        raise UsageError(f"train.lr must be a number > 0, got {cfg['lr']!r}")
    if not (_is_number(cfg["lr_gamma"]) and cfg["lr_gamma"] > 0):
        raise UsageError(f"train.lr_gamma must be a number > 0, got {cfg['lr_gamma']!r}")
    milestones = cfg["lr_milestones"]
    if not (isinstance(milestones, (list, tuple)) and all(_is_number(m) and 0 < m < 1 for m in milestones)
            and list(milestones) == sorted(milestones)):
        raise UsageError(f"train.lr_milestones must be an increasing list of fractions in (0, 1), got {milestones!r}")
    cfg["lr_milestones"] = list(milestones)
    if not (_is_number(cfg["weight_decay"]) and cfg["weight_decay"] >= 0):
        raise UsageError(f"train.weight_decay must be a number >= 0, got {cfg['weight_decay']!r}")
    if not isinstance(cfg["fused"], bool):
        raise UsageError(f"train.fused must be true or false, got {cfg['fused']!r}")
    if not (_is_number(cfg["val_fraction"]) and 0 <= cfg["val_fraction"] < 1):
        raise UsageError(f"train.val_fraction must be in [0, 1) (0: no validation), got {cfg['val_fraction']!r}")
    return cfg


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def lr_factor(epoch: int, epochs: int, milestones: list[float], gamma: float) -> float:
    """The step schedule's learning-rate multiplier in epoch ``epoch`` (0-based) of ``epochs``.

    Milestone ``m`` takes effect from epoch ``round(m * epochs)`` on.
    """
    return gamma ** sum(epoch >= round(m * epochs) for m in milestones)


def _tensors(data: Dataset) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(np.asarray(getattr(data, k)), dtype=torch.float64) for k in ("q", "qd", "qdd", "tau")}


def _training_part(dataset: Dataset) -> Dataset:
    return dataset.part("train") if "train" in dataset.split else dataset


def _reset_parameters(model: DynamicsModel, seed: int) -> None:
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for module in model.modules():
            if module is not model and hasattr(module, "reset_parameters"):
                module.reset_parameters()


def _loss(model: DynamicsModel, t: dict[str, torch.Tensor], rows: slice | torch.Tensor | None = None) -> torch.Tensor:
    if rows is None:
        return model.training_loss(t["q"], t["qd"], t["qdd"], t["tau"])
    return model.training_loss(t["q"][rows], t["qd"][rows], t["qdd"][rows], t["tau"][rows])


def fit(model: DynamicsModel, dataset: Dataset, train_config: dict | None, seed: int,
        progress: bool = True) -> dict[str, Any]:
    """Train ``model`` in place on the training part of ``dataset`` (or all of it when it has no split).

    Args:
        model: any :class:`DynamicsModel`; ``solver = "lstsq"`` needs ``fit_least_squares``.
        dataset: the data; its ``"train"`` part is used.
        train_config: see :data:`TRAIN_DEFAULTS` and the module docstring.
        seed: seed of every random draw.
        progress: show a tqdm bar on stderr.

    Returns:
        ``solver``, ``epochs``, ``train_loss`` (eq. (9) / the model's loss on the whole training part,
        final weights), ``best_val_loss`` (None for lstsq), ``train_s``, ``train_cpu_s`` (this
        process's CPU time, which a loaded machine does not inflate), ``seconds_per_epoch``,
        ``n_train``, ``n_val``, ``stopped_early``.
    """
    cfg = resolve_train_config(train_config)
    train = _training_part(dataset)
    if train.n_samples < 2:
        raise UsageError(f"training needs at least 2 samples, the training part has {train.n_samples}")
    threads = torch.get_num_threads()
    torch.set_num_threads(cfg["threads"])
    try:
        t0, c0 = time.perf_counter(), time.process_time()
        _reset_parameters(model, seed)
        model.prepare(train)
        data = _tensors(train)
        if cfg["solver"] == "lstsq":
            if not getattr(model, "linear_in_weights", False) or not hasattr(model, "fit_least_squares"):
                raise UsageError(f"train.solver 'lstsq' needs a model linear in its weights; "
                                 f"{type(model).__name__} {getattr(model, 'method', '')!r} is not (use 'adam')")
            model.fit_least_squares(data["q"], data["qd"], data["qdd"], data["tau"])
            out = {"epochs": 0, "best_val_loss": None, "n_val": 0, "stopped_early": False, "seconds_per_epoch": None,
                   "skipped_steps": 0}
        else:
            out = _fit_adam(model, data, cfg, seed, progress)
        model.eval()
        out["train_loss"] = float(_loss(model, data).detach())
        out["train_s"] = time.perf_counter() - t0
        out["train_cpu_s"] = time.process_time() - c0  # CPU time: comparable across machine loads
    finally:
        torch.set_num_threads(threads)
    return {"solver": cfg["solver"], "n_train": train.n_samples, **out}


def _fit_adam(model: DynamicsModel, data: dict[str, torch.Tensor], cfg: dict, seed: int,
              progress: bool) -> dict[str, Any]:
    from tqdm import tqdm

    n = data["q"].shape[0]
    validate = cfg["patience"] > 0 and cfg["val_fraction"] > 0
    n_val = max(1, int(round(cfg["val_fraction"] * n))) if validate else 0
    n_fit = n - n_val
    fit_data = {k: v[:n_fit] for k, v in data.items()}
    gen = torch.Generator().manual_seed(seed)
    # torch.optim's Adam / AdamW update bit for bit, without its torch._dynamo import (training/adam.py);
    # fused: torch's one-kernel step over every parameter (same update, far fewer small ops).
    opt = Adam(list(model.parameters()), lr=cfg["lr"], weight_decay=cfg["weight_decay"],
               decoupled=cfg["optimizer"] == "adamw", fused=cfg["fused"])
    best, best_state, since_best, epoch = math.inf, copy.deepcopy(model.state_dict()), 0, 0
    params, skipped = [p for p in model.parameters() if p.requires_grad], 0
    t0 = time.perf_counter()
    bar = tqdm(range(cfg["epochs"]), desc=f"train {getattr(model, 'method', '')}", file=sys.stderr,
               disable=not progress, leave=False)
    for epoch in bar:
        lr = opt.lr = cfg["lr"] * lr_factor(epoch, cfg["epochs"], cfg["lr_milestones"], cfg["lr_gamma"])
        model.train()
        order = torch.randperm(n_fit, generator=gen)
        shuffled = {k: v[order] for k, v in fit_data.items()}  # once per epoch; each batch is then a slice
        losses = []
        for start in range(0, n_fit, cfg["batch_size"]):
            rows = slice(start, start + cfg["batch_size"])
            opt.zero_grad()
            loss = _loss(model, shuffled, rows)
            if not torch.isfinite(loss):  # a non-finite step is skipped, not taken (nor the epoch ended)
                skipped += 1
                continue
            loss.backward()
            if not _grads_finite(params):
                skipped += 1
                continue
            opt.step()
            losses.append(float(loss.detach()))
        model.eval()
        if not validate:
            bar.set_postfix(loss=f"{np.mean(losses) if losses else math.nan:.4g}", lr=f"{lr:.2g}")
            continue
        val = float(_loss(model, data, slice(n_fit, n)).detach())
        if math.isfinite(val) and val < best:
            best, best_state, since_best = val, copy.deepcopy(model.state_dict()), 0
        else:
            since_best += 1
        bar.set_postfix(val=f"{val:.4g}", best=f"{best:.4g}", lr=f"{lr:.2g}")
        if since_best >= cfg["patience"]:
            break
    bar.close()
    if validate:
        model.load_state_dict(best_state)
    epochs = epoch + 1
    elapsed = time.perf_counter() - t0
    return {"epochs": epochs, "best_val_loss": best if math.isfinite(best) else None, "n_val": n_val,
            "stopped_early": epochs < cfg["epochs"], "seconds_per_epoch": elapsed / epochs,
            "skipped_steps": skipped}


def _grads_finite(params: list[torch.Tensor]) -> bool:
    """Whether every gradient element is finite.

    One fused pass first: the L2 norm of every gradient (``torch._foreach_norm``), finite when all its
    elements are (a NaN or an infinity makes it non-finite). Only when some norm is not finite, which
    an overflow of the squares of finite elements beyond 1e154 could also cause, are the elements
    themselves tested, so the answer is always the element-wise one.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return True
    if bool(torch.isfinite(torch.stack(torch._foreach_norm(grads))).all()):
        return True
    return all(bool(torch.isfinite(g).all()) for g in grads)


# ---------------------------------------------------------------------------------------------
# The cache under results/models


def model_dir(task: str, method: str, seed: int, results_dir: str | Path, config: dict) -> Path:
    """``<results_dir>/models/<task>/<method>/<hash of data+model+train>/seed<k>`` (:func:`paths.model_dir`)."""
    return paths.model_dir(Path(results_dir), task, method, seed, config)


def _sections(config: dict) -> dict[str, Any]:
    """The config sections a trained model depends on, normalised through JSON."""
    missing = [k for k in ("model", "train", "data") if k not in config]
    if missing:
        raise UsageError(f"run config lacks section(s) {', '.join(missing)} needed for training")
    return json.loads(json.dumps({k: config[k] for k in ("model", "train", "data")}, sort_keys=True))


def _load_entry(folder: Path, task: str, model_method: str, sections: dict,
                report: bool) -> tuple[DynamicsModel, dict] | None:
    """The model cached in ``folder``, or None when there is none or it is damaged (reported when ``report``)."""
    if not folder.exists():
        return None
    try:
        try:
            train_json = json.loads((folder / "train.json").read_text())
        except FileNotFoundError:
            raise UsageError(f"model cache {folder} is incomplete (no train.json)") from None
        except (OSError, ValueError) as err:
            raise UsageError(f"model cache {folder}/train.json is unreadable ({type(err).__name__})") from None
        if not isinstance(train_json, dict) or train_json.get("config") != sections:
            raise UsageError(f"model cache {folder}/train.json does not match its configuration")
        model = checkpoint.load(folder, method=model_method, task=task)
    except UsageError as err:
        if report:
            warn(f"damaged model cache: {err}; training again")
        return None
    return model, train_json


def load_trained(task: str, method: str, seed: int, config: dict,
                 results_dir: str | Path) -> tuple[DynamicsModel, dict] | None:
    """The cached model of ``method`` for this configuration, or None when there is none (or it is damaged).

    ``method`` may be one that reuses another's model (``linn-offline`` -> ``linn``).
    """
    model_method = get_method(method).model_method
    folder = model_dir(task, model_method, seed, results_dir, config)
    return _load_entry(folder, task, model_method, _sections(config), report=False)


def offline_identification(train_json: dict | None) -> dict[str, Any] | None:
    """``test_tau_mse`` and ``test_tau_nmse`` (per joint) from a model's train.json, for the run's
    result.json; None without one."""
    if not train_json:
        return None
    met = train_json.get("metrics", {})
    return {k: met.get(k) for k in ("test_tau_mse", "test_tau_nmse")}


def ensure_trained(task: str, method: str, seed: int, cfg: dict, results_dir: str | Path,
                   progress: bool = True) -> tuple[DynamicsModel, dict, bool]:
    """The trained model of ``method`` for this configuration: reused from the cache, or trained now.

    The cache holds one entry per data + model + train configuration and seed
    (:func:`linn_bench.core.paths.model_dir`). Training happens under a file lock beside the entry, and the
    cache is looked at again once the lock is held, so two processes never train the same model at
    once and the second reuses the first's. A damaged entry (checkpoint truncated or corrupted,
    ``train.json`` missing, unreadable or not matching) is reported in one line on stderr and rebuilt.
    A new entry is written into a temporary folder and swapped in whole.

    Args:
        task: the arm.
        method: a learned method (``linn-offline`` trains / reuses ``linn``).
        seed: run seed (dataset and training).
        cfg: the run's resolved config; ``cfg["model"]``, ``["train"]`` and ``["data"]`` are used.
        results_dir: root of the results tree.
        progress: progress output on stderr.

    Returns:
        ``(model, train_json, reused)``: the model (eval mode), the train.json dict (``task``,
        ``method``, ``seed``, ``config`` (model / train / data), ``timing``, ``training``, ``metrics``)
        and whether it came from the cache.
    """
    m = get_method(method)
    if not m.learned:
        raise UsageError(f"method {method!r} has no learned model to train")
    sections = _sections(cfg)
    folder = model_dir(task, m.model_method, seed, results_dir, cfg)
    found = _load_entry(folder, task, m.model_method, sections, report=False)
    if found is not None:
        return (*found, True)
    folder.parent.mkdir(parents=True, exist_ok=True)
    with file_lock(lock_path(folder)):
        found = _load_entry(folder, task, m.model_method, sections, report=True)
        if found is not None:
            return (*found, True)
        remove_stale_temps(folder.parent)
        if progress:
            print(f"training {m.model_method} on {task} (seed {seed}) ...", file=sys.stderr, flush=True)
        model, train_json = _train(task, m, seed, cfg, sections, Path(results_dir), progress)
        tmp = temp_path(folder)
        try:
            checkpoint.save(model, tmp, method=m.model_method, task=task, extra={"seed": int(seed)})
            checkpoint.write_json(tmp / "train.json", jsonable(train_json))
            replace_dir(tmp, folder)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return model, train_json, False


def train_and_save(task: str, method: str, seed: int, config: dict, results_dir: str | Path,
                   progress: bool = True) -> tuple[DynamicsModel, dict]:
    """:func:`ensure_trained` without the ``reused`` flag."""
    model, train_json, _ = ensure_trained(task, method, seed, config, results_dir, progress)
    return model, train_json


def _train(task: str, m, seed: int, config: dict, sections: dict, results_dir: Path,
           progress: bool) -> tuple[DynamicsModel, dict]:
    """Collect (or reuse) the dataset, fit the model and score it; nothing is written but the dataset."""

    dataset = get_dataset(task, config["data"], seed, results_dir, progress=progress)
    model = m.build_model(task, dataset.n_joints, config["model"])
    fit_info = fit(model, dataset, config["train"], seed, progress=progress)
    t0 = time.perf_counter()
    test = dataset.part("test")
    id_metrics = metrics.identification_metrics(model, test, task)
    # The training loss is not the tau MSE for every model (LNN: qdd; DeLaN: variance-normalised).
    id_metrics["train_tau_mse"] = float(np.mean(metrics.tau_metrics(model, dataset.part("train"))["test_tau_mse"]))
    metrics_s = time.perf_counter() - t0
    train_json = {
        "task": task, "method": m.model_method, "seed": int(seed), "config": sections,
        "config_hash": paths.model_key(config),
        "n_joints": dataset.n_joints, "n_test": test.n_samples,
        "training": {k: fit_info[k] for k in ("solver", "epochs", "n_train", "n_val", "train_loss",
                                              "best_val_loss", "stopped_early", "skipped_steps")},
        "timing": {"train_s": fit_info["train_s"], "train_cpu_s": fit_info["train_cpu_s"],
                   "seconds_per_epoch": fit_info["seconds_per_epoch"],
                   "metrics_s": metrics_s},
        "metrics": id_metrics,
        "versions": checkpoint.versions(),
    }
    return model, train_json


def format_train_table(train_json: dict) -> str:
    """A plain-text table of a train.json: identification metrics per joint, then training and timing."""
    met, n = train_json.get("metrics", {}), int(train_json.get("n_joints", 0))
    head = f"{train_json.get('method', '?')} on {train_json.get('task', '?')}, seed {train_json.get('seed', '?')}"
    rows: list[tuple[str, list[str]]] = []
    for key, value in met.items():
        if isinstance(value, list):
            n = max(n, len(value))
            rows.append((key, [_fmt(v) for v in value]))
    scalars = [(k, _fmt(v)) for k, v in met.items() if not isinstance(v, list)]
    scalars += [(f"training.{k}", _fmt(v)) for k, v in train_json.get("training", {}).items()]
    scalars += [(f"timing.{k}", _fmt(v)) for k, v in train_json.get("timing", {}).items()]
    width = max([len(k) for k, _ in rows + scalars] + [6])
    cols = [f"joint {j + 1}" for j in range(n)]
    lines = [head, f"{'metric':<{width}}  " + "  ".join(f"{c:>11}" for c in cols)]
    lines += [f"{k:<{width}}  " + "  ".join(f"{v:>11}" for v in vals) for k, vals in rows]
    lines += [f"{k:<{width}}  {v:>11}" for k, v in scalars]
    return "\n".join(lines)


def _fmt(v: Any) -> str:
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
