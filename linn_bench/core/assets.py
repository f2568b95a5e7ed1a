"""Locate the MJCF models shipped with linn-bench.

A built wheel carries them inside the package (``linn_bench/_assets/mjcf``); an editable install or a
source checkout finds them at the repository's top level (``assets/mjcf``).
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent.parent  # linn_bench/
_CANDIDATES = (_PACKAGE_DIR / "_assets" / "mjcf", _PACKAGE_DIR.parent / "assets" / "mjcf")


def mjcf_dir() -> Path:
    """Return the folder holding the MJCF files.

    Raises:
        FileNotFoundError: when neither the installed nor the source location exists.
    """
    for candidate in _CANDIDATES:
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"MJCF assets not found in any of: {', '.join(map(str, _CANDIDATES))}")


def mjcf_path(name: str) -> Path:
    """Return the path of the MJCF model ``<name>.xml``."""
    path = mjcf_dir() / f"{name}.xml"
    if not path.is_file():
        raise FileNotFoundError(f"no MJCF model named {name!r} in {mjcf_dir()}")
    return path
