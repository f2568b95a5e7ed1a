"""The Rerun web viewer of ``replay --web``, listening on the loopback address unless told otherwise.

rerun-sdk 0.41 from Python can bind its gRPC server to an address (``rr.GrpcServerSink(bind_ip=...)``)
but not its web-viewer HTTP server: ``rr.serve_web_viewer(web_port=...)`` always listens on every
interface (0.0.0.0), and ``rr.serve_grpc(grpc_port=...)`` does too. The ``rerun`` executable that
ships in the same wheel can: ``rerun --serve-web --bind ADDRESS --port GRPC --web-viewer-port WEB``
hosts both servers on ``ADDRESS``. So :class:`WebViewer` runs that executable as a child process on
the chosen address and ports, and the replay connects to it as an ordinary SDK client over loopback
(``RecordingStream.connect_grpc``); the replaying process itself listens on nothing.

Port 0 means "any free port": one is picked here (bound and released), so that the URL printed
is the URL that works.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from pathlib import Path
from types import TracebackType

from linn_bench.core.errors import UsageError

DEFAULT_BIND = "127.0.0.1"
DEFAULT_WEB_PORT = 9090  # rerun's defaults
DEFAULT_GRPC_PORT = 9876
START_TIMEOUT_S = 60.0


def rerun_executable() -> Path:
    """The ``rerun`` binary of the installed rerun-sdk (``RERUN_CLI_PATH`` overrides it).

    Raises:
        UsageError: when there is none.
    """
    override = os.environ.get("RERUN_CLI_PATH")
    if override:
        return Path(override)
    try:
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / ("rerun.exe" if sys.platform.startswith("win") else "rerun")
        if binary.is_file():
            return binary
    except ImportError:
        pass
    found = shutil.which("rerun")
    if found is None:
        raise UsageError("replay --web: the rerun executable of rerun-sdk is missing; reinstall rerun-sdk")
    return Path(found)


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _family(host: str) -> int:
    try:
        return socket.AF_INET6 if ipaddress.ip_address(host).version == 6 else socket.AF_INET
    except ValueError:
        return socket.AF_INET


def claim_port(host: str, port: int, what: str) -> int:
    """``port`` if it is free on ``host`` (a free one when ``port`` is 0).

    Raises:
        UsageError: when the port is taken or the address cannot be bound.
    """
    if not 0 <= port <= 65535:
        raise UsageError(f"replay --web: {what} must be a port number 0..65535 (0 = any free port), got {port}")
    with socket.socket(_family(host), socket.SOCK_STREAM) as sock:
        # a port left in TIME-WAIT by a viewer that just stopped is free to listen on (the viewer's own
        # servers set SO_REUSEADDR too); on Linux this still refuses a port someone listens on
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as err:
            reason = err.strerror or str(err)
            if err.errno in (errno.EADDRINUSE, errno.EACCES) and port != 0:
                raise UsageError(f"replay --web: {what} {port} on {host} is not available ({reason}); "
                                 f"choose another with {what} N (0 = any free port)") from err
            raise UsageError(f"replay --web: cannot listen on {host!r} ({reason}); --bind takes an address "
                             "of this machine, e.g. 127.0.0.1 (default) or 0.0.0.0") from err
        return int(sock.getsockname()[1])


def _url_host(host: str) -> str:
    return f"[{host}]" if ":" in host else host


class WebViewer:
    """A running ``rerun --serve-web`` child: the web viewer and a gRPC server on ``bind``.

    Use as a context manager; leaving it stops the child.

    Args:
        bind: the address both servers listen on (127.0.0.1 by default; 0.0.0.0 or :: to share).
        web_port: the HTTP port of the web viewer (0 = any free port).
        grpc_port: the gRPC port the viewer reads the recording from (0 = any free port).
        memory_limit: how much recording the gRPC server keeps for viewers that connect late.
    """

    def __init__(self, bind: str = DEFAULT_BIND, web_port: int = DEFAULT_WEB_PORT,
                 grpc_port: int = DEFAULT_GRPC_PORT, memory_limit: str = "1GiB") -> None:
        self.bind = bind
        self.web_port = claim_port(bind, web_port, "--port")
        self.grpc_port = claim_port(bind, grpc_port, "--grpc-port")
        if self.web_port == self.grpc_port:
            raise UsageError(f"replay --web: --port and --grpc-port must differ, both are {self.web_port}")
        self.memory_limit = memory_limit
        # where this process connects, and the host name the printed URL uses
        if bind in ("0.0.0.0", "::", ""):
            self.local_host = "::1" if bind == "::" else "127.0.0.1"
            self.public_host = socket.gethostname()
        else:
            self.local_host = bind
            self.public_host = bind
        self.process: subprocess.Popen | None = None
        self._log = None

    @property
    def grpc_url(self) -> str:
        """The gRPC proxy URL this process sends the recording to."""
        return f"rerun+http://{_url_host(self.local_host)}:{self.grpc_port}/proxy"

    @property
    def url(self) -> str:
        """The URL to open in a browser."""
        host = _url_host(self.public_host)
        source = f"rerun+http://{host}:{self.grpc_port}/proxy"
        return f"http://{host}:{self.web_port}/?url={urllib.parse.quote(source, safe='')}"

    def command(self) -> list[str]:
        """The command line of the child."""
        origin = f"http://{_url_host(self.public_host)}:{self.web_port}"
        return [str(rerun_executable()), "--serve-web", "--bind", self.bind, "--port", str(self.grpc_port),
                "--web-viewer-port", str(self.web_port), "--server-memory-limit", self.memory_limit,
                "--cors-allow-origin", origin]

    def start(self, timeout_s: float = START_TIMEOUT_S) -> "WebViewer":
        """Start the child and wait until both of its ports accept connections.

        Raises:
            UsageError: when it exits or does not listen within ``timeout_s``.
        """
        self._log = tempfile.TemporaryFile()
        self.process = subprocess.Popen(self.command(), stdin=subprocess.DEVNULL, stdout=self._log,
                                        stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        waiting = {self.web_port, self.grpc_port}
        while waiting:
            if self.process.poll() is not None:
                said = self.output()
                self.stop()
                raise UsageError(f"replay --web: the rerun web viewer exited ({self.process.returncode}): {said}")
            if time.monotonic() > deadline:
                self.stop()
                raise UsageError(f"replay --web: the rerun web viewer did not listen within {timeout_s:g} s")
            for port in list(waiting):
                try:
                    with socket.create_connection((self.local_host, port), timeout=0.5):
                        waiting.discard(port)
                except OSError:
                    pass
            if waiting:
                time.sleep(0.1)
        return self

    def alive(self) -> bool:
        """True while the child runs."""
        return self.process is not None and self.process.poll() is None

    def output(self, tail: int = 400) -> str:
        """The end of what the child printed, on one line."""
        if self._log is None:
            return ""
        self._log.seek(0)
        text = self._log.read().decode(errors="replace")
        return " ".join(text.split())[-tail:]

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop the child (SIGTERM, then SIGKILL after ``timeout_s``)."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> "WebViewer":
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()
