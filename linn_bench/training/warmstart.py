"""Adapted-weights checkpoints and warm starts (issue 9, item 4).

An adaptive run saves the final (fine-tuned) weights of its model as a checkpoint in
``<run dir>/final_model/`` (:mod:`linn_bench.training.checkpoint`: safetensors + JSON, atomic writes). A later
run starts from it with ``--set control.init_from="<run dir or checkpoint dir>"``; the checkpoint's
SHA-256 is put into the run's config as ``control.init_from_sha256``, so the warm start is part of
the run's identity (its config hash), not only its path.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from linn_bench.core.errors import UsageError
from linn_bench.training import checkpoint

FINAL_MODEL_DIR = "final_model"
CONFIG_FILE = checkpoint.CONFIG_FILE


def checkpoint_dir(path: str | Path) -> Path:
    """The checkpoint folder that ``path`` names: a checkpoint itself, or a run dir holding ``final_model/``.

    Raises:
        UsageError: when ``path`` is neither.
    """
    path = Path(path)
    if (path / CONFIG_FILE).is_file():
        return path
    if (path / FINAL_MODEL_DIR / CONFIG_FILE).is_file():
        return path / FINAL_MODEL_DIR
    raise UsageError(f"control.init_from {str(path)!r} is neither a checkpoint folder (with "
                     f"{CONFIG_FILE}) nor a run directory holding {FINAL_MODEL_DIR}/")


def resolve_init(cfg: dict, task: str | None = None, n_joints: int | None = None,
                 model_method: str | None = None, model_config: dict | None = None) -> None:
    """Check ``cfg["control"]["init_from"]`` whole and canonicalise it in the config (in place).

    The path becomes the checkpoint folder's resolved absolute path (a run dir names its
    ``final_model/``), so that every spelling of one checkpoint gives one configuration hash, and the
    checkpoint's SHA-256 is recorded as ``control.init_from_sha256``. Checked here, before any data
    is collected or model trained: the checkpoint is complete (its tensor file exists and its SHA-256
    is the one ``model.json`` records) and, when given, of this arm (``task``), joint count, model
    family (``model_method``) and model options (``model_config``, the ``config()`` of the model the
    run's ``model`` section builds).

    Raises:
        UsageError: one line naming the checkpoint and what does not fit.
    """
    control = cfg.get("control", {})
    init = control.get("init_from") or ""
    if not init:
        return
    folder = checkpoint_dir(init).resolve()
    where = f"control.init_from {str(init)!r}"
    meta = checkpoint.read_config(folder)
    if not meta or "tensors_sha256" not in meta:
        raise UsageError(f"{where}: its {CONFIG_FILE} is unreadable or not a linn-bench checkpoint")
    tensor = folder / str(meta.get("tensor_file") or checkpoint.TENSOR_FILE)
    if not tensor.is_file():
        raise UsageError(f"{where}: the checkpoint is incomplete (no {tensor.name} in {folder})")
    if checkpoint.file_sha256(tensor) != meta["tensors_sha256"]:
        raise UsageError(f"{where}: the checkpoint is damaged or truncated ({tensor.name}'s SHA-256 differs "
                         f"from the one in {CONFIG_FILE})")
    for key, want, what in (("task", task, "arm"), ("n_joints", n_joints, "joint count"),
                            ("method", model_method, "model method")):
        if want is not None and meta.get(key) != want:
            raise UsageError(f"{where} holds a checkpoint of {what} {meta.get(key)!r}; this run needs {what} {want!r}")
    if model_config is not None and _canonical(meta.get("model_config")) != _canonical(model_config):
        diff = sorted(k for k in set(model_config) | set(meta.get("model_config") or {})
                      if _canonical((meta.get("model_config") or {}).get(k)) != _canonical(model_config.get(k)))
        shown = ", ".join(f"model.{k} {(meta.get('model_config') or {}).get(k)!r} (this run: {model_config.get(k)!r})"
                          for k in diff[:3])
        raise UsageError(f"{where} holds a {meta.get('method')} model with other options: {shown}; a warm start "
                         f"runs the checkpoint's model, so the run's model.* options must be the checkpoint's")
    control["init_from"] = str(folder)
    control["init_from_sha256"] = meta["tensors_sha256"]


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, default=str)


def describe(cfg: dict) -> dict | None:
    """What a warm-started run started from, for its ``result.json``: the checkpoint folder, its
    SHA-256 and its offline identification (``train.json``'s test scores, when the checkpoint has one,
    e.g. a refit or a model cache); None without ``control.init_from``."""
    control = cfg.get("control", {})
    init = control.get("init_from") or ""
    if not init:
        return None
    folder = checkpoint_dir(init)
    meta = checkpoint.read_config(folder) or {}
    try:
        train_json = json.loads((folder / "train.json").read_text())
    except (OSError, ValueError):
        train_json = None
    return {"dir": str(folder), "sha256": control.get("init_from_sha256") or meta.get("tensors_sha256"),
            "method": meta.get("method"), "kind": meta.get("kind"),
            "train_json": train_json if isinstance(train_json, dict) else None}


def load_initial(cfg: dict, task: str, model_method: str):
    """The model a warm-started run starts from, or None when ``control.init_from`` is empty.

    Raises:
        UsageError: when the checkpoint is damaged, for another task or another model family.
    """
    init = cfg.get("control", {}).get("init_from") or ""
    if not init:
        return None
    folder = checkpoint_dir(init)
    meta = checkpoint.read_config(folder) or {}
    want = cfg["control"].get("init_from_sha256")
    if want and meta.get("tensors_sha256") != want:
        raise UsageError(f"control.init_from {init!r} changed since the run was configured (SHA-256 differs)")
    model = checkpoint.load(folder, task=task)
    if meta.get("method") != model_method:
        raise UsageError(f"control.init_from {init!r} holds a {meta.get('method')!r} model; "
                         f"this method needs a {model_method!r} model")
    return model


def with_adapted_weights(model, control_model) -> Any:
    """A copy of the torch LINN ``model`` whose last layers hold ``control_model``'s current weights.

    The inverse of :class:`linn_bench.models.linn.LINNControlModel`'s export: ``W[a, k, b]`` of H and C
    go back to row ``a n + b``, column ``k`` of ``[W | b]``; G and F are ``[W | b]`` as they are; a
    convex model's ``w_H`` goes to its parameter.
    """
    out = copy.deepcopy(model)
    n = out.n_joints
    weights = control_model.weights
    with torch.no_grad():
        for part, W in weights.items():
            if part == "w_H":
                out.w_H.copy_(torch.as_tensor(W, dtype=out.w_H.dtype))
            elif part in ("H", "C"):
                out._set_out(part, np.asarray(W).transpose(0, 2, 1).reshape(n * n, -1))
            else:
                out._set_out(part, np.asarray(W))
    out.eval()
    return out


def save_final(model, control_model, run_dir: Path, task: str, method: str, extra: dict | None = None) -> Path:
    """Write the final weights of an adaptive run to ``<run_dir>/final_model/`` (atomically, file by file)."""
    final = with_adapted_weights(model, control_model)
    return checkpoint.save(final, Path(run_dir) / FINAL_MODEL_DIR, method=method, task=task, extra=extra)
