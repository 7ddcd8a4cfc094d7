"""What every reader shares: a name and N clipped frames with timestamps and GT poses.

Readers subclass `FrameList`, pass the clipped timestamps and poses to its constructor and
check `check_index(i)` first in `__getitem__` (`igslam_jax.data.frame.Dataset`).
"""

from __future__ import annotations

import numpy as onp


class FrameList:
    """The `Dataset` interface but `__getitem__`: `name`, `len`, `timestamps`, `gt_poses`.

    Shapes:
        timestamps: (N,) float64 seconds; gt_poses: (N, 4, 4) float64 camera-to-world or None
    """

    def __init__(self, name: str, timestamps: onp.ndarray, gt_poses: onp.ndarray | None):
        self.name = name
        self._timestamps = timestamps
        self._gt = gt_poses

    def __len__(self) -> int:
        return len(self._timestamps)

    @property
    def timestamps(self) -> onp.ndarray:  # (N,) float64 seconds
        return self._timestamps

    @property
    def gt_poses(self) -> onp.ndarray | None:  # (N, 4, 4) c2w (NaN rows where invalid) or None
        return self._gt

    def check_index(self, i: int) -> None:
        """IndexError unless 0 <= i < len(self)."""
        if not 0 <= i < len(self):
            raise IndexError(f"frame {i} out of range for {len(self)} frames")
