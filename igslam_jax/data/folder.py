"""Plain image-folder reader and the DROID calibration file.

A folder of images (`.png .jpg .jpeg .bmp .tif .tiff`), sorted by name with digit runs compared
as numbers, is one sequence; timestamps are the positions in that sorted list.

Calibration: `data.calib` if set, else `calib.txt` in the folder, else the config's camera block.
The file is DROID's one-line format `fx fy cx cy [k1 k2 p1 p2 [k3]]` (`#` comments allowed); it
replaces camera.fx, fy, cx, cy and camera.distortion (more than four numbers -> `cv2.undistort`
of the colour before resizing); camera.fx.. can be set with `--set` when there is no file.

The raw size (camera.H x camera.W) is the first image's; every other image must have it. A
working size of 0 is chosen from it (`igslam_jax.data.working_size`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as onp

from igslam_jax.config import CameraConfig, SlamConfig
from igslam_jax.data.preprocess import (
    ImageSequence,
    natural_sorted,
    read_rgb,
    require_dir,
    require_file,
)
from igslam_jax.data.working_size import camera_for_frames
from igslam_jax.errors import UserError, where

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_calib(path: Path) -> tuple[float, float, float, float, tuple[float, ...]]:
    """Read a DROID calibration file.

    Returns:
        fx, fy, cx, cy and the OpenCV distortion (k1, k2, p1, p2[, k3]) or ().
    """
    values = None
    for lineno, line in enumerate(
        require_file(path, "calibration file").read_text().splitlines(), 1
    ):
        s = line.split("#", 1)[0].strip()
        if not s:
            continue
        if values is not None:
            raise UserError(
                f"{where(path, lineno)}: expected one line 'fx fy cx cy [k1 k2 p1 p2 [k3]]'"
            )
        try:
            values = [float(f) for f in s.split()]
        except ValueError:
            raise UserError(f"{where(path, lineno)}: non-numeric calibration value") from None
        if len(values) not in (4, 8, 9) or not onp.all(onp.isfinite(values)):
            raise UserError(
                f"{where(path, lineno)}: expected 4, 8 or 9 finite numbers "
                f"'fx fy cx cy [k1 k2 p1 p2 [k3]]', found {len(values)}"
            )
    if values is None:
        raise UserError(f"{path}: empty calibration file")
    return values[0], values[1], values[2], values[3], tuple(values[4:])


def camera_with_calib(cam: CameraConfig, path: Path) -> CameraConfig:
    """The camera block with fx, fy, cx, cy and distortion replaced from a calibration file."""
    fx, fy, cx, cy, dist = read_calib(path)
    return dataclasses.replace(cam, fx=fx, fy=fy, cx=cx, cy=cy, distortion=dist)


def calib_path(calib: str, folder: Path) -> Path | None:
    """The calibration file: `calib` (data.calib) if set, else `folder/calib.txt` if present."""
    if calib:
        return Path(calib)
    default = folder / "calib.txt"
    return default if default.is_file() else None


class FolderDataset(ImageSequence):
    """Image folder (`cfg.data.path`) with optional `calib.txt` or `data.calib`."""

    def __init__(self, cfg: SlamConfig):
        root = require_dir(Path(cfg.data.path), "image")
        images = natural_sorted(
            [p for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
        )
        if not images:
            raise UserError(f"{root}: no images ({' '.join(IMAGE_SUFFIXES)}) in the folder")
        calib = calib_path(cfg.data.calib, root)
        camera = cfg.camera if calib is None else camera_with_calib(cfg.camera, calib)
        raw_hw = read_rgb(images[0]).shape[:2]
        super().__init__(
            cfg,
            name=root.name,
            colors=images,
            timestamps=onp.arange(len(images), dtype=onp.float64),
            camera=camera_for_frames(camera, raw_hw),
            color_hw=raw_hw,
        )
