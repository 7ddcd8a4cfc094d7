"""EuRoC MAV reader, ASL layout, monocular left camera (cam0).

Layout: `mav0/cam0/data.csv` (`#timestamp [ns],filename` header, `t_ns,<t_ns>.png` rows),
`mav0/cam0/data/<t_ns>.png` (752x480 8-bit grayscale, replicated to RGB), optional
`mav0/cam0/sensor.yaml` (its `T_BS`, cam0 -> body, replaces the built-in constant) and
`mav0/state_groundtruth_estimate0/data.csv` (world <- body poses, 200 Hz). The path may be the
sequence folder or its `mav0/`.

Images are rectified with the ORB-SLAM2 left-camera constants (raw K and distortion, R_l, P_l;
the map is built once), then resized and cropped; the config's camera block holds the rectified
intrinsics (configs/euroc.yaml). The cam0 ground truth is T_world_body(t) @ T_BS at the nearest
GT time. With ground truth present, the associated list holds the images inside the GT time span
(earlier and later images are dropped, as IG-SLAM's exact-match association does); an image
whose nearest GT sample is more than `data.max_time_diff` s away keeps a NaN pose. `start_idx`
(per-sequence clipping, 300 for MH_01), `stride` and `max_frames` then apply to that list.
Timestamps are ns / 1e9.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as onp
import yaml

from igslam_jax.config import SlamConfig
from igslam_jax.data.preprocess import (
    EUROC_T_BS,
    ImageSequence,
    euroc_rectify_maps,
    nearest,
    require_dir,
    require_file,
    to_rgb,
)
from igslam_jax.errors import UserError, where
from igslam_jax.io.text_rows import content_lines
from igslam_jax.io.trajectory import read_euroc_groundtruth


def read_image_list(path: Path) -> tuple[onp.ndarray, list[str]]:
    """Read `cam0/data.csv` -> (N,) int64 nanosecond timestamps and the N file names."""
    times, names = [], []
    for lineno, s in content_lines(require_file(path, "image list").read_text().splitlines()):
        fields = [f.strip() for f in s.split(",")]
        if len(fields) != 2 or not fields[1]:
            raise UserError(f"{where(path, lineno)}: expected 'timestamp_ns,filename', got {s!r}")
        try:
            times.append(int(fields[0]))
        except ValueError:
            raise UserError(f"{where(path, lineno)}: timestamp is not an integer: {s!r}") from None
        names.append(fields[1])
    return onp.asarray(times, onp.int64), names


def read_t_bs(path: Path) -> onp.ndarray:
    """`T_BS` (cam -> body, 4x4) from an ASL `sensor.yaml`."""
    text = "\n".join(ln for ln in path.read_text().splitlines() if not ln.startswith("%"))
    try:
        doc = yaml.safe_load(text)
        T = onp.asarray(doc["T_BS"]["data"], onp.float64).reshape(4, 4)
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        raise UserError(f"{path}: expected a 'T_BS' block with 16 'data' values") from None
    if not onp.all(onp.isfinite(T)):
        raise UserError(f"{path}: T_BS is not finite")
    return T


def _mav0(root: Path) -> Path:
    if (root / "mav0").is_dir():
        return root / "mav0"
    if root.name == "mav0":
        return root
    raise UserError(f"{root / 'mav0'}: EuRoC mav0 folder not found")


class EurocDataset(ImageSequence):
    """EuRoC sequence folder (`cfg.data.path`)."""

    def __init__(self, cfg: SlamConfig):
        root = require_dir(Path(cfg.data.path), "EuRoC sequence")
        mav0 = _mav0(root)
        cam0 = require_dir(mav0 / "cam0", "EuRoC cam0")
        t_ns, names = read_image_list(cam0 / "data.csv")
        if len(t_ns) == 0:
            raise UserError(f"{cam0 / 'data.csv'}: no images listed")
        t = t_ns / 1e9
        colors = [cam0 / "data" / n for n in names]
        sensor = cam0 / "sensor.yaml"
        T_bs = read_t_bs(sensor) if sensor.is_file() else EUROC_T_BS
        gt_file = mav0 / "state_groundtruth_estimate0" / "data.csv"
        gt = None
        if gt_file.is_file():
            t_gt, T_wb = read_euroc_groundtruth(gt_file)
            inside = onp.flatnonzero((t >= t_gt.min()) & (t <= t_gt.max()))
            if inside.size == 0:
                raise UserError(f"{gt_file}: no image of {cam0 / 'data.csv'} in its time span")
            t, colors = t[inside], [colors[i] for i in inside]
            pos, dt = nearest(t_gt, t)
            gt = T_wb[pos] @ T_bs
            gt[dt > cfg.data.max_time_diff] = onp.nan
        cam = cfg.camera
        super().__init__(
            cfg,
            name=root.name,
            colors=colors,
            timestamps=t,
            gt_poses=gt,
            remap=euroc_rectify_maps(cam.W, cam.H),
        )

    def read_color(self, path: Path) -> onp.ndarray:
        """Raw (H, W, 3) uint8: the grayscale file replicated to three channels."""
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise UserError(f"{path}: cannot read image (missing, unreadable or corrupt)")
        return to_rgb(img)
