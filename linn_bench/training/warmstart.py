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

from linn_bench.core.errors import UsageError
from linn_bench.training import checkpoint

FINAL_MODEL_DIR = "final_model"
CONFIG_FILE = "model.json"  # linn_bench.training.checkpoint.CONFIG_FILE (not imported: config.resolve stays torch-free)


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


def _read_meta(folder: Path) -> dict | None:
    try:
        meta = json.loads((folder / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def resolve_init(cfg: dict) -> None:
    """Check ``cfg["control"]["init_from"]`` and record the checkpoint's SHA-256 in the config (in place).

    Raises:
        UsageError: when the path does not hold a checkpoint.
    """
    control = cfg.get("control", {})
    init = control.get("init_from") or ""
    if not init:
        return
    meta = _read_meta(checkpoint_dir(init))
    if not meta or "tensors_sha256" not in meta:
        raise UsageError(f"control.init_from {init!r}: its {CONFIG_FILE} is unreadable")
    control["init_from_sha256"] = meta["tensors_sha256"]


def load_initial(cfg: dict, task: str, model_method: str):
    """The model a warm-started run starts from, or None when ``control.init_from`` is empty.

    Raises:
        UsageError: when the checkpoint is damaged, for another task or another model family.
    """
    init = cfg.get("control", {}).get("init_from") or ""
    if not init:
        return None
    folder = checkpoint_dir(init)
    meta = _read_meta(folder) or {}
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
    import torch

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
