"""The frames of `igslam run`: unreadable frames skipped with a warning, never all of them.

`first_readable(dataset)` finds, before anything compiles, whether a sequence has a frame that
can be read at all (an empty `rgb/`, every image of another size): none is a `UserError`.
`SafeFrames` is the dataset view the run tracks and evaluates: an unreadable frame becomes a
blank one (the tracker skips it), a frame whose ground-truth depth alone is unusable keeps its
image and loses its depth (it is tracked, and evaluated without the depth metric); each is
warned about once, naming the file.
"""

from __future__ import annotations

import sys

import numpy as onp
from tqdm import tqdm

from igslam_jax import slam
from igslam_jax.data.frame import DepthUnreadable, Frame
from igslam_jax.errors import UserError


def first_readable(dataset) -> int:
    """The index of the first frame of `dataset` whose image can be read.

    Reads frame 0, and the next ones only while they fail (so a readable sequence costs one
    read).

    Raises:
        UserError: naming the dataset and frame 0's problem, when no frame can be read.
    """
    first_error = ""
    for i in range(len(dataset)):
        try:
            dataset[i]
        except DepthUnreadable:
            return i
        except UserError as e:
            first_error = first_error or str(e)
            continue
        return i
    raise UserError(f"{dataset.name}: no frame could be read (frame 0: {first_error})")


def _warn(message: str) -> None:
    tqdm.write(f"warning: {message}", file=sys.stderr)


class SafeFrames:
    """A dataset view that turns an unreadable frame into a blank one (and remembers it).

    The tracker skips blank frames, so indices stay aligned with the stream; the filler gets the
    last readable image for a skipped frame. `bad` maps skipped frames to their error,
    `no_depth` the frames whose ground-truth depth could not be used.
    """

    def __init__(self, dataset, shape: tuple[int, int]):
        self.dataset = dataset
        self.name = getattr(dataset, "name", "")
        self.shape = shape
        self.bad: dict[int, str] = {}
        self.no_depth: dict[int, str] = {}
        self._last_good = None

    def __len__(self) -> int:
        return len(self.dataset)

    @property
    def timestamps(self):
        return self.dataset.timestamps

    @property
    def gt_poses(self):
        return self.dataset.gt_poses

    def __getitem__(self, i: int) -> Frame:
        try:
            frame = self.dataset[i]
        except DepthUnreadable as e:
            if i not in self.no_depth:
                self.no_depth[i] = str(e)
                _warn(f"frame {i} has no ground-truth depth: {e}")
            frame = e.frame
        except UserError as e:
            if i not in self.bad:
                self.bad[i] = str(e)
                _warn(f"skipping frame {i}: {e}")
            base = self._last_good
            image = onp.zeros((*self.shape, 3), onp.float32) if base is None else base.image
            intr = None if base is None else base.intrinsics
            return Frame(
                index=i,
                timestamp=float(self.timestamps[i]),
                image=image,
                intrinsics=intr,
                name=f"unreadable frame {i}",
            )
        self._last_good = frame
        return frame

    def track_input(self, i: int, t0: float) -> slam.FrameInput:
        """The frame for the tracker: blank when unreadable (the tracker skips it)."""
        frame = self[i]
        if i in self.bad:
            frame = Frame(
                index=i,
                timestamp=frame.timestamp,
                image=onp.zeros((*self.shape, 3), onp.float32),
                intrinsics=frame.intrinsics,
            )
        return slam.frame_input(frame, t0)
