"""`experiments/screenshot_viewer.py`: headless Chromium draws the page of a small run, and
within a minute the 3D view holds the map (its grey levels vary), not a blank canvas or the
frusta alone. Skipped without Chromium."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "experiments"))
import screenshot_viewer  # noqa: E402

CHROMIUM = screenshot_viewer.find_chromium()


@pytest.mark.skipif(
    CHROMIUM is None, reason="no Chromium on PATH (Debian: apt-get install chromium)"
)
def test_screenshot_shows_the_map(run_dir, tmp_path):
    png = tmp_path / "viewer.png"
    std = screenshot_viewer.screenshot(run_dir, png, CHROMIUM, timeout_s=60.0)
    assert png.stat().st_size > 0
    assert std > screenshot_viewer.MAP_DRAWN_STD, (
        f"{png}: the 3D view looks blank (grey-level std {std:.1f})"
    )
