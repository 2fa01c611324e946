"""Headless Chromium for the view's tests, driven over the Chrome DevTools Protocol (a websocket).

Debian's ``chromium`` (``.ci/run`` installs it): started with a fresh profile, no network of its own, software
WebGL (SwiftShader: there is no GPU), the DevTools endpoint on a port the kernel picks (chromium writes it to
DevToolsActivePort in the profile). :class:`Browser` opens a page, evaluates JavaScript in it
(``window.trisitlView`` is the page's
state) and takes screenshots. Every wait has a timeout.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-dev-shm-usage",
    "--mute-audio",
    "--remote-debugging-port=0",
    "--remote-allow-origins=*",
]


# The docs' screenshots (TRISITL_VIEW_SCREENSHOTS=DIR) at a desktop's size; otherwise a smaller window: WebGL
# runs in software here, and a frame of 800 x 500 costs the 2-core machine 2.6 times less than 1280 x 800
SIZE = (1280, 800) if os.environ.get("TRISITL_VIEW_SCREENSHOTS") else (800, 500)


class BrowserError(RuntimeError):
    pass


class Browser:
    """One headless Chromium with one page at ``url``."""

    def __init__(self, url: str, timeout: float = 60.0):
        if CHROMIUM is None:
            raise BrowserError("no chromium on PATH")
        # a renderer still writing its profile as the browser closes must not fail the test that used it
        self.profile = tempfile.TemporaryDirectory(prefix="trisitl-chromium-", ignore_cleanup_errors=True)
        self._log = open(Path(self.profile.name) / "chromium.log", "wb")  # never a pipe nobody drains
        self.proc = subprocess.Popen(
            [CHROMIUM, *FLAGS, f"--window-size={SIZE[0]},{SIZE[1]}", f"--user-data-dir={self.profile.name}", url],
            stdout=subprocess.DEVNULL,
            stderr=self._log,
            start_new_session=True,
        )
        self._id = 0
        self.ws = None
        self._sockets = contextlib.ExitStack()  # the DevTools websocket, closed with the browser
        try:
            port = self._devtools_port(timeout)
            self.ws = self._page_socket(port, timeout)
        except BaseException:
            self.close()
            raise

    def _devtools_port(self, timeout: float) -> int:
        """The port chromium writes to DevToolsActivePort in its profile (first line) once it listens."""
        active = Path(self.profile.name) / "DevToolsActivePort"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise BrowserError(f"chromium exited with code {self.proc.returncode}: {self.log_tail()}")
            try:
                first = active.read_text().split("\n", 1)[0].strip()
            except OSError:
                first = ""
            if first.isdigit():
                return int(first)
            time.sleep(0.1)
        raise BrowserError(f"chromium did not open its DevTools port in {timeout} s: {self.log_tail()}")

    def log_tail(self, n: int = 2000) -> str:
        try:
            return (Path(self.profile.name) / "chromium.log").read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def _page_socket(self, port: int, timeout: float):
        from websockets.sync.client import connect

        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return self._sockets.enter_context(
                    connect(pages[0]["webSocketDebuggerUrl"], max_size=2**26, open_timeout=timeout)
                )
            time.sleep(0.2)
        raise BrowserError("no page target")

    def call(self, method: str, timeout: float = 30.0, **params) -> dict:
        self._id += 1
        me = self._id
        self.ws.send(json.dumps({"id": me, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise BrowserError(f"{method}: no answer in {timeout} s")
            msg = json.loads(self.ws.recv(timeout=left))
            if msg.get("id") == me:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def evaluate(self, expression: str, timeout: float = 30.0):
        """The value of a JavaScript expression in the page (JSON-able)."""
        r = self.call("Runtime.evaluate", timeout, expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise BrowserError(f"{expression}: {r['exceptionDetails'].get('text')} {r['exceptionDetails']}")
        return r["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 60.0, what: str = ""):
        """Evaluate until the expression is truthy; its value."""
        end = time.monotonic() + timeout
        value = None
        while time.monotonic() < end:
            try:
                value = self.evaluate(expression)
            except BrowserError as exc:  # the page between documents (loading): no context to evaluate in yet
                if "execution context" not in str(exc):
                    raise
                value = None
            if value:
                return value
            time.sleep(0.1)
        raise BrowserError(f"timed out after {timeout} s waiting for {what or expression} (last {value!r})")

    def wait_connected(self, timeout: float = 60.0) -> None:
        """Until the view's page has loaded and its WebSocket is open (``window.trisitlView.connected``)."""
        self.wait_for("window.trisitlView && window.trisitlView.connected", timeout, "the page's WebSocket")

    def screenshot(self, path: Path) -> bytes:
        data = base64.b64decode(self.call("Page.captureScreenshot", 60.0, format="png")["data"])
        Path(path).write_bytes(data)
        return data

    def close(self) -> None:
        try:
            self._sockets.close()
        except Exception:
            pass
        self.ws = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        try:  # its renderer and GPU processes, in the session it started
            os.killpg(self.proc.pid, signal.SIGKILL)
        except OSError:
            pass
        self._log.close()
        self.profile.cleanup()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def wait_http(url: str, timeout: float = 60.0, alive=None) -> None:
    """Until ``url`` answers 200 (a viewer started in the background has its port); ``alive()`` False: give up."""
    end = time.monotonic() + timeout
    last = None
    while time.monotonic() < end:
        if alive is not None and not alive():
            raise BrowserError(f"{url}: the process serving it exited")
        try:
            with urllib.request.urlopen(url, timeout=5) as r:
                if r.status == 200:
                    return
        except OSError as exc:
            last = exc
        time.sleep(0.2)
    raise BrowserError(f"{url} did not answer in {timeout} s ({last})")


def png_is_blank(data: bytes) -> bool:
    """True when a PNG has (almost) a single colour: nothing was drawn."""
    import io

    from matplotlib import image

    img = image.imread(io.BytesIO(data), format="png")
    flat = img.reshape(-1, img.shape[-1])[:, :3]
    return float(flat.std(axis=0).max()) < 0.01
