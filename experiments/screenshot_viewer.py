"""A PNG of `igslam view`'s page, rendered by headless Chromium (software WebGL).

Starts `igslam view RUN_DIR --port 0`, loads the page in headless Chromium (Debian's `chromium`
package) with SwiftShader as its WebGL backend, so no GPU or display is needed, saves the
screenshot and prints the grey-level standard deviation of the 3D view (the window below the
software-WebGL notice and left of the panel): a blank canvas gives 0, a page whose map is a
single point 3.6 (its frusta and lines), a map tens of grey levels.

    python experiments/screenshot_viewer.py RUN_DIR [--out viewer.png] [--chromium PATH]

The flags that make WebGL work headless: `--use-angle=swiftshader` (ANGLE on SwiftShader, the
CPU Vulkan), `--enable-unsafe-swiftshader` (Chromium refuses software WebGL without it),
`--no-sandbox` (running as root in a container). `--virtual-time-budget` lets the page connect,
receive the scene and draw before the screenshot; the splats are sorted on the CPU, so
a large map needs a longer budget.
"""

from __future__ import annotations

import argparse
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as onp
from PIL import Image

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome")
WINDOW = (1280, 800)
# left out of the statistic (pixels): the panel on the right, and the top rows, where Chromium's
# notice about software WebGL sits
PANEL_WIDTH = 420
NOTICE_HEIGHT = 160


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


def screenshot(run_dir: Path, out: Path, chromium: str, budget_ms: int = 20000) -> float:
    """Save the page of `run_dir` as `out` (PNG); returns `view_std(out)`."""
    proc, port = _serve(run_dir)
    try:
        with tempfile.TemporaryDirectory() as profile:
            subprocess.run(
                [
                    chromium,
                    "--headless=new",
                    "--no-sandbox",
                    "--use-angle=swiftshader",
                    "--enable-unsafe-swiftshader",
                    "--hide-scrollbars",
                    f"--user-data-dir={profile}",
                    f"--window-size={WINDOW[0]},{WINDOW[1]}",
                    f"--virtual-time-budget={budget_ms}",
                    f"--screenshot={out.resolve()}",
                    f"http://localhost:{port}",
                ],
                check=True,
                capture_output=True,
                timeout=120 + budget_ms / 1000,
            )
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
    return view_std(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, help="a finished run directory")
    parser.add_argument("--out", type=Path, default=Path("viewer.png"), help="the PNG")
    parser.add_argument("--chromium", default=None, help="browser (default: found on PATH)")
    parser.add_argument("--budget-ms", type=int, default=20000, help="virtual time to wait")
    args = parser.parse_args()
    chromium = args.chromium or find_chromium()
    if chromium is None:
        print("no Chromium on PATH (Debian: apt-get install chromium)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    std = screenshot(args.run_dir, args.out, chromium, args.budget_ms)
    print(f"{args.out}: 3D view grey-level std {std:.1f} ({time.perf_counter() - t0:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
