"""Look at the report and a recording as a reader would: headless Chromium over the DevTools protocol.

:func:`check_report` opens ``report.html`` at a given window size, waits for
Snakemake's report app to render, measures where the first heading of the
workflow description sits and saves a screenshot. :func:`check_recording`
serves one ``.rrd`` with rerun's web viewer (the ``rerun`` binary of the
rerun-sdk package, ``--serve-web --bind 127.0.0.1`` on free ports, stopped by
its own PID), opens it, waits until the 3-D scene has been drawn, counts the
pixels of the scene view that differ from its background and saves a
screenshot.

Chromium is Debian's ``chromium`` (or ``$VICDMP_CHROMIUM``), driven directly
over the Chrome DevTools Protocol with the ``websockets`` client (dev extra):
no browser download, no Playwright. Run it from the repository root::

    python -m vicdmp.report.browser --report reports/report.html --recording reports/recordings/e2_left_trial0.rrd

Screenshots go to ``reports/screenshots/`` (``--out``).
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import itertools
import json
import logging
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from vicdmp.errors import InputError

__all__ = ["find_chromium", "rerun_binary", "Browser", "check_report", "check_recording", "main"]

log = logging.getLogger(__name__)

#: Headless flags that work in a container without a GPU or network.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio",
    # Software WebGL (SwiftShader) for rerun's web viewer.
    "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--enable-webgl", "--ignore-gpu-blocklist",
)


def find_chromium() -> str | None:
    """Path of a Chromium executable: ``$VICDMP_CHROMIUM``, else ``chromium`` / ``chromium-browser`` on PATH."""
    env = os.environ.get("VICDMP_CHROMIUM")
    if env:
        return env if Path(env).exists() else None
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def rerun_binary() -> Path:
    """The ``rerun`` viewer binary shipped inside the rerun-sdk package (``rerun_cli/rerun``)."""
    import rerun_cli

    path = Path(rerun_cli.__file__).parent / "rerun"
    if not path.exists():
        raise InputError(f"{path}: expected the rerun binary of the rerun-sdk package, not found")
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_for(predicate, timeout: float, interval: float = 0.2, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)


class Browser:
    """A headless Chromium with one page, driven over the DevTools protocol (a context manager).

    Parameters
    ----------
    executable : str, optional
        Chromium; default :func:`find_chromium`.
    width, height : int
        Window size in CSS px.
    """

    def __init__(self, executable: str | None = None, width: int = 1600, height: int = 1000) -> None:
        self.executable = executable or find_chromium()
        if self.executable is None:
            raise InputError("chromium: expected Debian's chromium on PATH (apt-get install chromium) or "
                             "$VICDMP_CHROMIUM, found none")
        self.width, self.height = int(width), int(height)
        self._ids = itertools.count(1)
        self._proc: subprocess.Popen | None = None
        self._ws = None
        self._profile: tempfile.TemporaryDirectory | None = None

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "Browser":
        from websockets.sync.client import connect

        self._stack = contextlib.ExitStack()
        self._profile = tempfile.TemporaryDirectory(prefix="vicdmp-chromium-")
        args = [self.executable, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile.name}",
                "--remote-debugging-port=0", "--remote-debugging-address=127.0.0.1",
                f"--window-size={self.width},{self.height}", "about:blank"]
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self._profile.name) / "DevToolsActivePort"
        try:
            _wait_for(lambda: port_file.exists() and port_file.read_text().strip(), 30.0, what="Chromium's DevTools port")
            port = int(port_file.read_text().split()[0])
            targets = _wait_for(lambda: [t for t in self._json(port, "list") if t.get("type") == "page"], 10.0,
                                what="a page target")
            self._ws = self._stack.enter_context(connect(targets[0]["webSocketDebuggerUrl"], max_size=2**28,
                                                         open_timeout=10))
            self.send("Page.enable")
            self.send("Runtime.enable")
            self.set_size(self.width, self.height)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self._ws is not None:
            with contextlib.suppress(Exception):
                self._stack.close()
            self._ws = None
        if self._proc is not None:
            _stop(self._proc)
            self._proc = None
        if self._profile is not None:
            with contextlib.suppress(Exception):
                self._profile.cleanup()
            self._profile = None

    @staticmethod
    def _json(port: int, what: str) -> list[dict]:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/{what}", timeout=2) as r:
                return json.loads(r.read())
        except OSError:
            return []

    # ------------------------------------------------------------------ protocol
    def send(self, method: str, params: dict | None = None, timeout: float = 60.0) -> dict:
        """Call a DevTools method and return its result (events that arrive meanwhile are dropped)."""
        msg_id = next(self._ids)
        self._ws.send(json.dumps({"id": msg_id, "method": method, "params": params or {}}))
        deadline = time.monotonic() + timeout
        while True:
            raw = self._ws.recv(timeout=max(deadline - time.monotonic(), 0.01))
            msg = json.loads(raw)
            if msg.get("id") == msg_id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited)."""
        res = self.send("Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True})
        if "exceptionDetails" in res:
            raise RuntimeError(f"javascript: {res['exceptionDetails'].get('text')}: {expression[:80]}")
        return res.get("result", {}).get("value")

    def set_size(self, width: int, height: int) -> None:
        self.width, self.height = int(width), int(height)
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": self.width, "height": self.height, "deviceScaleFactor": 1, "mobile": False})

    def goto(self, url: str, timeout: float = 60.0) -> None:
        """Navigate and wait until the document has loaded."""
        self.send("Page.navigate", {"url": url})
        _wait_for(lambda: self.evaluate("document.readyState") == "complete", timeout, what=f"{url} to load")

    def screenshot(self, path: str | os.PathLike) -> np.ndarray:
        """Save a PNG of the viewport and return its pixels (height, width, 3) uint8."""
        from PIL import Image

        data = base64.b64decode(self.send("Page.captureScreenshot", {"format": "png"})["data"])
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))


