"""A headless Chromium for the tests, driven through chromedriver's WebDriver HTTP API.

Standard library only (urllib): no selenium. Debian's ``chromium`` and
``chromium-driver`` packages provide the two programs (``.ci/run`` installs them);
:func:`find_browser` says why when they are absent, for ``pytest.skip``.

WebGL without a GPU runs on SwiftShader (``--use-angle=swiftshader``).

    python tests/browser.py pva-demo/report.html docs/report.png --size 1000x1500 --width 880

writes a screenshot of a page (how ``docs/report.png`` was made).
"""
from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

BROWSERS = ("/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome")
DRIVERS = ("/usr/bin/chromedriver", "/usr/lib/chromium/chromedriver")

# Headless, software WebGL, and nothing that reaches for the network (on a closed
# network Chromium's background connections otherwise fail and stall the start).
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
    "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--disable-dev-shm-usage", "--hide-scrollbars", "--force-device-scale-factor=1",
]


def find_browser() -> tuple[str, str] | str:
    """(chromium, chromedriver), or the reason they cannot be used."""
    browser = next((b for b in BROWSERS if os.access(b, os.X_OK)), None) or shutil.which("chromium")
    driver = next((d for d in DRIVERS if os.access(d, os.X_OK)), None) or shutil.which("chromedriver")
    if browser is None or driver is None:
        missing = " and ".join(n for n, p in (("chromium", browser), ("chromedriver", driver)) if p is None)
        return f"needs {missing} (Debian: apt-get install chromium chromium-driver; .ci/run installs them)"
    return browser, driver


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Browser:
    """One chromedriver and one browser session; use as a context manager."""

    def __init__(self, size: tuple[int, int] = (1280, 1400), timeout: float = 60.0):
        found = find_browser()
        if isinstance(found, str):
            raise RuntimeError(found)
        self.binary, driver = found
        self.size = size
        self.timeout = timeout
        self.port = _free_port()
        self.profile = tempfile.mkdtemp(prefix="pva-chromium-")
        self.driver_log = open(os.path.join(self.profile, "chromedriver.log"), "wb")
        self.proc = subprocess.Popen([driver, f"--port={self.port}"], stdout=self.driver_log, stderr=subprocess.STDOUT)
        self.session: str | None = None
        try:
            self._wait_ready()
            caps = {
                "browserName": "chrome",
                "goog:chromeOptions": {
                    "binary": self.binary,
                    "args": [*FLAGS, f"--user-data-dir={self.profile}/profile", f"--window-size={size[0]},{size[1]}"],
                },
                "goog:loggingPrefs": {"browser": "ALL"},
            }
            value = self._call("POST", "/session", {"capabilities": {"alwaysMatch": caps}})
            self.session = value["sessionId"]
        except BaseException:
            self.close()
            raise

    def _wait_ready(self) -> None:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"chromedriver exited with status {self.proc.returncode}")
            with contextlib.suppress(OSError, ValueError):
                if self._call("GET", "/status").get("ready"):
                    return
            time.sleep(0.1)
        raise RuntimeError("chromedriver did not start in 20 s")

    def _call(self, method: str, path: str, body: Any = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(f"http://127.0.0.1:{self.port}{path}", data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=self.timeout) as r:
                return json.loads(r.read() or b"{}").get("value")
        except urllib.error.HTTPError as e:
            detail = e.read().decode(errors="replace")[:2000]
            raise RuntimeError(f"WebDriver {method} {path}: HTTP {e.code}: {detail}") from None

    def _session_call(self, method: str, path: str, body: Any = None) -> Any:
        return self._call(method, f"/session/{self.session}{path}", body)

    def open(self, path: str | os.PathLike) -> None:
        self._session_call("POST", "/url", {"url": Path(path).resolve().as_uri()})

    def run(self, script: str, *args: Any) -> Any:
        """The value of a JavaScript function body (``return ...``) run in the page."""
        return self._session_call("POST", "/execute/sync", {"script": script, "args": list(args)})

    def wait_for(self, script: str, timeout: float = 60.0, what: str = "the condition") -> Any:
        """Poll ``script`` until it returns something truthy; that value."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.run(script)
            if value:
                return value
            if time.monotonic() > deadline:
                raise TimeoutError(f"waited {timeout:g} s for {what}")
            time.sleep(0.2)

    def screenshot(self) -> bytes:
        """The viewport as PNG bytes."""
        return base64.b64decode(self._session_call("GET", "/screenshot"))

    def console(self) -> list[dict]:
        """The browser console since the last call: entries with ``level`` and ``message``."""
        return self._session_call("POST", "/se/log", {"type": "browser"}) or []

    def close(self) -> None:
        if self.session is not None:
            with contextlib.suppress(Exception):
                self._session_call("DELETE", "")
            self.session = None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.driver_log.close()
        shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@contextlib.contextmanager
def browser(size: tuple[int, int] = (1280, 1400)) -> Iterator[Browser]:
    b = Browser(size)
    try:
        yield b
    finally:
        b.close()


@dataclass
class PageLook:
    """What a report page looked like in the browser."""

    screenshot: np.ndarray  # BGR, the viewport
    cloud_rect: tuple[int, int, int, int]  # x, y, w, h of the 3D view in the screenshot
    images: list[dict]  # every <img>: complete, naturalWidth, alt
    console: list[dict]  # browser console entries (level, message)
    errors: str  # uncaught errors the page's own hook saw
    resources: list[str]  # every URL the page loaded besides itself


def look_at_report(page: str | os.PathLike, size: tuple[int, int] = (1200, 1000), timeout: float = 120.0) -> PageLook:
    """Open a report page, wait until its 3D view is drawn, and take it all in."""
    import cv2

    with browser(size) as b:
        b.open(page)
        b.wait_for("return document.body && document.body.dataset.cloud === 'drawn'", timeout, "the 3D view to be drawn")
        time.sleep(0.5)
        png = b.screenshot()
        rect = b.run("const r = document.getElementById('cloud').getBoundingClientRect();"
                     "return [r.left, r.top, r.width, r.height].map(Math.round);")
        images = b.run("return Array.from(document.images).map(i => ({complete: i.complete, naturalWidth: i.naturalWidth, alt: i.alt}));")
        errors = b.run("return document.body.dataset.errors || '';")
        resources = b.run("return performance.getEntriesByType('resource').map(e => e.name);")
        console = b.console()
    shot = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    return PageLook(shot, tuple(rect), images, console, errors, resources)


def cloud_pixels(look: PageLook, background: str, colors: np.ndarray, tolerance: float = 24.0) -> tuple[int, int]:
    """(pixels of the 3D view that are not background, those of them within ``tolerance``
    (RGB distance) of some point's colour)."""
    from scipy.spatial import cKDTree

    x, y, w, h = look.cloud_rect
    area = look.screenshot[max(y, 0):y + h, max(x, 0):x + w, ::-1].reshape(-1, 3).astype(np.float64)  # RGB
    bg = np.array([int(background[i:i + 2], 16) for i in (1, 3, 5)], dtype=np.float64)
    drawn = area[np.abs(area - bg).max(axis=1) > 12]
    if not len(drawn):
        return 0, 0
    palette = np.unique(np.asarray(colors, dtype=np.uint8), axis=0).astype(np.float64)
    dist, _ = cKDTree(palette).query(drawn)
    return int(len(drawn)), int(np.count_nonzero(dist <= tolerance))


def assert_report_works_in_browser(page, ply, views: int) -> None:
    """The browser tests' checks on one report page; ``views``: reconstructed views in it."""
    from pvamvs.core.ply import read_ply
    from pvamvs.pipeline.report import FRUSTUM_COLOR, SCENE_BG

    look = look_at_report(page)
    severe = [e for e in look.console if e.get("level") == "SEVERE"]
    assert severe == [], severe
    assert look.errors == ""
    # Self-contained: nothing but data: URIs was loaded.
    assert [r for r in look.resources if not r.startswith("data:")] == []
    # photo, depth and confidence per view, all decoded
    assert len(look.images) == 3 * views, look.images
    assert all(i["complete"] and i["naturalWidth"] > 0 for i in look.images), [i for i in look.images if not i["naturalWidth"]]
    _, colors = read_ply(ply)
    drawn, matching = cloud_pixels(look, SCENE_BG, colors)
    assert drawn > 2000, f"only {drawn} pixels of the 3D view differ from the background"
    assert matching > 0.5 * drawn, f"{matching} of {drawn} drawn pixels have the colour of some point"
    _, frusta = cloud_pixels(look, SCENE_BG, np.array([[int(FRUSTUM_COLOR[i:i + 2], 16) for i in (1, 3, 5)]]), tolerance=40)
    assert frusta > 50, "no camera frustum drawn"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="Screenshot of a pva report page in headless Chromium.")
    p.add_argument("page")
    p.add_argument("png")
    p.add_argument("--size", default="1100x1400", help="window WxH (default 1100x1400)")
    p.add_argument("--width", type=int, help="scale the screenshot to this width")
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.size.split("x"))
    with browser((w, h)) as b:
        b.open(args.page)
        b.wait_for("return document.body && document.body.dataset.cloud === 'drawn'", what="the 3D view")
        time.sleep(1.0)
        png = b.screenshot()
    if args.width:
        import cv2

        shot = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        h, w = shot.shape[:2]
        shot = cv2.resize(shot, (args.width, int(round(h * args.width / w))), interpolation=cv2.INTER_AREA)
        png = cv2.imencode(".png", shot, [cv2.IMWRITE_PNG_COMPRESSION, 9])[1].tobytes()
    Path(args.png).write_bytes(png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
