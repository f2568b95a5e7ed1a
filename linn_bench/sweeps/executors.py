"""Where a sweep's tasks run: a local process pool (the default) or Ray.

Both executors have the same small interface (:class:`Executor`), which is all
:func:`linn_bench.sweeps.schedule.run_sweep` uses:

* ``slots`` — how many tasks may run at once;
* ``submit(kind, payload, inputs, results_dir) -> handle`` — start
  :func:`linn_bench.sweeps.worker.execute` ``(kind, payload, results_dir)`` somewhere;
* ``wait(handles) -> [(handle, outcome), ...]`` — block until at least one has finished and return
  every finished one (a worker that died is a failed outcome, not an exception);
* ``abort()`` — stop at once (the driver was interrupted); ``close()`` — stop when idle.

``inputs`` names the files (or folders) under ``results_dir`` a task reads — its dataset, its
trained model. The pool ignores them (its workers share the driver's disk). Ray ships them:

* ``storage = "driver"`` (the default): a task gets its inputs' bytes, runs under a scratch results
  directory on its node, and returns the bytes of every file it wrote there (run directory, model
  cache entry, dataset); the driver writes them into its own results directory, each atomically
  (temporary file + rename). Nothing needs to be shared between nodes, and the driver's tree ends up
  exactly as after a local sweep.
* ``storage = "shared"``: every node mounts the results directory at the same path (NFS, a
  cluster file system); tasks read and write it in place.

Every worker runs with one BLAS / OpenMP / torch thread (:data:`THREAD_ENV`), so N workers use N cores.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import secrets
import shutil
import signal
import socket
import tempfile
from pathlib import Path
from typing import Any, Protocol

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.sweeps.worker import default_workers, execute

#: Environment of every worker: one thread per BLAS / OpenMP runtime.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "NUMEXPR_NUM_THREADS": "1", "VECLIB_MAXIMUM_THREADS": "1"}
EXECUTORS = ("pool", "ray")
#: Files a task leaves that are not results (locks, temporary files of atomic writes).
_SKIP_SUFFIXES = (".lock", ".tmp")


class Executor(Protocol):
    """What the scheduler needs of an executor (see the module docstring); both executors have it."""

    #: How many tasks may run at once.
    slots: int

    def submit(self, kind: str, payload: dict[str, Any], inputs: list[str], results_dir: str | Path) -> Any:
        """Start ``execute(kind, payload, results_dir)`` somewhere; a handle for :meth:`wait`."""
        ...

    def wait(self, handles: list) -> list[tuple[Any, dict[str, Any]]]:
        """Block until at least one task has finished; every finished one with its outcome."""
        ...

    def abort(self) -> None:
        """Stop at once (the driver was interrupted)."""
        ...

    def close(self) -> None:
        """Stop when idle."""
        ...


def make_executor(name: str, workers: int | None = None, address: str | None = None,
                  storage: str = "driver"):
    """The executor called ``name`` (``pool`` or ``ray``).

    Raises:
        UsageError: for an unknown name, a bad worker count, or ``address`` with the pool.
    """
    if name not in EXECUTORS:
        raise UsageError(f"unknown executor {name!r}; choose from: {', '.join(EXECUTORS)}")
    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be a whole number >= 1, got {workers}")
    if name == "pool":
        if address is not None:
            raise UsageError("--address is for --executor ray (the pool runs on this machine)")
        return PoolExecutor(workers)
    return RayExecutor(workers, address, storage)


def _one_thread() -> None:
    os.environ.update(THREAD_ENV)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


#: Whether this pool worker is running a task (its SIGTERM handler reads it).
_BUSY = False


def _on_terminate(signum: int, frame: Any) -> None:  # noqa: ARG001 - signal handler signature
    """SIGTERM in a pool worker (the driver aborting): a running task is interrupted like Ctrl-C in a
    single run, so a run keeps its partial recording (``seed<k>.partial/``) and removes its temporary
    folder; an idle worker just exits."""
    if _BUSY:
        raise KeyboardInterrupt
    os._exit(128 + signum)


def _init_worker() -> None:
    """Pool worker initialiser: one thread, no inherited SIGINT handling (the driver stops us with
    SIGTERM, see :func:`_on_terminate`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _on_terminate)
    _one_thread()