def _stop(proc: subprocess.Popen, timeout: float = 10.0) -> None:
    """Stop a process we started, by its own PID: terminate, then kill."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout)


# ---------------------------------------------------------------------- the report
_FIRST_HEADING_JS = """
(() => {
  const h = document.querySelector('.prose h1, .prose h2') || document.querySelector('main h1, h1, h2');
  if (!h || !h.textContent.trim()) return null;
  const r = h.getBoundingClientRect();
  return {text: h.textContent.trim(), top: r.top, bottom: r.bottom, left: r.left,
          scroll_top: (document.scrollingElement || document.documentElement).scrollTop,
          viewport: window.innerHeight};
})()
"""


def check_report(report: str | os.PathLike, out_dir: str | os.PathLike, heights=(1000, 1400), width: int = 1400,
                 browser: Browser | None = None, timeout: float = 60.0) -> dict[int, dict]:
    """Open ``report`` at each window height; where is the first heading, and a screenshot of each.

    Returns
    -------
    dict
        height (px) -> ``{"text", "top", "bottom", "viewport", "screenshot"}`` of the
        first heading (top/bottom in CSS px from the viewport's top edge).
    """
    report = Path(report).resolve()
    if not report.is_file():
        raise InputError(f"{report}: expected the report (snakemake --report), not found")
    out: dict[int, dict] = {}
    with contextlib.ExitStack() as stack:
        b = browser or stack.enter_context(Browser(width=width, height=max(heights)))
        for h in heights:
            b.set_size(width, h)
            b.goto(report.as_uri(), timeout)
            info = _wait_for(lambda: b.evaluate(_FIRST_HEADING_JS), timeout, what="the report's first heading")
            time.sleep(0.5)  # let the layout settle after the app rendered
            info = b.evaluate(_FIRST_HEADING_JS)
            shot = Path(out_dir) / f"report_{width}x{h}.png"
            b.screenshot(shot)
            info["screenshot"] = str(shot)
            out[int(h)] = info
            log.info("report at %dx%d: first heading %r at top=%.0f px", width, h, info["text"], info["top"])
    return out


# ---------------------------------------------------------------------- a recording
@contextlib.contextmanager
def serve_recording(rrd: str | os.PathLike, timeout: float = 60.0) -> Iterator[str]:
    """Serve ``rrd`` with rerun's web viewer on free local ports; yield the viewer URL; stop it by its PID."""
    rrd = Path(rrd).resolve()
    if not rrd.is_file():
        raise InputError(f"{rrd}: expected a rerun recording (.rrd), not found")
    web, grpc = _free_port(), _free_port()
    env = dict(os.environ, RERUN_ANALYTICS="false")
    proc = subprocess.Popen([str(rerun_binary()), "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web),
                             "--port", str(grpc), "--hide-welcome-screen", str(rrd)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        def up() -> bool:
            if proc.poll() is not None:
                raise RuntimeError(f"rerun --serve-web exited with code {proc.returncode}")
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{web}/", timeout=1):
                    return True
            except OSError:
                return False

        _wait_for(up, timeout, what="rerun's web viewer")
        source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc}/proxy", safe="")
        yield f"http://127.0.0.1:{web}/?url={source}"
    finally:
        _stop(proc)


def _scene_fraction(pixels: np.ndarray, box: tuple[float, float, float, float], tol: int = 24) -> float:
    """Share of the pixels in ``box`` (x0, y0, x1, y1 as fractions of the image) unlike the box's most common colour."""
    h, w = pixels.shape[:2]
    x0, y0, x1, y1 = (int(round(f * n)) for f, n in zip(box, (w, h, w, h)))
    region = pixels[y0:y1, x0:x1].reshape(-1, 3).astype(int)
    if region.size == 0:
        return 0.0
    colours, counts = np.unique(region // 8, axis=0, return_counts=True)
    background = colours[np.argmax(counts)] * 8 + 4
    differs = np.abs(region - background).max(axis=1) > tol
    return float(differs.mean())


#: The 3-D view of the default blueprint, as fractions of the viewer page (left 3/5, below the top
#: bar, above the outcome text and the time panel).
SCENE_BOX = (0.02, 0.08, 0.55, 0.75)


def _time_bar(pixels: np.ndarray) -> tuple[int, int, int] | None:
    """(y, x0, x1) of the collapsed time panel's bar: the longest dark run in the bottom rows."""
    best = None
    for y in range(pixels.shape[0] - 30, pixels.shape[0] - 5):
        dark = np.concatenate([[False], pixels[y].max(axis=1) < 110, [False]])
        edges = np.flatnonzero(np.diff(dark.astype(np.int8)))
        for a, b in zip(edges[::2], edges[1::2]):
            if best is None or b - a > best[2] - best[1]:
                best = (y, int(a), int(b))
    return best if best is not None and best[2] - best[1] > pixels.shape[1] // 3 else None


def _wait_until_drawn(b: "Browser", shot: Path, min_fraction: float, timeout: float) -> tuple[float, np.ndarray]:
    """Screenshot until the scene view is drawn and the page stopped changing (two equal shots in a row)."""
    fraction, previous, still, pixels = 0.0, None, 0, None
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and still < 2:
        time.sleep(2.0)
        pixels = b.screenshot(shot)
        fraction = _scene_fraction(pixels, SCENE_BOX)
        small = pixels[::8, ::8].astype(np.int16)
        same = previous is not None and np.abs(small - previous).max() <= 2
        still = still + 1 if (same and fraction > min_fraction) else 0
        previous = small
    return fraction, pixels


def check_recording(rrd: str | os.PathLike, out_dir: str | os.PathLike, width: int = 1600, height: int = 1000,
                    seek: float | None = None, browser: Browser | None = None, timeout: float = 120.0,
                    min_fraction: float = 0.02) -> dict[str, Any]:
    """Open ``rrd`` in rerun's web viewer and screenshot it once the 3-D scene has been drawn.

    Polls screenshots until the share of scene-view pixels unlike the view's
    background exceeds ``min_fraction`` and the page stopped changing (or
    ``timeout``), then saves ``recording_<stem>.png``. ``seek`` (0–1) then
    clicks the time bar at that fraction of the recording and waits again
    (``recording_<stem>_at<seek>.png``).

    Returns
    -------
    dict
        ``{"url", "scene_fraction", "screenshot", "canvas"}``: the share of
        non-background pixels in :data:`SCENE_BOX` and the page's canvas size.
    """
    out_dir = Path(out_dir)
    shot = out_dir / f"recording_{Path(rrd).stem}{'' if seek is None else f'_at{seek:g}'}.png"
    with contextlib.ExitStack() as stack:
        url = stack.enter_context(serve_recording(rrd, timeout))
        b = browser or stack.enter_context(Browser(width=width, height=height))
        b.set_size(width, height)
        b.goto(url, timeout)
        _wait_for(lambda: b.evaluate("document.querySelector('canvas') !== null"), timeout, what="the viewer's canvas")
        # The viewer streams the recording in: wait until it is drawn and stopped changing.
        fraction, pixels = _wait_until_drawn(b, shot, min_fraction, timeout)
        if seek is not None and pixels is not None:
            bar = _time_bar(pixels)
            if bar is None:
                raise RuntimeError(f"{shot}: found no time bar to seek on")
            y, x0, x1 = bar
            x = x0 + float(seek) * (x1 - x0)
            for kind in ("mousePressed", "mouseReleased"):
                b.send("Input.dispatchMouseEvent", {"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1})
            fraction, pixels = _wait_until_drawn(b, shot, min_fraction, timeout)
        canvas = b.evaluate("(() => { const c = document.querySelector('canvas'); return [c.width, c.height]; })()")
    log.info("recording %s: %.1f %% of the scene view drawn", rrd, 100 * fraction)
    return {"url": url, "scene_fraction": fraction, "screenshot": str(shot), "canvas": canvas}


# ---------------------------------------------------------------------- command line
def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m vicdmp.report.browser", description=__doc__.split("\n\n")[0])
    parser.add_argument("--report", type=Path, help="report.html to open")
    parser.add_argument("--recording", type=Path, help=".rrd to open in rerun's web viewer")
    parser.add_argument("--out", type=Path, default=Path("reports/screenshots"), help="screenshot folder")
    parser.add_argument("--seek", type=float, default=None, help="move the time cursor to this fraction (0-1) of the recording")
    parser.add_argument("--heights", type=int, nargs="+", default=[1000, 1400], help="report window heights, px")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    if args.report is None and args.recording is None:
        parser.error("give --report and/or --recording")
    ok = True
    if args.report is not None:
        for h, info in check_report(args.report, args.out, args.heights).items():
            visible = 0 <= info["top"] < info["viewport"]
            ok &= visible
            print(f"report {h} px high: first heading {info['text']!r} at {info['top']:.0f} px "
                  f"({'visible' if visible else 'NOT visible'}) -> {info['screenshot']}")
    if args.recording is not None:
        info = check_recording(args.recording, args.out, seek=args.seek)
        ok &= info["scene_fraction"] > 0.02
        print(f"recording: {100 * info['scene_fraction']:.1f} % of the scene view drawn -> {info['screenshot']}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
