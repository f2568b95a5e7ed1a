"""Small file utilities shared across the package: atomic writes, per-process temporary names, file
locks, directory swaps and package provenance.

Every file the package writes goes through a temporary name unique to the writing process
(``.<name>.<pid>.<random>.tmp`` beside the target) and is renamed into place only once complete, so a
reader never sees a half-written file and two processes never share a temporary file. Temporaries left
by a killed process are recognisable by the pid in their name and are removed by
:func:`remove_stale_temps` once that process is gone.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import importlib.metadata
import math
import os
import platform
import re
import secrets
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

TMP_SUFFIX = ".tmp"
LOCK_SUFFIX = ".lock"
_PACKAGES = ("linn-bench", "numpy", "torch", "mujoco", "dm-control", "mcap", "rerun-sdk", "safetensors")
_TMP_NAME = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.[0-9a-f]{8}" + re.escape(TMP_SUFFIX) + "$")


def temp_path(path: Path) -> Path:
    """A temporary name beside ``path`` unique to this process: ``.<name>.<pid>.<8 hex>.tmp``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{TMP_SUFFIX}")


def _umask() -> int:
    umask = os.umask(0)
    os.umask(umask)
    return umask


def atomic_write(path: Path, write: Callable[[BinaryIO], object]) -> Path:
    """Write ``path`` through a temporary file beside it, then rename it into place.

    Readers never see a half-written file, an existing file is replaced only once the new one is
    complete (and flushed to disk), the temporary name is unique to the process (see
    :func:`temp_path`), and the file gets the usual permissions (0666 less the umask).

    Args:
        path: the final file.
        write: called with the temporary file, opened for binary writing.
    """
    path = Path(path)
    tmp = temp_path(path)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666 & ~_umask())
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def write_bytes_atomically(path: Path, data: bytes) -> Path:
    """:func:`atomic_write` of a bytes object."""
    return atomic_write(path, lambda fh: fh.write(data))


def pid_alive(pid: int) -> bool:
    """Whether a process with this id exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(directory: Path) -> list[Path]:
    """Remove the temporaries (files or directories) in ``directory`` left by processes that are gone.

    Returns:
        What was removed.
    """
    removed = []
    try:
        entries = list(Path(directory).iterdir())
    except OSError:
        return removed
    for entry in entries:
        match = _TMP_NAME.match(entry.name)
        if match is None or pid_alive(int(match["pid"])):
            continue
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
    return removed


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive ``fcntl.flock`` on ``path`` (created if needed) for the ``with`` block.

    The kernel releases the lock when the process dies, so a killed holder never blocks others.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666 & ~_umask())
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        with contextlib.suppress(OSError):
            fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def lock_path(entry: Path) -> Path:
    """The lock file guarding a cache entry or run directory: ``.<name>.lock`` beside it."""
    entry = Path(entry)
    return entry.with_name(f".{entry.name}{LOCK_SUFFIX}")


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two paths with Linux ``renameat2(RENAME_EXCHANGE)``; False where unsupported."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


def replace_dir(src: Path, dst: Path) -> None:
    """Put the complete directory ``src`` at ``dst``, replacing any directory there.

    On Linux the two are swapped atomically and the old one is then removed, so ``dst`` always holds
    one complete version; elsewhere the old directory is renamed aside first. Callers that may race
    hold :func:`file_lock` on :func:`lock_path` of ``dst``.
    """
    src, dst = Path(src), Path(dst)
    if not dst.exists() and not dst.is_symlink():
        os.rename(src, dst)
        return
    if dst.is_symlink() or not dst.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "a file is where a directory belongs", str(dst))
    if _exchange(src, dst):
        shutil.rmtree(src)
        return
    aside = temp_path(dst)
    os.rename(dst, aside)
    os.rename(src, dst)
    shutil.rmtree(aside)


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


def write_all_or_none(files: dict[Path, bytes], stale: tuple[Path, ...] = ()) -> list[Path]:
    """Write several files so that either all of them are replaced or none is.

    Every file is first written in full to its own temporary name; only when all are written are
    they renamed into place, and then the ``stale`` paths (files of an earlier set that this one does
    not have) are removed. A failure while writing (a full disk, say) leaves the earlier files as
    they were and no temporary behind.

    Returns:
        The paths written, in the order given.
    """
    temps: list[tuple[Path, Path]] = []
    try:
        for path, data in files.items():
            tmp = temp_path(Path(path))
            temps.append((tmp, Path(path)))
            with open(tmp, "xb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o666 & ~_umask())
    except BaseException:
        for tmp, _ in temps:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        raise
    for tmp, path in temps:
        os.replace(tmp, path)
    for path in stale:
        if Path(path) not in files:
            with contextlib.suppress(FileNotFoundError):
                Path(path).unlink()
    return [path for _, path in temps]
