"""Headless Chromium driven over its DevTools protocol: open the HTML report from disk, run
script in it, send real mouse events, collect console errors, take screenshots.

Used by the browser tests (tests/test_report_html.py) and ``scripts/report_screenshot.py``.
Needs the system Chromium (Debian's ``chromium``; :data:`CHROMIUM` or ``$NVSBENCH_CHROMIUM``)
and the ``websocket-client`` package (test extras). Chromium starts with every background
network feature off, so a page from disk runs with no network at all.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

CHROMIUM = os.environ.get("NVSBENCH_CHROMIUM", "/usr/bin/chromium")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-default-apps",
    "--hide-scrollbars",
    "--remote-debugging-port=0",
)


def unavailable() -> str | None:
    """Why the browser cannot run here (``None`` when it can)."""
    if not (Path(CHROMIUM).is_file() or shutil.which(CHROMIUM)):
        return f"no Chromium at {CHROMIUM} (apt-get install chromium, or set $NVSBENCH_CHROMIUM)"
    try:
        import websocket  # noqa: F401
    except ImportError:
        return "the websocket-client package is missing (pip install websocket-client)"
    return None


class Browser:
    """One headless Chromium with one page; a context manager that stops it on exit."""

    def __init__(self, width: int = 1280, height: int = 900, timeout: float = 30.0):
        import websocket

        self.timeout, self._id, self.events = timeout, 0, []
        self.profile = tempfile.mkdtemp(prefix="nvs-chromium-")
        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--user-data-dir={self.profile}", f"--window-size={width},{height}"]
            + ["about:blank"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            port = self._port()
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            self.ws = websocket.create_connection(
                pages[0]["webSocketDebuggerUrl"], timeout=timeout, suppress_origin=True
            )
            for domain in ("Page", "Runtime", "Log"):
                self.send(f"{domain}.enable")
        except BaseException:
            self.close()
            raise

    def _port(self) -> int:
        f = Path(self.profile) / "DevToolsActivePort"
        t_end = time.monotonic() + self.timeout
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"chromium exited with status {self.proc.returncode}")
            if f.exists() and f.read_text().strip():
                return int(f.read_text().split()[0])
            time.sleep(0.05)
        raise TimeoutError("chromium did not open its DevTools port")

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        shutil.rmtree(self.profile, ignore_errors=True)

    def _recv(self) -> dict:
        return json.loads(self.ws.recv())

    def send(self, method: str, **params) -> dict:
        """Call a DevTools method and return its result (events meanwhile go to ``events``)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = self._recv()
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str) -> dict:
        for k, e in enumerate(self.events):
            if e.get("method") == method:
                return self.events.pop(k)
        t_end = time.monotonic() + self.timeout
        while time.monotonic() < t_end:
            msg = self._recv()
            if msg.get("method") == method:
                return msg
            self.events.append(msg)
        raise TimeoutError(f"no {method} event")

    def open(self, path: Path) -> None:
        """Load a page from disk and wait for its load event and its script's ready flag."""
        self.send("Page.navigate", url=Path(path).resolve().as_uri())
        self.wait_event("Page.loadEventFired")
        t_end = time.monotonic() + self.timeout
        while self.evaluate("document.body && document.body.dataset.ready") != "1":
            if time.monotonic() > t_end:
                raise TimeoutError("the page's script never finished")
            time.sleep(0.05)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (an exception raises)."""
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression!r}: {r['exceptionDetails'].get('text')}")
        return r["result"].get("value")

    def wait_for(self, expression: str, timeout: float | None = None):
        """Poll a JavaScript expression until it is truthy and return its value.

        ``evaluate`` does not await promises, so a test that waits for an image or a redraw
        polls here instead of pausing for a fixed time (a busy machine is slow)."""
        t_end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            value = self.evaluate(expression)
            if value or time.monotonic() > t_end:
                return value
            time.sleep(0.05)

    def centre(self, selector: str) -> tuple[float, float]:
        """Viewport coordinates of an element's centre (scrolled into view first)."""
        box = self.evaluate(
            f"(() => {{ const e = document.querySelector({json.dumps(selector)});"
            " e.scrollIntoView({block: 'center'}); const r = e.getBoundingClientRect();"
            " return [r.left + r.width / 2, r.top + r.height / 2]; })()"
        )
        return float(box[0]), float(box[1])

    def click(self, selector: str) -> None:
        """A real left click (press and release) at the element's centre."""
        x, y = self.centre(selector)
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def hover(self, selector: str) -> None:
        x, y = self.centre(selector)
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x - 30, y=y - 30)
        self.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)

    def console_errors(self) -> list[str]:
        """Console errors, uncaught exceptions and failed loads seen so far."""
        self.evaluate("0")  # drain pending events
        out = []
        for e in self.events:
            m, p = e.get("method"), e.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description"))) for a in p["args"]))
            elif m == "Runtime.exceptionThrown":
                d = p["exceptionDetails"]
                out.append(str((d.get("exception") or {}).get("description") or d.get("text")))
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(f"{p['entry'].get('text')} {p['entry'].get('url', '')}".strip())
        return out

    def screenshot(self, path: Path, selector: str | None = None, full: bool = False) -> Path:
        """A PNG of the viewport, of one element (``selector``) or of the whole page."""
        params: dict = {"format": "png"}
        if selector or full:
            box = self.evaluate(
                "(() => { const e = "
                + (f"document.querySelector({json.dumps(selector)})" if selector else "null")
                + "; const d = document.documentElement;"
                " if (!e) return [0, 0, d.scrollWidth, d.scrollHeight];"
                " const r = e.getBoundingClientRect();"
                " return [r.left + scrollX, r.top + scrollY, r.width, r.height]; })()"
            )
            params["clip"] = dict(zip(("x", "y", "width", "height"), box, strict=True)) | {
                "scale": 1
            }
            params["captureBeyondViewport"] = True
        data = self.send("Page.captureScreenshot", **params)["data"]
        Path(path).write_bytes(base64.b64decode(data))
        return Path(path)
