"""``replay --web`` listens on the loopback address only by default, prints its URL and stops cleanly."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from linn_bench.core.errors import UsageError
from linn_bench.sim.recording import EpisodeRecorder
from linn_bench.viewer.webviewer import claim_port, is_loopback
from proc_tree import descendants

LISTEN = "0A"  # TCP state LISTEN in /proc/net/tcp


def _episode(run_dir: Path) -> Path:
    t = np.arange(50) * 0.01
    with EpisodeRecorder(run_dir / "episode.mcap", {"task": "two_joint", "method": "linn", "seed": 0}) as rec:
        for k in range(50):
            rec.record("/joint_state", t[k], {"q": np.sin(t[k]) * np.ones(2), "qd": np.ones(2)})
    return run_dir


def _decode(address: str) -> tuple[str, int]:
    """``0100007F:2382`` → ("127.0.0.1", 9090); IPv6 addresses in /proc/net/tcp6 as 32 hex digits."""
    host, port = address.split(":")
    raw = bytes.fromhex(host)
    if len(raw) == 4:
        return ".".join(str(b) for b in raw[::-1]), int(port, 16)
    words = [raw[i:i + 4][::-1] for i in range(0, 16, 4)]
    import ipaddress

    return str(ipaddress.IPv6Address(b"".join(words))), int(port, 16)


def listening(pid: int) -> list[tuple[str, int]]:
    """Every (address, port) that process ``pid`` listens on over TCP."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            inodes.add(link[8:-1])
    out = []
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == LISTEN and fields[9] in inodes:
                out.append(_decode(fields[1]))
    return out


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
def test_web_listens_on_loopback_only(tmp_path: Path) -> None:
    run_dir = _episode(tmp_path)
    code = "import sys; from linn_bench.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "replay", str(run_dir), "--web", "--port", "0",
                             "--grpc-port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
        url, deadline, said = None, time.monotonic() + 120, []
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                line = lines.get(timeout=1.0)
            except queue.Empty:
                continue
            said.append(line)
            if line.startswith("open http://"):
                url = line.split()[1]
        assert url is not None, f"no URL printed: {said} {proc.stderr.read() if proc.poll() is not None else ''}"
        assert url.startswith("http://127.0.0.1:")
        sockets = [s for pid in descendants(proc.pid) for s in listening(pid)]
        web_port = int(url.split(":")[2].split("/")[0])
        assert web_port in {port for _, port in sockets}
        assert len(sockets) >= 2, sockets  # the web viewer and its gRPC server
        assert all(is_loopback(host) for host, _ in sockets), sockets
        with urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=30) as response:
            assert response.status == 200 and b"<html" in response.read(4096).lower()
        children = [p for p in descendants(proc.pid) if p != proc.pid]
    finally:
        proc.send_signal(signal.SIGINT)  # Ctrl-C
        try:
            rc = proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            raise
    assert rc == 0
    time.sleep(0.5)
    for child in children:  # the rerun web viewer went with it
        assert not Path(f"/proc/{child}").exists() or "Z" in Path(f"/proc/{child}/stat").read_text().split()[2]


def test_ports_are_checked() -> None:
    port = claim_port("127.0.0.1", 0, "--port")
    assert 0 < port < 65536
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        with pytest.raises(UsageError, match="is not available"):
            claim_port("127.0.0.1", taken.getsockname()[1], "--port")
    with pytest.raises(UsageError, match="--bind takes an address"):
        claim_port("nonsense.invalid", 9090, "--port")
    with pytest.raises(UsageError, match="0..65535"):
        claim_port("127.0.0.1", 70000, "--port")
