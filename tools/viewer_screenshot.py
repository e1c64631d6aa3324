"""Screenshot the rerun web viewer showing recordings, in headless Chromium.

Serves the recordings with ``rerun --serve-web --bind 127.0.0.1`` (ports chosen free),
starts headless Chromium with software WebGL (SwiftShader), drives it over the Chrome
DevTools protocol (``websocket-client``), waits until the wasm viewer has drawn and its
picture has settled, and writes a PNG::

    python tools/viewer_screenshot.py RUN.rrd --out docs/figures/viewer.png
    python tools/viewer_screenshot.py A.rrd B.rrd --compare --out compare.png

``--compare`` first writes the comparison recording of ``heli2dof replay A B --compare``.
Needs Debian's ``chromium`` (``apt-get install chromium``) and ``websocket-client``. The
browser test (``tests/test_viewer_browser.py``) uses the same functions.
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

__all__ = ["find_chromium", "free_port", "serve_web", "Chromium", "capture", "main",
           "WINDOW", "still_loading", "pixels"]

#: Browser window size, px (the size the default blueprint is laid out for).
WINDOW = (1600, 1000)
#: Chromium flags for headless software-rendered WebGL2 (the wasm viewer needs WebGL).
CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader",
                  "--enable-unsafe-swiftshader", "--enable-webgl", "--ignore-gpu-blocklist",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run", "--hide-scrollbars",
                  "--mute-audio")


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        path = shutil.which(name)
        if path:
            return path
    return None


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_http(url: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as resp:
                resp.read(1)
                return
        except OSError:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} did not answer within {timeout_s:.0f} s") from None
            time.sleep(0.2)


@contextmanager
def serve_web(paths: Sequence[Path], timeout_s: float = 30.0) -> Iterator[str]:
    """Serve ``paths`` in the web viewer on 127.0.0.1; yields the viewer's URL."""
    from twin.cli.replay import stop_process_group, viewer_command, web_url

    web_port, grpc_port = free_port(), free_port()
    cmd = viewer_command(list(paths), web=True, web_port=web_port, grpc_port=grpc_port)
    log = tempfile.TemporaryFile()
    # the rerun script starts the viewer binary as its child: both are stopped as one group
    proc = subprocess.Popen(cmd, stdout=log, stderr=log, stdin=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        _wait_http(f"http://127.0.0.1:{web_port}/", timeout_s)
        yield web_url(web_port, grpc_port)
    finally:
        stop_process_group(proc)
        log.close()


class Chromium:
    """Headless Chromium driven over the DevTools protocol (one page).

    Parameters
    ----------
    executable
        The browser (default: :func:`find_chromium`).
    window
        Window size, px.
    """

    def __init__(self, executable: str | None = None, window: tuple[int, int] = WINDOW) -> None:
        import websocket  # websocket-client (the `test` extra)

        exe = executable or find_chromium()
        if exe is None:
            raise FileNotFoundError("no chromium executable on PATH")
        # Chromium's helper processes may still write the profile while they exit: the
        # whole process group is stopped in close(), and a last straggler's file is no error.
        self._profile = tempfile.TemporaryDirectory(prefix="heli2dof-chromium-",
                                                    ignore_cleanup_errors=True)
        port = free_port()
        self.proc = subprocess.Popen(
            [exe, *CHROMIUM_FLAGS, f"--window-size={window[0]},{window[1]}",
             f"--remote-debugging-port={port}", f"--user-data-dir={self._profile.name}",
             "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
            start_new_session=True)
        try:
            _wait_http(f"http://127.0.0.1:{port}/json/version", 30.0)
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            self.ws = websocket.create_connection(pages[0]["webSocketDebuggerUrl"], timeout=240,
                                                  suppress_origin=True)
        except Exception:
            self.close()
            raise
        self._id = 0
        self.call("Page.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=window[0], height=window[1],
                  deviceScaleFactor=1, mobile=False)

    def call(self, method: str, **params: object) -> dict:
        """Send one DevTools command and return its result (events are skipped)."""
        self._id += 1
        self.ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv())
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})

    def screenshot(self) -> bytes:
        """The page as PNG bytes."""
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        """Stop the browser and remove its profile."""
        ws = getattr(self, "ws", None)
        if ws is not None:
            ws.close()
        from twin.cli.replay import stop_process_group

        stop_process_group(self.proc)   # the browser and every helper it started
        self._profile.cleanup()

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def pixels(png: bytes):
    """(H, W, 3) int16 RGB of a PNG."""
    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


#: Top-bar strip (rows, columns at 1600 px) where the viewer shows "N s latency" while it
#: is still ingesting data; blank once it has caught up.
_LATENCY_STRIP = (slice(6, 30), slice(240, 480))


def still_loading(pixels) -> bool:
    """Whether the viewer still reports ingest latency (text in the top-bar strip)."""
    strip = pixels[_LATENCY_STRIP]
    return int((strip.mean(axis=2) < 170).sum()) > 20


def capture(url: str, *, browser: Chromium, timeout_s: float = 180.0, min_wait_s: float = 20.0,
            poll_s: float = 3.0, settle: int = 4) -> bytes:
    """Open ``url`` and return a screenshot once the viewer has drawn and stopped changing.

    Polls every ``poll_s``: the picture counts as settled when the viewer no longer
    reports ingest latency (:func:`still_loading`) and ``settle`` consecutive screenshots
    differ in fewer than 0.05 % of their pixels, after at least ``min_wait_s`` (the wasm
    viewer first shows a loading screen). Returns the last screenshot at ``timeout_s``
    either way.
    """
    browser.call("Page.navigate", url=url)
    t0 = time.monotonic()
    last, still, png = None, 0, b""
    while time.monotonic() - t0 < timeout_s:
        time.sleep(poll_s)
        png = browser.screenshot()
        now = pixels(png)
        if last is not None and now.shape == last.shape:
            changed = float((abs(now - last).sum(axis=2) > 24).mean())
            still = still + 1 if changed < 0.0005 and not still_loading(now) else 0
        last = now
        if still >= settle and time.monotonic() - t0 >= min_wait_s:
            break
    return png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("rrd", type=Path, nargs="+")
    ap.add_argument("--out", type=Path, required=True, help="PNG to write")
    ap.add_argument("--compare", action="store_true",
                    help="open the comparison of the runs (heli2dof replay ... --compare)")
    ap.add_argument("--timeout", type=float, default=900.0,
                    help="longest wait, s (a 25 s run takes minutes on a loaded machine)")
    args = ap.parse_args(argv)
    paths = list(args.rrd)
    with tempfile.TemporaryDirectory() as tmp:
        if args.compare:
            from twin.recording.compare import write_comparison

            paths = [write_comparison(paths, Path(tmp) / "compare.rrd")]
        with serve_web(paths) as url, Chromium() as browser:
            png = capture(url, browser=browser, timeout_s=args.timeout)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    print(f"wrote {args.out} ({len(png) // 1024} KiB, {WINDOW[0]}x{WINDOW[1]})")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.fspath(Path(__file__).resolve().parent.parent))
    sys.exit(main())