def _call(kind: str, payload: dict[str, Any], results_dir: str) -> dict[str, Any]:
    global _BUSY
    _BUSY = True
    try:
        return execute(kind, payload, results_dir)
    except KeyboardInterrupt:  # terminated by the driver: the task has cleaned up; nobody waits for us
        os._exit(130)
    finally:
        _BUSY = False


class PoolExecutor:
    """A local process pool (``spawn`` start method), one task per worker at a time.

    Args:
        workers: number of processes; every core this process may use by default.
    """

    def __init__(self, workers: int | None = None):
        self.slots = int(workers or default_workers())
        self._pool: cf.ProcessPoolExecutor | None = None

    def _ensure_pool(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:
            # Workers are spawned with the thread variables set, so numpy's BLAS reads them at import.
            saved = {k: os.environ.get(k) for k in THREAD_ENV}
            os.environ.update(THREAD_ENV)
            try:
                self._pool = cf.ProcessPoolExecutor(max_workers=self.slots, mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=_init_worker)
                # Start every worker now, while the variables are set (the pool spawns lazily).
                for f in [self._pool.submit(os.getpid) for _ in range(self.slots)]:
                    f.result()
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        return self._pool

    def submit(self, kind: str, payload: dict[str, Any], inputs: list[str], results_dir: str | Path):
        """Start a task; ``inputs`` are not needed (the workers share this disk)."""
        return self._ensure_pool().submit(_call, kind, payload, str(results_dir))

    def wait(self, handles: list) -> list[tuple[Any, dict[str, Any]]]:
        """Block until at least one task has finished; every finished one with its outcome."""
        done, _ = cf.wait(handles, return_when=cf.FIRST_COMPLETED)
        out = []
        broken = False
        for future in done:
            try:
                out.append((future, future.result()))
            except cf.process.BrokenProcessPool as err:
                broken = True
                out.append((future, {"ok": False, "kind": "?", "wall_s": 0.0,
                                     "error": f"worker process died ({err}); the pool was restarted"}))
            except Exception as err:  # pickling errors and the like
                out.append((future, {"ok": False, "kind": "?", "wall_s": 0.0, "error": f"{type(err).__name__}: {err}"}))
        if broken:
            self._restart()
        return out

    def _restart(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None

    def abort(self) -> None:
        """Stop now (on Ctrl-C or an error of the driver): queued tasks cancelled, workers terminated.

        A terminated run leaves no result, keeps its partial recording as ``seed<k>.partial/`` and
        removes its temporary folder (:func:`_on_terminate`).
        """
        if self._pool is not None:
            processes = list(getattr(self._pool, "_processes", {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                process.terminate()
            for process in processes:
                process.join(timeout=10)
                if process.is_alive():  # did not stop within 10 s: its run leaves its temporary folder
                    process.kill()
            self._pool = None

    def close(self) -> None:
        """Stop the workers once their tasks are done (tasks still queued are cancelled)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


# ---------------------------------------------------------------------------------------------
# Ray


def read_inputs(results_dir: Path, inputs: list[str]) -> dict[str, bytes]:
    """The bytes of every file named by ``inputs`` (files, or folders taken whole), keyed by relative path."""
    root = Path(results_dir)
    out: dict[str, bytes] = {}
    for rel in inputs:
        path = root / rel
        files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else []
        for f in files:
            if not f.name.endswith(_SKIP_SUFFIXES) and not f.name.startswith("."):
                out[f.relative_to(root).as_posix()] = f.read_bytes()
    return out


def write_outputs(results_dir: Path, files: dict[str, bytes]) -> list[Path]:
    """Write a task's returned files under ``results_dir``, each atomically.

    Raises:
        ValueError: for a path that is absolute or leaves ``results_dir``.
    """
    root = Path(results_dir).resolve()
    written = []
    for rel, data in sorted(files.items()):
        target = (root / rel).resolve()
        if Path(rel).is_absolute() or root not in target.parents:
            raise ValueError(f"a task returned a file outside the results directory: {rel!r}")
        target.parent.mkdir(parents=True, exist_ok=True)
        written.append(write_bytes_atomically(target, data))
    return written


def run_in_scratch(kind: str, payload: dict[str, Any], inputs: dict[str, bytes]) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run a task under a fresh scratch results directory holding ``inputs``; return its new files.

    This is what a Ray task does in ``storage = "driver"`` mode (and what the tests call directly).
    """
    scratch = Path(tempfile.mkdtemp(prefix="linn-bench-task-"))
    try:
        for rel, data in inputs.items():
            path = scratch / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        outcome = execute(kind, payload, str(scratch))
        files: dict[str, bytes] = {}
        for path in sorted(p for p in scratch.rglob("*") if p.is_file()):
            rel = path.relative_to(scratch).as_posix()
            if path.name.endswith(_SKIP_SUFFIXES) or path.name.startswith("."):
                continue
            data = path.read_bytes()
            if inputs.get(rel) != data:
                files[rel] = data
        outcome["files_returned"] = len(files)
        outcome["bytes_returned"] = sum(len(v) for v in files.values())
        return outcome, files
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _ray_task(kind: str, payload: dict[str, Any], inputs: dict[str, bytes], shared_dir: str | None):
    _one_thread()
    if shared_dir is not None:
            return execute(kind, payload, shared_dir), {}
    return run_in_scratch(kind, payload, inputs)


AUTH_VARS = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")
#: Seconds :func:`check_address` waits for a cluster's head to accept a connection.
CONNECT_TIMEOUT_S = 5.0


def check_address(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Check that a Ray ``--address`` (``ray://host:port``, ``host:port`` or ``host``: port 6379)
    resolves and accepts a TCP connection within ``timeout_s``, before ``ray.init`` waits on it
    (Ray itself retries for minutes, and then speaks of authentication tokens). ``auto`` and
    ``local`` are Ray's own and are left to it.

    Raises:
        UsageError: one line naming the host and port and what failed.
    """
    if address in ("auto", "local"):
        return
    rest = address.split("://", 1)[-1].split("/", 1)[0]
    if rest.startswith("["):  # [IPv6]:port
        host, _, port_text = rest[1:].partition("]")
        port_text = port_text.lstrip(":")
    elif rest.count(":") == 1:
        host, port_text = rest.split(":")
    else:
        host, port_text = rest, ""
    port_text = port_text or ("10001" if address.startswith("ray://") else "6379")
    try:
        port = int(port_text)
        if not (0 < port <= 65535) or not host:
            raise ValueError
    except ValueError:
        raise UsageError(f"--address {address!r} is not HOST:PORT (e.g. ray://head:10001 or head:6379)") from None
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as err:
        raise UsageError(f"cannot reach the Ray cluster at {host}:{port}: the host {host!r} does not resolve "
                         f"({err.strerror or err})") from None
    last: OSError | None = None
    for family, kind, proto, _, where in infos:
        try:
            with socket.socket(family, kind, proto) as sock:
                sock.settimeout(timeout_s)
                sock.connect(where)
            return
        except OSError as err:
            last = err
    if isinstance(last, TimeoutError):
        reason = f"no answer within {timeout_s:g} s"
    else:
        reason = getattr(last, "strerror", None) or str(last)
    raise UsageError(f"cannot reach the Ray cluster at {host}:{port}: {reason}; is the head node up "
                     "(ray start --head) and the port open?")


class RayExecutor:
    """The same tasks as Ray tasks (one CPU each), on a local Ray instance or an existing cluster.

    Args:
        workers: tasks at once; locally also the ``num_cpus`` of the instance (default: every core);
            on a cluster its CPU count by default.
        address: an existing cluster (``ray://host:10001`` or ``host:6379``); None starts a local
            instance (or uses the one this process already initialised).
        storage: ``"driver"`` (files travel with the tasks) or ``"shared"`` (every node mounts the
            results directory at the same path); see the module docstring.

    A local instance keeps Ray's token authentication on without writing ``~/.ray/auth_token``: unless
    the environment already says how to authenticate (``RAY_AUTH_MODE``, ``RAY_AUTH_TOKEN``,
    ``RAY_AUTH_TOKEN_PATH``), the executor sets a fresh random ``RAY_AUTH_TOKEN`` for this process
    and the instance it starts. A cluster's token must be given the usual Ray ways (README).
    """

    STORAGE = ("driver", "shared")

    def __init__(self, workers: int | None = None, address: str | None = None, storage: str = "driver"):
        try:
            import ray
        except ImportError:
            raise UsageError("--executor ray needs Ray: pip install 'linn-bench[ray]'") from None
        if storage not in self.STORAGE:
            raise UsageError(f"unknown storage {storage!r}; choose from: {', '.join(self.STORAGE)}")
        self._ray = ray
        self.storage = storage
        self._owns = False
        self._saved_env: dict[str, str | None] = {}
        if not ray.is_initialized():
            if address is not None:
                check_address(address)  # a short check first: ray.init would wait minutes on a wrong host
            try:
                if address is None:
                    # The local instance's processes inherit this environment: one thread each, and a
                    # token of this session (no runtime_env, so Ray's pre-started workers can be used).
                    self._saved_env = {k: os.environ.get(k) for k in (*THREAD_ENV, "RAY_AUTH_TOKEN")}
                    os.environ.update(THREAD_ENV)
                    if not any(os.environ.get(k) for k in AUTH_VARS):
                        os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
                    ray.init(num_cpus=int(workers or default_workers()), include_dashboard=False,
                             logging_level="warning", log_to_driver=False)
                else:
                    ray.init(address=address, runtime_env={"env_vars": dict(THREAD_ENV)}, logging_level="warning",
                             log_to_driver=False)
            except Exception as err:
                self._restore_env()
                raise UsageError(f"cannot start or reach Ray{f' at {address}' if address else ''}: "
                                 f"{str(err).splitlines()[0] if str(err) else type(err).__name__}") from None
            self._owns = True
        cpus = int(ray.cluster_resources().get("CPU", 1))
        self.slots = int(workers or cpus)
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_task)
        self._results_dir: dict[Any, Path] = {}

    def submit(self, kind: str, payload: dict[str, Any], inputs: list[str], results_dir: str | Path):
        """Start a task as a Ray task, with its inputs' bytes unless storage is shared."""
        results_dir = Path(results_dir)
        if self.storage == "shared":
            ref = self._remote.remote(kind, payload, {}, str(results_dir))
        else:
            ref = self._remote.remote(kind, payload, read_inputs(results_dir, inputs), None)
        self._results_dir[ref] = results_dir
        return ref

    def wait(self, handles: list) -> list[tuple[Any, dict[str, Any]]]:
        """Block until at least one task has finished; write its files; every finished one with its outcome."""
        ray = self._ray
        done, _ = ray.wait(handles, num_returns=1)
        more, _ = ray.wait([h for h in handles if h not in done], num_returns=len(handles) - len(done), timeout=0)
        out = []
        for ref in done + more:
            results_dir = self._results_dir.pop(ref)
            try:
                outcome, files = ray.get(ref)
                write_outputs(results_dir, files)
            except Exception as err:  # the worker died, or its files could not be written
                outcome = {"ok": False, "kind": "?", "wall_s": 0.0,
                           "error": f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"}
            out.append((ref, outcome))
        return out

    def abort(self) -> None:
        """Cancel every task still running (force-kills their workers)."""
        for ref in list(self._results_dir):
            try:
                self._ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished, or the cluster is gone
                pass
        self._results_dir.clear()

    def _restore_env(self) -> None:
        for k, v in self._saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        self._saved_env = {}

    def close(self) -> None:
        """Shut down the Ray instance this executor started (not one it found running)."""
        if self._owns:
            self._ray.shutdown()
            self._owns = False
        self._restore_env()
