"""TUM RGB-D reader (the benchmark's own folder layout).

Layout: `rgb.txt`, `depth.txt` (`timestamp path` lines, `#` comments), `groundtruth.txt`
(`timestamp tx ty tz qx qy qz qw`, camera-to-world), `rgb/`, `depth/` (16-bit PNG, value /
png_depth_scale = m). Association as the DROID family: for each RGB time the nearest depth and
nearest GT time, kept only if both |dt| < `data.max_time_diff`; then thinned so consecutive kept
RGB times are more than 1 / `data.frame_rate` s apart (the first is always kept). A missing
`depth.txt` or `groundtruth.txt` drops that stream (no depth / no GT) instead of failing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.data.preprocess import ImageSequence, nearest, require_dir, require_file
from igslam_jax.errors import UserError, where
from igslam_jax.io.text_rows import content_lines
from igslam_jax.io.trajectory import read_tum_trajectory


def read_file_list(path: Path) -> tuple[onp.ndarray, list[str]]:
    """Read a TUM `timestamp path` list.

    Returns:
        (N,) float64 timestamps and the N relative paths.
    """
    times, names = [], []
    for lineno, s in content_lines(require_file(path, "file list").read_text().splitlines()):
        fields = s.split()
        if len(fields) != 2:
            raise UserError(f"{where(path, lineno)}: expected 'timestamp path', got {s!r}")
        try:
            t = float(fields[0])
        except ValueError:
            raise UserError(f"{where(path, lineno)}: timestamp is not a number: {s!r}") from None
        if not onp.isfinite(t):
            raise UserError(f"{where(path, lineno)}: timestamp is not finite")
        times.append(t)
        names.append(fields[1])
    return onp.asarray(times, onp.float64), names


def associate(
    t_rgb: onp.ndarray,
    others: list[onp.ndarray],
    max_time_diff: float,
    frame_rate: float,
) -> tuple[onp.ndarray, list[onp.ndarray]]:
    """DROID-family association of RGB times with other streams.

    Args:
        t_rgb: (N,) RGB timestamps.
        others: streams (M_k,) each; an RGB frame is kept only if every stream has a time within
            `max_time_diff` of it.
        max_time_diff: association threshold (s).
        frame_rate: thinning rate (Hz); 0 keeps every associated frame.

    Returns:
        (K,) kept RGB positions and, per stream, (K,) the matched positions.
    """
    matches = [nearest(t, t_rgb) for t in others]
    ok = onp.ones(len(t_rgb), bool)
    for _, dt in matches:
        ok &= dt < max_time_diff
    kept: list[int] = []
    for i in onp.flatnonzero(ok):
        if not kept or frame_rate <= 0 or t_rgb[i] - t_rgb[kept[-1]] > 1.0 / frame_rate:
            kept.append(int(i))
    keep = onp.asarray(kept, onp.int64)
    return keep, [pos[keep] for pos, _ in matches]


class TumDataset(ImageSequence):
    """TUM RGB-D sequence folder (`cfg.data.path`)."""

    def __init__(self, cfg: SlamConfig):
        root = require_dir(Path(cfg.data.path), "TUM sequence")
        t_rgb, rgb_names = read_file_list(root / "rgb.txt")
        if len(t_rgb) == 0:
            raise UserError(f"{root / 'rgb.txt'}: no images listed")
        streams = []
        depth_list = root / "depth.txt"
        has_depth = depth_list.is_file()
        if has_depth:
            t_depth, depth_names = read_file_list(depth_list)
            if len(t_depth) == 0:
                raise UserError(f"{depth_list}: no depth images listed")
            streams.append(t_depth)
        gt_file = root / "groundtruth.txt"
        has_gt = gt_file.is_file()
        if has_gt:
            t_gt, c2w = read_tum_trajectory(gt_file)
            streams.append(t_gt)
        keep, matched = associate(t_rgb, streams, cfg.data.max_time_diff, cfg.data.frame_rate)
        if len(keep) == 0:
            raise UserError(
                f"{root}: no RGB frame has depth and ground truth within "
                f"data.max_time_diff={cfg.data.max_time_diff} s"
            )
        depths = [root / depth_names[j] for j in matched[0]] if has_depth else None
        gt = c2w[matched[-1]] if has_gt else None
        super().__init__(
            cfg,
            name=root.name,
            colors=[root / rgb_names[i] for i in keep],
            timestamps=t_rgb[keep],
            gt_poses=gt,
            depths=depths,
        )
