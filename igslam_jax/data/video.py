"""Video-file reader (any container/codec OpenCV's VideoCapture decodes).

`data.path` is the video file and `data.calib` a DROID calibration file (default: `calib.txt`
next to the video; one of them is required; see `igslam_jax.data.folder.read_calib`), whose
values replace camera.fx.. and camera.distortion. The raw size (camera.H x camera.W) is the
first frame's, and a working size of 0 is chosen from it (`igslam_jax.data.working_size`).
Timestamps are frame index / fps (fps 1 when the container reports none). The frame count is
found once by grabbing every frame (header counts are unreliable); frames are decoded lazily,
sequential access stays on one open capture and going backwards reopens the file.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.data.folder import calib_path, camera_with_calib
from igslam_jax.data.frame import Frame
from igslam_jax.data.frame_list import FrameList
from igslam_jax.data.preprocess import prepare_image, require_file, select_indices, to_rgb
from igslam_jax.data.working_size import camera_for_frames
from igslam_jax.errors import UserError


def _open(path: Path) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise UserError(f"{path}: cannot open video (unreadable or unsupported format)")
    return cap


class VideoDataset(FrameList):
    """Frames of one video file, clipped by start_idx / stride / max_frames."""

    def __init__(self, cfg: SlamConfig):
        path = require_file(Path(cfg.data.path), "video file")
        calib = calib_path(cfg.data.calib, path.parent)
        if calib is None:
            raise UserError(
                f"config key 'data.calib': a video needs a calibration file "
                f"'fx fy cx cy [k1 k2 p1 p2 [k3]]' (none set, no {path.parent / 'calib.txt'})"
            )
        camera = camera_with_calib(cfg.camera, calib)
        self._path = path
        cap = _open(path)
        fps = cap.get(cv2.CAP_PROP_FPS)
        ok, first = cap.read()
        count = int(ok and first is not None)
        while count and cap.grab():
            count += 1
        cap.release()
        self._keep = select_indices(count, cfg.data, str(path))
        self._raw_hw = first.shape[:2]  # (H, W) of frame 0; every frame must have it
        self.camera = camera_for_frames(camera, self._raw_hw)
        super().__init__(path.stem, self._keep / (fps if fps > 0 else 1.0), None)
        self._intrinsics = onp.asarray(self.camera.intrinsics_out(), onp.float64)
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # index of the frame the open capture decodes next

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
        self.check_index(i)
        k = int(self._keep[i])
        name = f"{self._path}#{k}"
        return Frame(
            index=i,
            timestamp=float(self._timestamps[i]),
            image=prepare_image(self._raw(k), self.camera, name=name, expect_hw=self._raw_hw),
            intrinsics=self._intrinsics.copy(),
            name=name,
        )
