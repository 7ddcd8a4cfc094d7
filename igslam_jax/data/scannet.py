"""ScanNet reader, the layout written by ScanNet's SensReader `reader.py` export.

Layout: `[frames/]color/<i>.jpg` (8-bit, native 1296x968), `[frames/]depth/<i>.png` (16-bit mm,
the camera.H x camera.W = 640x480 geometry, value / png_depth_scale = m), `[frames/]pose/<i>.txt`
(4 lines x 4 floats, camera-to-world). Files are sorted numerically on the stem. The path may
be the scene folder with or without `frames/`.

The colour is resized straight from its native size to the working size while the intrinsics
are the depth camera's (camera.fx.. at camera.W x camera.H), as every DROID-family loader does
(a ~0.4 % x-scale inconsistency inherited from them). Colour images must all have the size of
the first one; depth images must be camera.H x camera.W. A pose file holding inf/NaN (ScanNet's
invalid tracking) gives a NaN row in `gt_poses` and `Frame.gt_pose = None`; the frame is kept.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.data.preprocess import ImageSequence, require_dir, require_file
from igslam_jax.errors import UserError, where
from igslam_jax.io.text_rows import parse_floats


def read_pose_file(path: Path) -> onp.ndarray:
    """Read a 4x4 pose text file (4 lines x 4 floats) -> (4, 4) float64 (may hold inf/NaN)."""
    rows = []
    for lineno, line in enumerate(require_file(path, "pose file").read_text().splitlines(), 1):
        s = line.strip()
        if not s:
            continue
        fields = s.split()
        if len(fields) != 4:
            raise UserError(f"{where(path, lineno)}: expected 4 numbers, found {len(fields)}")
        rows.append(parse_floats(path, lineno, fields, "pose", finite=False))
    if len(rows) != 4:
        raise UserError(f"{path}: expected 4 pose lines, found {len(rows)}")
    return onp.asarray(rows, onp.float64)


def _numbered(folder: Path, suffix: str) -> dict[int, Path]:
    out = {}
    for p in folder.iterdir():
        if p.suffix.lower() == suffix and p.stem.isdigit():
            out[int(p.stem)] = p
    return out


class ScanNetDataset(ImageSequence):
    """ScanNet scene folder (`cfg.data.path`)."""

    def __init__(self, cfg: SlamConfig):
        root = require_dir(Path(cfg.data.path), "ScanNet scene")
        base = root / "frames" if (root / "frames" / "color").is_dir() else root
        color_dir = require_dir(base / "color", "ScanNet color")
        depth_dir = require_dir(base / "depth", "ScanNet depth")
        colors = _numbered(color_dir, ".jpg")
        if not colors:
            raise UserError(f"{color_dir}: no <i>.jpg images")
        numbers = sorted(colors)
        depths = _numbered(depth_dir, ".png")
        missing = [i for i in numbers if i not in depths]
        if missing:
            raise UserError(f"{depth_dir / f'{missing[0]}.png'}: depth image not found")
        pose_dir = base / "pose"
        poses = None
        if pose_dir.is_dir():
            poses = onp.stack([read_pose_file(pose_dir / f"{i}.txt") for i in numbers])
        first = colors[numbers[0]]
        probe = cv2.imread(str(first), cv2.IMREAD_UNCHANGED)
        if probe is None:
            raise UserError(f"{first}: cannot read image (missing, unreadable or corrupt)")
        super().__init__(
            cfg,
            name=root.name,
            colors=[colors[i] for i in numbers],
            timestamps=onp.asarray(numbers, onp.float64),
            gt_poses=poses,
            depths=[depths[i] for i in numbers],
            color_hw=probe.shape[:2],
        )
