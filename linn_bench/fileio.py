"""Small file utilities shared across the package: atomic writes and package provenance."""

from __future__ import annotations

import importlib.metadata
import math
import os
import platform
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

TMP_SUFFIX = ".tmp"
_PACKAGES = ("linn-bench", "numpy", "torch", "mujoco", "dm-control", "mcap", "rerun-sdk", "safetensors")


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` through a temporary file beside it, then rename it into place.

    Readers never see a half-written file, an existing file is replaced only once the new one is
    complete, and the file gets the usual permissions (0666 less the umask), unlike a bare ``mkstemp``.

    Args:
        path: the final file.
        write: called with the temporary file, opened for binary writing.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=TMP_SUFFIX)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_bytes_atomically(path: Path, data: bytes) -> Path:
    """:func:`atomic_write` of a bytes object."""
    return atomic_write(path, lambda fh: fh.write(data))


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a result depends on, for provenance.

    A package that is not installed maps to ``"not installed"``.
    """
    versions = {"python": platform.python_version()}
    for name in _PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def jsonable(obj: Any) -> Any:
    """``obj`` with NumPy scalars made plain and non-finite floats made None, for strict JSON."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    return obj
