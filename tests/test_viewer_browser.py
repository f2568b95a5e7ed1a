"""``replay --web`` in a real browser: headless Chromium loads the page and draws the arm and the series.

The test starts ``linn-bench replay RUN --web`` on free ports, opens the printed URL in headless
Chromium (Debian's ``chromium`` package; ``.ci/run`` installs it when it runs as root on Debian),
driven through the DevTools protocol over a websocket (no browser-automation package needed), and
checks from the page itself:

* the viewer loaded the recording: the page's viewer handle (``window._handle``, the Rerun web
  viewer's ``WebHandle``) hands back its recording (``save_recording()``), which holds the arm's
  geoms posed at every step and every series point of the episode;
* the 3-D view and the series panels are drawn: a screenshot of the page has the arm's link colours
  in the 3-D view and the joints' series colours in the plots.

Then it stops the server (Ctrl-C) and checks that the rerun web viewer child went with it. WebGL
runs on Chromium's software rasteriser (SwiftShader); on a loaded machine the viewer takes a minute
or more to load, hence the slow tier.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import queue
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rc

from linn_bench.sim.recording import EpisodeRecorder
from proc_tree import descendants

pytestmark = pytest.mark.slow

STEPS = 150
LOAD_TIMEOUT_S = 360.0
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
# the page's own copy of its recording, base64 (chunked: a spread of 200 kB would overflow the stack)
SAVED_RECORDING = """(() => {
  try {
    if (!window._handle) return null;
    const bytes = window._handle.save_recording();
    let text = "";
    for (let i = 0; i < bytes.length; i += 32768) text += String.fromCharCode.apply(null, bytes.subarray(i, i + 32768));
    return btoa(text);
  } catch (err) { return null; }
})()"""


def _browser() -> str:
    for name in BROWSERS:
        found = shutil.which(name)
        if found:
            return found
    pytest.skip("headless Chromium is not installed (Debian: apt-get install chromium; .ci/run installs it "
                "when it runs as root on Debian)")


class DevTools:
    """A minimal DevTools-protocol client of one page: commands, and the events seen meanwhile."""

    def __init__(self, ws) -> None:
        self.ws, self.next_id, self.events = ws, 0, []

    def call(self, method: str, **params):
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:
            message = json.loads(self.ws.recv(timeout=120))
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]
            self.events.append(message)

    def evaluate(self, expression: str):
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True)["result"].get("value")

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)


def _episode(run_dir: Path) -> np.ndarray:
    t = np.arange(STEPS) * 0.01
    q = np.stack([0.8 * np.sin(t), 0.5 * np.cos(t)], axis=1)
    with EpisodeRecorder(run_dir / "episode.mcap", {"task": "two_joint", "method": "linn", "seed": 0}) as rec:
        rec.record_rows(t, {"/joint_state": {"q": q, "qd": q}, "/reference": {"q": 0.9 * q, "qd": q, "qdd": q},
                            "/command": {"tau": 10 * q}, "/sliding": {"e": 0.1 * q, "s": q},
                            "/model": {"p_hat": q, "p": 1.1 * q, "eps": 0.1 * q}})
    return q


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _colours(image: np.ndarray, left: float, right: float) -> tuple[int, int]:
    """Blue and orange pixels (the first two joints' colours, the arm's two links) in a band of the page."""
    h, w, _ = image.shape
    part = image[int(0.1 * h):int(0.75 * h), int(left * w):int(right * w)]
    r, g, b = part[..., 0], part[..., 1], part[..., 2]
    blue = (b > r + 60) & (b > g + 25)
    orange = (r > 170) & (g > 70) & (g < 170) & (b < 110) & (r > g + 50)
    return int(blue.sum()), int(orange.sum())


def _start_replay(run_dir: Path) -> tuple[subprocess.Popen, str]:
    code = "import sys; from linn_bench.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen([sys.executable, "-c", code, "replay", str(run_dir), "--web", "--port", "0",
                             "--grpc-port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    deadline, said = time.monotonic() + 120, []
    while time.monotonic() < deadline and proc.poll() is None:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        said.append(line)
        if line.startswith("open http://"):
            return proc, line.split()[1]
    proc.kill()
    pytest.fail(f"replay --web printed no URL: {said} {proc.stderr.read()}")


def _start_browser(profile: Path) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([_browser(), "--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                             "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--remote-debugging-port=0",
                             f"--user-data-dir={profile}", "--window-size=1600,1000", "--no-first-run",
                             "--no-default-browser-check", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    while not (profile / "DevToolsActivePort").is_file():
        assert proc.poll() is None and time.monotonic() < deadline, "headless Chromium did not start"
        time.sleep(0.1)
    port = (profile / "DevToolsActivePort").read_text().split()[0]
    pages = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30))
    return proc, next(p["webSocketDebuggerUrl"] for p in pages if p["type"] == "page")


def _loaded_recording(page: DevTools, path: Path) -> dict[str, int]:
    """Wait until the page's viewer holds the whole recording; entity → logged rows of it."""
    deadline, previous = time.monotonic() + LOAD_TIMEOUT_S, None
    while time.monotonic() < deadline:
        data = page.evaluate(SAVED_RECORDING)
        if data:
            path.write_bytes(base64.b64decode(data))
            try:
                table = rc.RrdReader(path).stream().collect().reader(index="time").to_arrow_table()
            except ValueError:  # nothing received yet (no recording store)
                time.sleep(2.0)
                continue
            rows = {name.split(":")[0]: len(table.column(name)) - table.column(name).null_count
                    for name in table.column_names if ":" in name}
            if rows == previous and rows.get("/series/model/p_hat/2") == STEPS:
                return rows
            previous = rows
        time.sleep(2.0)
    pytest.fail(f"the viewer did not load the recording in {LOAD_TIMEOUT_S:g} s: {previous}")


