"""System identification on an external dataset: train a dynamics method, score it by the authors'
protocol, and store the result (``linn-bench identify delan_character --method M [--seed N]``).

The only dataset so far is the DeLaN authors' character arm (:func:`linn_bench.data.external.load_delan_character`):
train on the 17 training characters, test on ``e``, ``v``, ``q``, report ``tau_sq_err_mean``
(the mean over test samples of ``sum_j (tau_hat_j - tau_j)^2``) beside the authors' numbers.

Hyperparameters come from the method's TOML, table ``[delan_character.model]`` / ``[...train]``
where present, else ``[two_joint.*]`` (the arm has the two_joint structure, so LINN variants use
their two_joint features). ``overrides`` are dotted ``model.*`` / ``train.*`` keys, as ``--set`` gives.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch

import tasks
from linn_bench.core.dataset import Dataset
from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import jsonable
from linn_bench.data.external import load_delan_character, load_delan_character_truth
from linn_bench.experiment import config
from linn_bench.methods.registry import dynamics_methods, get_method
from linn_bench.metrics import identification as metrics
from linn_bench.metrics.identification import _inverse_no_grad
from linn_bench.training import checkpoint
from linn_bench.training import train as training

#: The authors' result files (10 seeds, 5,000 epochs): mean, best and worst tau_sq_err_mean.
REFERENCE_RESULTS = {
    "delan_character": {
        "DeLaN, structured Lagrangian": {"mean": 2.18e-5, "best": 1.40e-5, "worst": 3.22e-5},
        "DeLaN, black-box Lagrangian": {"mean": 2.81e-5, "best": 1.62e-5, "worst": 3.50e-5},
        "Hamiltonian network, structured": {"mean": 5.36e-6, "best": 4.42e-6, "worst": 6.99e-6},
        "Feed-forward network": {"mean": 6.17e-4, "best": 4.30e-4, "worst": 1.02e-3},
    }
}
#: Which arm's features and fallback hyperparameters a dataset uses.
DATASET_ARM = {"delan_character": "two_joint"}


def _loaders() -> dict[str, Callable[[], Dataset]]:
    return {"delan_character": load_delan_character}


def dataset_names() -> list[str]:
    """Datasets ``identify`` accepts."""
    return list(_loaders())


def result_path(dataset_name: str, method: str, seed: int, results_dir: str | Path) -> Path:
    """``<results_dir>/identify/<dataset>/<method>/seed<k>/result.json``."""
    return Path(results_dir) / "identify" / dataset_name / method / f"seed{int(seed)}" / "result.json"


def resolve_identify_config(dataset_name: str, method: str, overrides: dict | None = None) -> dict[str, dict]:
    """``{"model": ..., "train": ...}`` for ``method`` on ``dataset_name``, with overrides applied.

    Raises:
        UsageError: for an unknown dataset, a method without a model of its own, or a bad override key.
    """

    if dataset_name not in _loaders():
        raise UsageError(f"unknown dataset {dataset_name!r}; choose from: {', '.join(_loaders())}")
    get_method(method)
    if method not in dynamics_methods():
        raise UsageError(f"method {method!r} trains no model of its own; choose from: {', '.join(dynamics_methods())}")
    arm = DATASET_ARM[dataset_name]
    overrides = dict(overrides or {})
    named = overrides.pop("model.config", None)  # a named configuration (e.g. lnn's "reference")
    named = None if named is None else str(named)
    cfg = {}
    for section in ("model", "train"):
        cfg[section] = (config.hyperparams(method, section, dataset_name, named)
                        or config.hyperparams(method, section, arm, named))
    for key, value in overrides.items():
        section, _, name = key.partition(".")
        if section not in cfg or not name or "." in name:
            raise UsageError(f"identify accepts model.* and train.* overrides, not {key!r}")
        cfg[section][name] = value

    config.check_learned(arm, method, cfg["model"], cfg["train"], tasks.DOMAINS[arm].N_JOINTS)
    return cfg


def identify(dataset_name: str, method: str, seed: int, results_dir: Path, overrides: dict | None = None,
             progress: bool = True) -> dict:
    """Train ``method`` on the dataset's training part, score it on its test part, write result.json.

    Args:
        dataset_name: a packaged dataset (see :func:`dataset_names`).
        method: a dynamics method (``linn``, ``linn-mlp``, ``linn-aug``, ``linn-convex``, ``lnn``, ``delan``).
        seed: seed of initialisation and batching.
        results_dir: root of the results tree.
        overrides: dotted ``model.*`` / ``train.*`` keys to values.
        progress: progress bar on stderr.

    Returns:
        The result dict written to :func:`result_path`: ``dataset``, ``method``, ``seed``, ``config``,
        ``metrics`` (``tau_sq_err_mean``, ``test_tau_mse`` and ``test_tau_nmse`` per joint, ``train_tau_sq_err_mean``,
        component errors against the stored truth), ``training``, ``timing`` (``train_s``,
        ``seconds_per_epoch``, ``us_per_inference_sample`` batched torch, ``us_per_inference_sample_numpy``,
        ``us_per_control_step``) and the authors' ``reference`` numbers.
    """
    cfg = resolve_identify_config(dataset_name, method, overrides)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # small models: more threads only contend (40x slower measured on 2 busy cores)
    try:
        return _identify(dataset_name, method, seed, Path(results_dir), cfg, progress)
    finally:
        torch.set_num_threads(threads)


def _identify(dataset_name: str, method: str, seed: int, results_dir: Path, cfg: dict, progress: bool) -> dict:
    data = _loaders()[dataset_name]()
    arm = DATASET_ARM[dataset_name]
    model = get_method(method).build_model(arm, data.n_joints, cfg["model"])
    fit_info = training.fit(model, data, cfg["train"], seed, progress=progress)
    model.eval()
    train, test = data.part("train"), data.part("test")
    scores = metrics.tau_metrics(model, test)
    scores["train_tau_sq_err_mean"] = metrics.tau_metrics(model, train)["tau_sq_err_mean"]
    if dataset_name == "delan_character":
        scores.update(_delan_component_errors(model, data))
    result = {
        "dataset": dataset_name, "method": method, "seed": int(seed), "config": cfg,
        "n_train": train.n_samples, "n_test": test.n_samples,
        "test_labels": data.meta.get("test_characters"),
        "metrics": scores,
        "training": {k: fit_info.get(k) for k in ("solver", "epochs", "n_train", "n_val", "train_loss",
                                                  "best_val_loss", "stopped_early", "skipped_steps")},
        "timing": {"train_s": fit_info.get("train_s"), "seconds_per_epoch": fit_info.get("seconds_per_epoch"),
                   **inference_timing(model, test)},
        "reference": REFERENCE_RESULTS.get(dataset_name, {}),
        "versions": checkpoint.versions(),
    }
    result = jsonable(result)
    checkpoint.write_json(result_path(dataset_name, method, seed, results_dir), result)
    return result


def _delan_component_errors(model, data: Dataset) -> dict[str, float]:
    """RMS errors of H, C qd, G at the test states against the dataset's stored ground truth."""
    truth = load_delan_character_truth()
    rows = slice(*data.split["test"])
    q = torch.as_tensor(data.q[rows], dtype=torch.float64)
    qd = torch.as_tensor(data.qd[rows], dtype=torch.float64)
    try:
        with torch.no_grad():
            comp = model.components(q, qd)
    except RuntimeError:  # models that differentiate inside (LNN) need autograd on
        comp = model.components(q, qd)
    out = {}
    for name, est, true in (("H", comp.H, truth["mass_matrix"][rows]), ("Cqd", comp.c, truth["c"][rows]),
                            ("G", comp.G, truth["g"][rows])):
        e = est.detach().numpy().reshape(len(true), -1)
        t = true.reshape(len(true), -1)
        rmse = float(np.sqrt(np.mean(np.sum((e - t) ** 2, axis=1))))
        out[f"{name}_rmse"] = rmse
        out[f"{name}_rel_err"] = rmse / float(np.sqrt(np.mean(np.sum(t**2, axis=1))))
    return out


