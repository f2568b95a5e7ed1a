"""Nothing a user has is overwritten unasked: one check for every command that writes named files.

A command that would replace files already there (``plot``, ``replay --save``, ``train --out``)
refuses with one line naming the first of them and the option that allows it (``--force``); the
files stay as they were.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from linn_bench.core.errors import UsageError


def refuse_existing(paths: Iterable[Path], force: bool = False, option: str = "--force") -> None:
    """Refuse when any of ``paths`` exists, unless ``force``.

    Raises:
        UsageError: naming the first existing path, how many there are, and ``option``.
    """
    if force:
        return
    there = [Path(p) for p in paths if Path(p).exists() or Path(p).is_symlink()]
    if there:
        more = f" (and {len(there) - 1} more)" if len(there) > 1 else ""
        raise UsageError(f"{there[0]} exists{more}; pass {option} to replace it, or write elsewhere")


def refuse_nonempty_dir(folder: Path, force: bool = False, option: str = "--force") -> None:
    """Refuse when ``folder`` is a file, or a directory that holds anything, unless ``force``.

    Raises:
        UsageError: naming the folder and ``option``.
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UsageError(f"{folder} is a file, not a folder to write into")
    if force or not folder.is_dir():
        return
    first = next(iter(sorted(folder.iterdir())), None)
    if first is not None:
        raise UsageError(f"{folder}/ is not empty (it holds {first.name}); pass {option} to write into it, "
                         "or name a new folder")
