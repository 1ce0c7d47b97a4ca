"""Headless Chromium driven through the DevTools protocol (a small websocket client): loads a
page, collects its JavaScript errors and network requests, measures the time until the page
is drawn, finds the plot canvases and takes a screenshot. Used by the HTML report's browser
test and the analysis benchmark.

    with Chromium() as browser:
        page = browser.open(Path("out/report/report.html"))
        page.errors, page.requests, page.ready_s, page.canvases(), page.screenshot()

Needs Debian's ``chromium`` (``make browser``); ``available()`` says whether it is there.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-extensions",
         "--remote-debugging-address=127.0.0.1", "--remote-debugging-port=0")

#: every <canvas> of the page, shadow roots included (Bokeh draws inside them)
CANVASES_JS = """(() => {
  const out = [];
  const walk = (root) => {
    for (const el of root.querySelectorAll('*')) {
      if (el.tagName === 'CANVAS') {
        const r = el.getBoundingClientRect();
        out.push([r.x + window.scrollX, r.y + window.scrollY, r.width, r.height]);
      }
      if (el.shadowRoot) walk(el.shadowRoot);
    }
  };
  walk(document);
  return out;
})()"""
#: what each Bokeh figure of the page holds: its title, per glyph renderer the number of
#: finite y (or histogram top) values and their spread, and its text labels
PLOT_DATA_JS = """(() => {
  const out = [];
  for (const doc of Bokeh.documents) {
    for (const m of doc.all_models) {
      if (!(m.renderers && m.title !== undefined && m.x_range !== undefined)) continue;
      const glyphs = [];
      for (const r of m.renderers) {
        if (!r.data_source || !r.glyph) continue;
        const d = r.data_source.data;
        const ys = d.y || d.top || [];
        let lo = Infinity, hi = -Infinity, n = 0;
        for (const v of ys) { if (Number.isFinite(v)) { n++; lo = Math.min(lo, v); hi = Math.max(hi, v); } }
        glyphs.push({glyph: r.glyph.type || r.glyph.constructor.name, n: n, spread: n ? hi - lo : 0});
      }
      const labels = (m.center || []).filter(a => a.text !== undefined).map(a => a.text);
      out.push({title: m.title ? m.title.text : "", glyphs: glyphs, labels: labels});
    }
  }
  return out;
})()"""
#: true once BokehJS has built every document and they are idle (all views drawn)
BOKEH_IDLE_JS = ("!!(window.Bokeh && Bokeh.documents && Bokeh.documents.length > 0 "
                 "&& Bokeh.documents.every(d => d.is_idle))")


def available() -> str | None:
    """None if Chromium can run here, else the reason."""
    if not Path(CHROMIUM).is_file():
        return f"{CHROMIUM} is not installed (make browser installs Debian's chromium)"
    return None


class Page:
    """One tab: its errors (exceptions, console errors, log errors) and requests."""

    def __init__(self, browser: Chromium, session: str):
        self.browser, self.session = browser, session
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.ready_s = float("nan")

    def call(self, method: str, **params):
        return self.browser.call(method, params, self.session)

    def evaluate(self, expression: str):
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression[:60]}...: {r['exceptionDetails'].get('text')}")
        return r["result"].get("value")

    def wait_until(self, expression: str, timeout_s: float) -> float:
        """Seconds until ``expression`` is true (TimeoutError after ``timeout_s``)."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            if self.evaluate(expression):
                return time.monotonic() - t0
            time.sleep(0.05)
        raise TimeoutError(f"not true within {timeout_s:g} s: {expression}")

    def canvases(self, min_px: int = 100) -> list[tuple[int, int, int, int]]:
        """Distinct canvas rectangles (x, y, w, h, CSS px) at least ``min_px`` wide and high."""
        rects = {tuple(int(round(v)) for v in r) for r in self.evaluate(CANVASES_JS)}
        return sorted(r for r in rects if r[2] >= min_px and r[3] >= min_px)

    def plot_data(self) -> list[dict]:
        """Per Bokeh figure: title, glyphs (type, finite values, spread), labels (PLOT_DATA_JS)."""
        return self.evaluate(PLOT_DATA_JS)

    def screenshot(self) -> bytes:
        """PNG of the whole page (beyond the viewport), 1 CSS px = 1 pixel."""
        import base64

        size = self.call("Page.getLayoutMetrics")["cssContentSize"]
        r = self.call("Page.captureScreenshot", format="png", captureBeyondViewport=True,
                      clip=dict(x=0, y=0, width=size["width"], height=size["height"], scale=1))
        return base64.b64decode(r["data"])


