"""Replica reader, the layout of the NICE-SLAM rendering (`Replica.zip`).

Layout: `results/frame%06d.jpg` (`.png` accepted too), `results/depth%06d.png` (16-bit, value /
png_depth_scale = m; 6553.5 for Replica), `traj.txt` (one row-major 4x4 camera-to-world per line,
one line per frame, OpenCV axes, no axis flip). Timestamps are the frame numbers of the files.
"""

from __future__ import annotations

from pathlib import Path

import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.data.preprocess import ImageSequence, natural_sorted, require_dir, require_file
from igslam_jax.errors import UserError, where
from igslam_jax.io.text_rows import content_lines, parse_floats


def read_matrix_lines(path: Path) -> onp.ndarray:
    """Read a file of 16-float lines (row-major 4x4 poses) -> (N, 4, 4) float64."""
    rows = []
    for lineno, s in content_lines(require_file(path, "trajectory").read_text().splitlines()):
        fields = s.split()
        if len(fields) != 16:
            raise UserError(f"{where(path, lineno)}: expected 16 numbers, found {len(fields)}")
        rows.append(parse_floats(path, lineno, fields, "pose"))
    return onp.asarray(rows, onp.float64).reshape(-1, 4, 4)


class ReplicaDataset(ImageSequence):
    """Replica scene folder (`cfg.data.path`, holding `results/` and `traj.txt`)."""

    def __init__(self, cfg: SlamConfig):
        root = require_dir(Path(cfg.data.path), "Replica scene")
        results = require_dir(root / "results", "Replica results")
        colors = natural_sorted(
            [
                p
                for p in results.iterdir()
                if p.name.startswith("frame") and p.suffix.lower() in (".jpg", ".png")
            ]
        )
        if not colors:
            raise UserError(f"{results}: no frame*.jpg images")
        numbers = []
        depths = []
        for p in colors:
            digits = p.stem[len("frame") :]
            if not digits.isdigit():
                raise UserError(f"{p}: expected a name like frame000000.jpg")
            numbers.append(int(digits))
            depths.append(require_file(results / f"depth{digits}.png", "depth image"))
        traj = root / "traj.txt"
        poses = read_matrix_lines(traj)
        if len(poses) != len(colors):
            raise UserError(f"{traj}: {len(poses)} poses for {len(colors)} frames in {results}")
        super().__init__(
            cfg,
            name=root.name,
            colors=colors,
            timestamps=onp.asarray(numbers, onp.float64),
            gt_poses=poses,
            depths=depths,
        )
