"""`experiments/screenshot_viewer.py`: headless Chromium draws the page of a small run, and the
3D view holds the map (its grey levels vary), not a blank canvas. Skipped without Chromium."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "experiments"))
import screenshot_viewer  # noqa: E402

CHROMIUM = screenshot_viewer.find_chromium()
MIN_STD = 10.0  # grey levels: 3.6 measured for this page with a one-point map (its frusta and
# lines alone), 50 with the 300 Gaussians


@pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium on PATH (Debian: apt-get install chromium)"
)
def test_screenshot_shows_the_map(run_dir, tmp_path):
    png = tmp_path / "viewer.png"
    std = screenshot_viewer.screenshot(run_dir, png, CHROMIUM)
    assert png.stat().st_size > 0
    assert std > MIN_STD, f"{png}: the 3D view looks blank (grey-level std {std:.1f})"