class Chromium:
    """A headless Chromium process of its own (temporary profile), ended on ``close``."""

    def __init__(self, width: int = 1400, height: int = 1000, timeout_s: float = 60.0):
        from websockets.sync.client import connect

        self.profile = Path(tempfile.mkdtemp(prefix="dmpc_pitch_chromium_"))
        self.proc = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={self.profile}",
                                      f"--window-size={width},{height}", "about:blank"],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        port_file = self.profile / "DevToolsActivePort"
        deadline = time.monotonic() + timeout_s
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise RuntimeError("chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        port, path = port_file.read_text().split()[:2]
        self.ws = connect(f"ws://127.0.0.1:{port}{path}", max_size=None, open_timeout=timeout_s).__enter__()
        self.next_id = 0
        self.pages: dict[str, Page] = {}
        self.timeout_s = timeout_s

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self.next_id += 1
        msg = dict(id=self.next_id, method=method, params=params or {})
        if session:
            msg["sessionId"] = session
        self.ws.send(json.dumps(msg))
        deadline = time.monotonic() + self.timeout_s
        while True:
            reply = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._event(reply)

    def _event(self, ev: dict) -> None:
        page = self.pages.get(ev.get("sessionId", ""))
        if page is None:
            return
        m, p = ev.get("method"), ev.get("params", {})
        if m == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            page.errors.append(f"exception: {d.get('exception', {}).get('description') or d.get('text')}")
        elif m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            page.errors.append("console.error: " + " ".join(str(a.get("value", a.get("description", "")))
                                                            for a in p.get("args", [])))
        elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
            page.errors.append(f"log: {p['entry'].get('text')} ({p['entry'].get('url', '')})")
        elif m == "Network.requestWillBeSent":
            page.requests.append(p["request"]["url"])
        elif m == "Page.loadEventFired":
            page.loaded = True

    def open(self, path: Path | str, ready_js: str = BOKEH_IDLE_JS) -> Page:
        """Load ``path``; returns once ``ready_js`` is true (``page.ready_s``: seconds from
        the navigation until then)."""
        target = self.call("Target.createTarget", dict(url="about:blank"))["targetId"]
        session = self.call("Target.attachToTarget", dict(targetId=target, flatten=True))["sessionId"]
        page = self.pages[session] = Page(self, session)
        page.loaded = False
        for domain in ("Runtime", "Log", "Page", "Network"):
            page.call(f"{domain}.enable")
        t0 = time.monotonic()
        page.call("Page.navigate", url=Path(path).resolve().as_uri())
        page.wait_until(ready_js, self.timeout_s)
        page.ready_s = time.monotonic() - t0
        return page

    def close(self) -> None:
        try:
            if getattr(self, "ws", None) is not None:
                try:
                    self.call("Browser.close")
                except Exception:            # it may close the socket before it answers
                    pass
                self.ws.close()
        finally:
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
            shutil.rmtree(self.profile, ignore_errors=True)


def colored_pixels(png: bytes, rect: tuple[int, int, int, int], min_saturation: int = 60) -> int:
    """Pixels inside ``rect`` whose color is saturated (a line or bar, not the white background,
    the gray grid or the black text)."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    x, y, w, h = rect
    crop = img[y:y + h, x:x + w]
    sat = crop.max(axis=2) - crop.min(axis=2)
    return int(np.count_nonzero(sat >= min_saturation))
