"""A PNG of `igslam view`'s page, rendered by headless Chromium (software WebGL).

Starts `igslam view RUN_DIR --port 0`, loads the page in headless Chromium (Debian's `chromium`
package) with SwiftShader as its WebGL backend, so no GPU or display is needed, and polls
screenshots of it over the DevTools protocol until the 3D view (the window below the
software-WebGL notice and left of the panel) shows the map, or a timeout passes. It saves the
last screenshot and prints that view's grey-level standard deviation: a blank canvas gives 0, a
page whose map is a single point 3.6 (its frusta and lines), a map tens of grey levels.

    python experiments/screenshot_viewer.py RUN_DIR [--out viewer.png] [--chromium PATH]

The flags that make WebGL work headless: `--use-angle=swiftshader` (ANGLE on SwiftShader, the
CPU Vulkan), `--enable-unsafe-swiftshader` (Chromium refuses software WebGL without it),
`--no-sandbox` (running as root in a container); the `--disable-*` ones keep Chromium from
reaching for Google's hosts, which this closed network refuses.
"""

from __future__ import annotations

import argparse
import base64
import json
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as onp
from PIL import Image
from websockets.sync.client import connect as ws_connect

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
WINDOW = (1280, 800)
# left out of the statistic (pixels): the panel on the right, and the top rows, where Chromium's
# notice about software WebGL sits
PANEL_WIDTH = 420
NOTICE_HEIGHT = 160
# grey-level std of the 3D view above which the map counts as drawn: a blank canvas gives 0, the
# test run's page with a one-point map 3.6 (its frusta and lines alone), with 300 Gaussians 50
MAP_DRAWN_STD = 10.0


def find_chromium() -> str | None:
    """The first Chromium-family browser on PATH, or None."""
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


def view_std(png: Path) -> float:
    """Standard deviation of the grey levels of the 3D view in a screenshot `png`."""
    grey = onp.asarray(Image.open(png).convert("L"), onp.float64)
    return float(grey[NOTICE_HEIGHT:, : grey.shape[1] - PANEL_WIDTH].std())


def _serve(run_dir: Path) -> tuple[subprocess.Popen, int]:
    """`igslam view RUN_DIR --port 0` in a child process, and the port it serves on."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "igslam_jax.cli", "view", str(run_dir), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines = []
    for line in proc.stdout:
        lines.append(line)
        found = re.match(r"viewer: http://localhost:(\d+)", line)
        if found:
            return proc, int(found.group(1))
    raise RuntimeError(f"igslam view ended without serving: {''.join(lines)[-2000:]}")


def _devtools_port(profile: Path, browser: subprocess.Popen, timeout_s: float) -> int:
    """The DevTools port Chromium writes to `profile`/DevToolsActivePort once it listens."""
    port_file = profile / "DevToolsActivePort"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if port_file.exists() and port_file.read_text().strip():
            return int(port_file.read_text().split()[0])
        if browser.poll() is not None:
            raise RuntimeError(f"{browser.args[0]} ended (exit {browser.returncode}) at start")
        time.sleep(0.1)
    raise RuntimeError(f"{browser.args[0]}: no DevTools port after {timeout_s:.0f} s")


def _page_socket(port: int, timeout_s: float) -> str:
    """The DevTools WebSocket URL of the browser's page on `port`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            pages = [t for t in json.load(r) if t.get("type") == "page"]
        if pages:
            return pages[0]["webSocketDebuggerUrl"]
        time.sleep(0.1)
    raise RuntimeError(f"DevTools on port {port}: no page after {timeout_s:.0f} s")


class _DevTools:
    """Commands to one page over the Chrome DevTools Protocol (request, wait for its reply)."""

    def __init__(self, url: str):
        self.socket = ws_connect(url, max_size=None, open_timeout=30)
        self.next_id = 0

    def call(self, method: str, **params) -> dict:
        self.next_id += 1
        self.socket.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        while True:  # events arrive between replies; skip them
            message = json.loads(self.socket.recv(timeout=60))
            if message.get("id") == self.next_id:
                if "error" in message:
                    raise RuntimeError(f"DevTools {method}: {message['error']}")
                return message["result"]


def screenshot(
    run_dir: Path,
    out: Path,
    chromium: str,
    timeout_s: float = 60.0,
    until_std: float = MAP_DRAWN_STD,
    poll_s: float = 0.5,
) -> float:
    """Save the page of `run_dir` as `out` (PNG) once its 3D view's grey-level std exceeds
    `until_std` (the map is drawn), or after `timeout_s` seconds of real time as it is then;
    returns `view_std(out)`.

    The page is polled over the DevTools protocol, not shot once after a virtual-time budget:
    the splats are sorted in a web worker, whose work virtual time does not wait for, so on a
    loaded machine a single timed shot could come before the map is drawn.
    """
    server, port = _serve(run_dir)
    try:
        with tempfile.TemporaryDirectory() as profile:
            browser = subprocess.Popen(
                [
                    chromium,
                    "--headless=new",
                    "--no-sandbox",
                    "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader",
                    "--hide-scrollbars",
                    "--no-first-run",
                    "--disable-background-networking",
                    "--disable-component-update",
                    "--disable-sync",
                    "--remote-debugging-port=0",
                    f"--user-data-dir={profile}",
                    f"--window-size={WINDOW[0]},{WINDOW[1]}",
                    f"http://localhost:{port}",
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            try:
                devtools = _DevTools(_page_socket(_devtools_port(Path(profile), browser, 60), 60))
                devtools.call(
                    "Emulation.setDeviceMetricsOverride",
                    width=WINDOW[0],
                    height=WINDOW[1],
                    deviceScaleFactor=1,
                    mobile=False,
                )
                deadline = time.monotonic() + timeout_s
                while True:
                    png = devtools.call("Page.captureScreenshot", format="png")["data"]
                    out.write_bytes(base64.b64decode(png))
                    std = view_std(out)
                    if std > until_std or time.monotonic() > deadline:
                        return std
                    time.sleep(poll_s)
            finally:
                browser.terminate()
                try:
                    browser.wait(timeout=20)
                except subprocess.TimeoutExpired:
                    browser.kill()
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a finished run directory")
    parser.add_argument("--out", type=Path, default=Path("viewer.png"), help="the PNG")
    parser.add_argument("--chromium", default=None, help="browser (default: found on PATH)")
    parser.add_argument(
        "--timeout-s", type=float, default=60.0, help="longest wait for the map (real time)"
    )
    args = parser.parse_args()
    chromium = args.chromium or find_chromium()
    if chromium is None:
        print("no Chromium on PATH (Debian: apt-get install chromium)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    std = screenshot(args.run_dir, args.out, chromium, args.timeout_s)
    print(f"{args.out}: 3D view grey-level std {std:.1f} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