def test_the_web_viewer_draws_the_arm_and_the_series_in_headless_chromium(tmp_path):
    browser_binary = _browser()
    websockets = pytest.importorskip("websockets.sync.client", reason="the websockets package drives the browser")
    assert Path(browser_binary).exists()
    _episode(tmp_path)
    server, url = _start_replay(tmp_path)
    children = [p for p in descendants(server.pid) if p != server.pid]
    browser = None
    try:
        browser, endpoint = _start_browser(tmp_path / "profile")
        with websockets.connect(endpoint, max_size=None, open_timeout=60) as ws:
            page = DevTools(ws)
            page.call("Page.enable")
            page.call("Runtime.enable")
            page.call("Page.navigate", url=url)
            rows = _loaded_recording(page, tmp_path / "from_the_page.rrd")
            # every step's pose of the moving links and every point of the series
            assert rows["/arm/link1_geom"] == rows["/arm/link2_geom"] == STEPS, rows
            for entity in ("/series/joint_state/q/1", "/series/joint_state/q/2", "/series/reference/q/1",
                           "/series/command/tau/2", "/series/sliding/s/1"):
                assert rows[entity] == STEPS, (entity, rows)
            deadline, drawn = time.monotonic() + LOAD_TIMEOUT_S, None
            while time.monotonic() < deadline:
                image = page.screenshot()
                drawn = {"3-D view": _colours(image, 0.0, 0.38), "series": _colours(image, 0.42, 1.0)}
                if min(drawn["3-D view"]) >= 50 and min(drawn["series"]) >= 1000:
                    break
                time.sleep(2.0)
            else:
                (tmp_path / "page.png").write_bytes(base64.b64decode(page.call("Page.captureScreenshot")["data"]))
                pytest.fail(f"the page did not draw the arm and the series (blue, orange pixels): {drawn}; "
                            f"screenshot: {tmp_path / 'page.png'}")
            with contextlib.suppress(Exception):
                page.call("Browser.close")
    finally:
        if browser is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                browser.wait(timeout=20)
            if browser.poll() is None:
                browser.kill()
                browser.wait()
        server.send_signal(signal.SIGINT)  # Ctrl-C stops the server and its child
        try:
            rc_server = server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            server.kill()
            raise
    assert rc_server == 0, server.stderr.read()
    assert children, "the rerun web viewer runs as a child of replay --web"
    deadline = time.monotonic() + 10
    while not all(_gone(c) for c in children) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert all(_gone(c) for c in children), children
