"""The comparison's interactive page, rendered in a real browser (Debian's headless Chromium).

Chromium is driven over the DevTools protocol: the page is loaded from disk with the network
watched, the console and uncaught exceptions collected, the plots' sizes read from the DOM, and
a screenshot of a 3D cloud view checked for the coloured points that WebGL drew.
"""

from __future__ import annotations

import io
import json
import re
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("plotly")
pytest.importorskip("markdown")
websocket = pytest.importorskip("websocket")

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
SHOT_DIR_ENV = "LIDAR_PITCH_SHOT_DIR"  # keep the screenshots there (to look at them)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A real (small) comparison: two fixed sweeps, two scenarios, one seed, 2 s episodes."""
    from evaluate import main

    out = tmp_path_factory.mktemp("compare") / "report"
    assert main(["compare", "--policies", "fixed-12,fixed-24", "--scenarios", "paper-3ms,multi-target", "--seeds",
                 "1000", "--episode-seconds", "2", "--workers", "1", "--cloud-scenario", "multi-target",
                 "--out", str(out)]) == 0
    return out


def test_page_is_self_contained_and_small(report):
    page = (report / "report.html").read_text(encoding="utf-8")
    md = (report / "report.md").read_text()
    size_mb = len(page.encode()) / 1e6
    assert size_mb < 8, size_mb  # plotly.js is 4.8 MB of it
    assert not re.search(r"""<script[^>]+src=|<link[^>]+href=["']https?:|src=["']https?://""", page)
    assert "scores.png" not in page and "clouds/fixed-12.png" not in page  # replaced or embedded, not linked
    for heading in re.findall(r"^### (.+)$", md, flags=re.M):  # the report's tables and sections are all there
        assert f"<h3>{heading}</h3>" in page
    assert page.count("<table>") == len(re.findall(r"^\|(?:---\|)+$", md, flags=re.M)) > 0
    assert 'id="cloud-fixed-12"' in page and 'id="cloud-fixed-24"' in page


class _DevTools:
    """A minimal Chrome DevTools protocol client over one page's websocket."""

    def __init__(self, ws_url: str) -> None:
        self.ws = websocket.create_connection(ws_url, timeout=120, suppress_origin=True)
        self._id = 0
        self.events: list[dict] = []

    def call(self, method: str, **params):
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout_s: float) -> None:
        deadline = time.time() + timeout_s
        while time.time() < deadline:
            if any(e.get("method") == method for e in self.events):
                return
            self.events.append(json.loads(self.ws.recv()))
        raise TimeoutError(method)

    def evaluate(self, expression: str):
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(result["exceptionDetails"])
        return result["result"].get("value")


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if CHROMIUM is None:
        pytest.skip("no chromium (Debian: apt-get install chromium; .ci/run installs it)")
    profile = tmp_path_factory.mktemp("chromium")
    log = profile / "stderr.txt"
    with log.open("w") as err:
        proc = subprocess.Popen([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                                 "--enable-unsafe-swiftshader", "--remote-debugging-port=0",
                                 "--remote-allow-origins=*", f"--user-data-dir={profile / 'profile'}",
                                 "--window-size=1280,900", "--hide-scrollbars", "--no-first-run",
                                 "--no-default-browser-check", "about:blank"],
                                stdout=subprocess.DEVNULL, stderr=err)
    try:
        port = None
        deadline = time.time() + 60
        while port is None and time.time() < deadline and proc.poll() is None:
            m = re.search(r"DevTools listening on ws://[^:]+:(\d+)/", log.read_text(errors="replace"))
            port = int(m.group(1)) if m else time.sleep(0.2)
        assert port is not None, log.read_text(errors="replace")[-2000:]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=30) as resp:
            pages = [t for t in json.load(resp) if t["type"] == "page"]
        tools = _DevTools(pages[0]["webSocketDebuggerUrl"])
        yield tools
        tools.ws.close()
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()


_PLOTS = """(() => [...document.querySelectorAll('.js-plotly-plot')].map(d => {
  const r = d.getBoundingClientRect();
  return {id: d.id, ready: !!d._fullLayout, x: r.left + window.scrollX, y: r.top + window.scrollY,
          w: r.width, h: r.height,
          gl: [...d.querySelectorAll('canvas')].filter(c => c.getContext && c.width > 0)
               .map(c => ({w: c.getBoundingClientRect().width, h: c.getBoundingClientRect().height,
                           bw: c.width, bh: c.height})),
          svg: [...d.querySelectorAll('svg.main-svg')].map(s => s.getBoundingClientRect().height)};
}))()"""