def inference_timing(model, test: Dataset, repeats: int = 5) -> dict[str, float]:
    """Median timings: batched torch inverse dynamics and the NumPy control model, per sample / step.

    ``us_per_inference_sample``: one batched ``inverse_dynamics`` call over the test set, divided by its
    size. ``us_per_inference_sample_numpy``: the control model's one-state ``inverse``.
    ``us_per_control_step``: one ``ControlModel.torque(q, qd, a, v)`` call, the controller's ``p_hat``.
    """
    n = test.n_samples
    t = {k: torch.as_tensor(getattr(test, k), dtype=torch.float64) for k in ("q", "qd", "qdd")}
    batched = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        _inverse_no_grad(model, t["q"], t["qd"], t["qdd"])
        batched.append((time.perf_counter() - t0) / n)
    control = model.control_model()
    k = min(n, 200)
    rng = np.random.default_rng(0)
    a = test.qdd[:k] + rng.normal(size=(k, test.n_joints))
    v = test.qd[:k] + rng.normal(size=(k, test.n_joints))
    inv, step = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for i in range(k):
            control.inverse(test.q[i], test.qd[i], test.qdd[i])
        inv.append((time.perf_counter() - t0) / k)
        t0 = time.perf_counter()
        for i in range(k):
            control.torque(test.q[i], test.qd[i], a[i], v[i])
        step.append((time.perf_counter() - t0) / k)
    return {"us_per_inference_sample": 1e6 * statistics.median(batched),
            "us_per_inference_sample_numpy": 1e6 * statistics.median(inv),
            "us_per_control_step": 1e6 * statistics.median(step)}


