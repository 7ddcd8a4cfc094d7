"""The frame record every reader yields, and the dataset interface."""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as onp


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