def _shot(tools: _DevTools, clip: dict, name: str, keep: Path | None):
    from PIL import Image

    data = tools.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                      clip={**clip, "scale": 1})["data"]
    import base64

    raw = base64.b64decode(data)
    if keep is not None:
        keep.mkdir(parents=True, exist_ok=True)
        (keep / name).write_bytes(raw)
    return np.asarray(Image.open(io.BytesIO(raw)).convert("RGB")).astype(int)


def test_page_renders_in_chromium(report, browser, tmp_path):
    import os

    tools = browser
    keep = Path(os.environ[SHOT_DIR_ENV]) if os.environ.get(SHOT_DIR_ENV) else tmp_path
    for domain in ("Runtime", "Log", "Page", "Network"):
        tools.call(f"{domain}.enable")
    tools.call("Page.navigate", url=(report / "report.html").resolve().as_uri())
    tools.wait_event("Page.loadEventFired", 120)
    deadline = time.time() + 120
    plots = []
    while time.time() < deadline:
        plots = tools.evaluate(_PLOTS)
        if plots and all(p["ready"] for p in plots):
            break
        time.sleep(0.5)
    time.sleep(2.0)  # WebGL draws after the layout
    plots = tools.evaluate(_PLOTS)
    summary = json.loads((report / "summary.json").read_text())
    n_keys = len(next(iter(next(iter(summary["scores"].values())).values())))
    clouds = [p for p in plots if p["id"].startswith("cloud3d-")]
    scores = [p for p in plots if p["id"].startswith("score-")]
    assert len(scores) == n_keys and len(clouds) == 2, [p["id"] for p in plots]
    for p in scores:  # bar charts: SVG of the height asked for, across the page
        assert p["ready"] and p["svg"] and p["svg"][0] == pytest.approx(380, abs=2) and p["w"] > 900
    for p in clouds:  # 3D views: a WebGL canvas filling the plot, with a real backing store
        assert p["ready"] and p["h"] == pytest.approx(620, abs=2), p
        gl = max(p["gl"], key=lambda c: c["w"] * c["h"])
        assert gl["w"] >= 0.9 * p["w"] and gl["h"] >= 500 and gl["bw"] >= gl["w"] and gl["bh"] >= gl["h"], p
    # the screenshot of a 3D view holds the points WebGL drew: many coloured (Viridis) pixels in the scene
    cloud = clouds[0]
    img = _shot(tools, {"x": cloud["x"], "y": cloud["y"], "width": cloud["w"], "height": cloud["h"]},
                "cloud3d.png", keep)
    scene = img[60:-60, : int(img.shape[1] * 0.85)]  # without the title, legend and colour bar
    saturation = scene.max(axis=2) - scene.min(axis=2)
    coloured = int((saturation > 60).sum())
    assert coloured > 2000, coloured
    assert len({tuple(c) for c in scene[saturation > 60][::7].tolist()}) > 50  # a colour scale, not one fill
    top = _shot(tools, {"x": 0, "y": 0, "width": 1280, "height": 900}, "top.png", keep)
    assert (top.min(axis=2) < 128).mean() > 0.01  # the text and tables, not a blank page
    # nothing went wrong: no exception, no console error or plotly warning, no request off the disk
    problems = []
    for e in tools.events:
        method, params = e.get("method"), e.get("params", {})
        if method == "Runtime.exceptionThrown":
            problems.append(params["exceptionDetails"].get("text"))
        elif method == "Runtime.consoleAPICalled":
            text = " ".join(str(a.get("value", a.get("description", ""))) for a in params.get("args", []))
            if params.get("type") in ("error", "assert") or text.startswith("WARN"):
                problems.append(f"console.{params.get('type')}: {text}")
        elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
            problems.append(f"log: {params['entry'].get('text')}")
        elif method == "Network.requestWillBeSent":
            url = params["request"]["url"]
            if not url.startswith(("file:", "data:", "about:", "blob:")):
                problems.append(f"network: {url}")
    assert not problems, problems