def format_identify_table(result: dict) -> str:
    """A plain-text summary of an identify result, with the authors' reference numbers."""
    m, tm, tr = result.get("metrics", {}), result.get("timing", {}), result.get("training", {})

    def f(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    lines = [f"{result.get('method')} on {result.get('dataset')}, seed {result.get('seed')}: "
             f"{result.get('n_train')} train / {result.get('n_test')} test samples"]
    rows = [("tau_sq_err_mean (test)", f(m.get("tau_sq_err_mean"))),
            ("tau_sq_err_mean (train)", f(m.get("train_tau_sq_err_mean"))),
            ("test_tau_mse per joint", ", ".join(f(x) for x in m.get("test_tau_mse", []))),
            ("test_tau_nmse per joint (MSE / Var tau_test)", ", ".join(f(x) for x in m.get("test_tau_nmse", []))),
            *[(k, f(m[k])) for k in ("H_rel_err", "Cqd_rel_err", "G_rel_err") if k in m],
            ("epochs", f(tr.get("epochs"))), ("stopped early", f(tr.get("stopped_early"))),
            ("train s", f(tm.get("train_s"))), ("s per epoch", f(tm.get("seconds_per_epoch"))),
            ("us per inference sample (batched torch)", f(tm.get("us_per_inference_sample"))),
            ("us per inference sample (NumPy)", f(tm.get("us_per_inference_sample_numpy"))),
            ("us per control step", f(tm.get("us_per_control_step")))]
    width = max(len(k) for k, _ in rows)
    lines += [f"  {k:<{width}}  {v}" for k, v in rows]
    ref = result.get("reference") or {}
    if ref:
        lines.append("  authors' results, tau_sq_err_mean over 10 seeds (5,000 epochs): mean [best, worst]")
        lines += [f"    {name}: {r['mean']:.3g} [{r['best']:.3g}, {r['worst']:.3g}]" for name, r in ref.items()]
    return "\n".join(lines)
