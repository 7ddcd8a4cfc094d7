"""Video-file reader (any container/codec OpenCV's VideoCapture decodes).

`data.path` is the video file and `data.calib` a DROID calibration file (required; see
`igslam_jax.data.folder.read_calib`), whose values replace camera.fx.. and camera.distortion;
camera.H x camera.W must equal the video's frame size. Timestamps are frame index / fps (fps 1
when the container reports none). The frame count is found once by grabbing every frame (header
counts are unreliable); frames are decoded lazily, sequential access stays on one open capture
and going backwards reopens the file.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.data.folder import camera_with_calib
from igslam_jax.data.frame import Frame
from igslam_jax.data.preprocess import prepare_image, require_file, select_indices, to_rgb
from igslam_jax.errors import UserError


def _open(path: Path) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise UserError(f"{path}: cannot open video (unreadable or unsupported format)")
    return cap


class VideoDataset:
    """Frames of one video file, clipped by start_idx / stride / max_frames."""

    def __init__(self, cfg: SlamConfig):
        path = require_file(Path(cfg.data.path), "video file")
        if not cfg.data.calib:
            raise UserError("config key 'data.calib': a video needs a calibration file")
        self.camera = camera_with_calib(cfg.camera, Path(cfg.data.calib))
        self.name = path.stem
        self._path = path
        cap = _open(path)
        fps = cap.get(cv2.CAP_PROP_FPS)
        count = 0
        while cap.grab():
            count += 1
        cap.release()
        self._keep = select_indices(count, cfg.data, str(path))
        self._timestamps = self._keep / (fps if fps > 0 else 1.0)
        self._intrinsics = onp.asarray(self.camera.intrinsics_out(), onp.float64)
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # index of the frame the open capture decodes next

    def __len__(self) -> int:
        return len(self._keep)

    @property
    def timestamps(self) -> onp.ndarray:  # (N,) float64 seconds
        return self._timestamps

    @property
    def gt_poses(self) -> None:
        return None

    def _raw(self, k: int) -> onp.ndarray:
        """Decoded frame k of the file: (H, W, 3) uint8 RGB."""
        if self._cap is None or k < self._next:
            if self._cap is not None:
                self._cap.release()
            self._cap, self._next = _open(self._path), 0
        while self._next < k:
            if not self._cap.grab():
                break
            self._next += 1
        ok, img = self._cap.read()
        if not ok or img is None:
            raise UserError(f"{self._path}: frame {k} could not be decoded")
        self._next += 1
        return to_rgb(img)

    def __getitem__(self, i: int) -> Frame:
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} out of range for {len(self)} frames")
        k = int(self._keep[i])
        name = f"{self._path}#{k}"
        return Frame(
            index=i,
            timestamp=float(self._timestamps[i]),
            image=prepare_image(self._raw(k), self.camera, name=name),
            intrinsics=self._intrinsics.copy(),
            name=name,
        )
