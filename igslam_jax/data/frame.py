"""The frame record every reader yields, the dataset interface, and the error of a frame whose
ground-truth depth alone cannot be read."""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as onp

from igslam_jax.errors import UserError


@dataclasses.dataclass
class Frame:
    """One input frame at the working resolution (host side, numpy).

    Shapes: H x W = the configured working resolution (camera.H_out x camera.W_out).
    """

    index: int  # position in the clipped stream (0-based)
    timestamp: float  # seconds (TUM: rgb.txt time; EuRoC: ns / 1e9; Replica/ScanNet: index)
    image: onp.ndarray  # (H, W, 3) float32 RGB in [0, 1]
    intrinsics: onp.ndarray  # (4,) float64 fx, fy, cx, cy at the working resolution
    gt_pose: onp.ndarray | None = None  # (4, 4) float64 camera-to-world, OpenCV axes
    gt_depth: onp.ndarray | None = None  # (H, W) float32 metres, 0 = missing
    name: str = ""  # source file (for messages)


class Dataset(Protocol):
    """A random-access sequence of frames. Readers load images lazily in `__getitem__`."""

    name: str

    def __len__(self) -> int: ...

    def __getitem__(self, i: int) -> Frame: ...

    @property
    def timestamps(self) -> onp.ndarray:  # (N,) float64 seconds
        ...

    @property
    def gt_poses(self) -> onp.ndarray | None:  # (N, 4, 4) camera-to-world, or None
        ...


class DepthUnreadable(UserError):
    """A frame whose image was read but whose ground-truth depth file cannot be used.

    `frame` is the frame without depth (`gt_depth` None): commands that only evaluate with the
    depth (`igslam run`) go on with it and warn; the others report the error.
    """

    def __init__(self, message: str, frame: Frame):
        super().__init__(message)
        self.frame = frame
