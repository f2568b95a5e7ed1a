"""Model checkpoints: tensors in safetensors (no pickles) plus a JSON config that rebuilds the model.

A checkpoint is two files in a folder: ``model.safetensors`` (the ``state_dict``) and ``model.json``
(method, task, n_joints, the model config, package versions and the SHA-256 of the tensor file).
Loading rebuilds the model through the method registry and validates everything; any problem — a
missing, truncated or corrupted file, a wrong hash, a method / task / shape mismatch — raises
:class:`~linn_bench.core.errors.UsageError` with a one-line message.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import package_versions, write_bytes_atomically
from linn_bench.methods.registry import get_method
from linn_bench.models.base import DynamicsModel

FORMAT = "linn-bench-checkpoint/1"
TENSOR_FILE = "model.safetensors"
CONFIG_FILE = "model.json"


def versions() -> dict[str, str]:
    """Versions of the packages a checkpoint depends on."""
    return package_versions()


def save(model: DynamicsModel, directory: str | Path, *, method: str, task: str,
         extra: dict[str, Any] | None = None) -> Path:
    """Write ``model`` to ``directory`` (created if needed), each file atomically.

    Args:
        model: the trained model.
        directory: destination folder.
        method: registry name of the method that builds the model (what :func:`load` rebuilds).
        task: the arm.
        extra: more JSON fields to store beside the config.

    Returns:
        The folder.
    """
    from safetensors.torch import save as to_bytes

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tensors = {k: v.detach().contiguous().clone() for k, v in model.state_dict().items()}
    blob = to_bytes(tensors)
    digest = hashlib.sha256(blob).hexdigest()
    write_bytes_atomically(directory / TENSOR_FILE, blob)
    meta = {
        "format": FORMAT, "method": method, "task": task, "n_joints": int(model.n_joints),
        "model_config": model.config(), "tensor_file": TENSOR_FILE, "tensors_sha256": digest,
        "shapes": {k: list(v.shape) for k, v in tensors.items()}, "versions": versions(), **(extra or {}),
    }
    write_json(directory / CONFIG_FILE, meta)
    return directory


def load(directory: str | Path, *, method: str | None = None, task: str | None = None,
         n_joints: int | None = None) -> DynamicsModel:
    """Rebuild and return the model saved in ``directory``, in eval mode.

    Args:
        directory: a folder written by :func:`save`.
        method, task, n_joints: when given, the checkpoint must have been saved with these.

    Raises:
        UsageError: naming what is missing, damaged or mismatched.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    directory = Path(directory)
    meta_path, tensor_path = directory / CONFIG_FILE, directory / TENSOR_FILE
    try:
        meta = json.loads(meta_path.read_text())
    except FileNotFoundError:
        raise UsageError(f"no checkpoint at {directory} (missing {CONFIG_FILE})") from None
    except (OSError, ValueError) as err:
        raise UsageError(f"checkpoint config {meta_path} is unreadable: {err}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise UsageError(f"{meta_path} is not a linn-bench checkpoint (expected format {FORMAT})")
    for key, want in (("method", method), ("task", task), ("n_joints", n_joints)):
        if want is not None and meta.get(key) != want:
            raise UsageError(f"checkpoint {directory} is for {key} {meta.get(key)!r}, not {want!r}")
    if not tensor_path.is_file():
        raise UsageError(f"checkpoint {directory} has no {TENSOR_FILE}")
    if file_sha256(tensor_path) != meta.get("tensors_sha256"):
        raise UsageError(f"checkpoint {tensor_path} is corrupted or truncated (SHA-256 differs from {CONFIG_FILE})")
    try:
        tensors = load_file(str(tensor_path))
    except (SafetensorError, OSError, ValueError) as err:
        raise UsageError(f"cannot read checkpoint tensors {tensor_path}: {err}") from None
    try:
        model = get_method(meta["method"]).build_model(meta["task"], int(meta["n_joints"]), meta["model_config"])
    except UsageError as err:
        raise UsageError(f"checkpoint {directory} cannot be rebuilt: {err}") from None
    except (KeyError, TypeError, ValueError, ArithmeticError, RuntimeError) as err:
        raise UsageError(f"checkpoint {directory}: {CONFIG_FILE} does not describe a model "
                         f"({type(err).__name__}: {err})") from None
    expected = model.state_dict()
    if set(expected) != set(tensors):
        missing, unexpected = sorted(set(expected) - set(tensors)), sorted(set(tensors) - set(expected))
        raise UsageError(f"checkpoint {directory} does not fit its model: missing {missing}, unexpected {unexpected}")
    for key, value in expected.items():
        if tuple(value.shape) != tuple(tensors[key].shape) or value.dtype != tensors[key].dtype:
            raise UsageError(f"checkpoint {directory}: tensor {key} is {tuple(tensors[key].shape)} "
                             f"{tensors[key].dtype}, the model needs {tuple(value.shape)} {value.dtype}")
    model.load_state_dict(tensors)
    model.eval()
    return model


def read_config(directory: str | Path) -> dict[str, Any] | None:
    """The checkpoint's JSON config, or None when there is none, it is unreadable or not a JSON object."""
    try:
        meta = json.loads((Path(directory) / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return None
    return meta if isinstance(meta, dict) else None


def write_json(path: Path, obj: Any) -> None:
    """Write JSON atomically (temporary file, then rename over ``path``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_bytes_atomically(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def file_sha256(path: Path) -> str:
    """The SHA-256 hex digest of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
