"""Plain image-folder reader and the DROID calibration file.

A folder of images (`.png .jpg .jpeg .bmp .tif .tiff`), sorted by name with digit runs compared
as numbers, is one sequence; timestamps are the positions in that sorted list.

Calibration: `data.calib` if set, else `calib.txt` in the folder, else the config's camera block.
The file is DROID's one-line format `fx fy cx cy [k1 k2 p1 p2 [k3]]` (`#` comments allowed); it
replaces camera.fx, fy, cx, cy and camera.distortion (more than four numbers -> `cv2.undistort`
of the colour before resizing). The image size is NOT taken from the images: camera.H x camera.W
must equal them (set `--set camera.H=.. camera.W=..`), so that the config alone fixes every
shape; camera.fx.. can always be overridden with `--set` when there is no calibration file.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as onp

from igslam_jax.config import CameraConfig, SlamConfig
from igslam_jax.data.preprocess import ImageSequence, natural_sorted, require_dir, require_file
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


class FolderDataset(ImageSequence):
    """Image folder (`cfg.data.path`) with optional `calib.txt` or `data.calib`."""

    def __init__(self, cfg: SlamConfig):
        root = require_dir(Path(cfg.data.path), "image")
        images = natural_sorted(
            [p for p in root.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES]
        )
        if not images:
            raise UserError(f"{root}: no images ({' '.join(IMAGE_SUFFIXES)}) in the folder")
        calib = Path(cfg.data.calib) if cfg.data.calib else root / "calib.txt"
        if cfg.data.calib or calib.is_file():
            camera = camera_with_calib(cfg.camera, calib)
        else:
            camera = cfg.camera
        super().__init__(
            cfg,
            name=root.name,
            colors=images,
            timestamps=onp.arange(len(images), dtype=onp.float64),
            camera=camera,
        )
