"""The working size of footage whose raw size the frames give (video, image folder).

A camera block with `H_out = W_out = 0` (configs/own.yaml) leaves the working size to the raw
size: keep the aspect ratio, multiples of 8, the longer side at most `MAX_SIDE` = 512 pixels
(the IG-SLAM / DROID working width), never larger than the raw image (640x480 -> 512x384,
1280x720 -> 512x288, 320x240 stays 320x240). With only one of them 0, that one follows the
other with the raw aspect ratio. A working size the config sets wins. The intrinsics then follow
`CameraConfig.intrinsics_out()` (per-axis resize scale, then the crop), as for every reader.
"""

from __future__ import annotations

import dataclasses

from igslam_jax.config import CameraConfig
from igslam_jax.errors import UserError

MAX_SIDE = 512
STEP = 8  # the tracker's 1/8-resolution feature grid


def _round_step(x: float) -> int:
    return max(STEP, STEP * round(x / STEP))


def working_size(raw_hw: tuple[int, int], max_side: int = MAX_SIDE) -> tuple[int, int]:
    """The working (H_out, W_out) of a raw (H, W) image.

    The longer side becomes min(max_side, itself rounded down to a multiple of 8), the shorter
    one the multiple of 8 nearest to it at the same scale, at most its own size rounded down.

    Args:
        raw_hw: raw (H, W) in pixels, each >= 8.
        max_side: upper bound of the longer working side (a multiple of 8).
    """
    h, w = (int(v) for v in raw_hw)
    if min(h, w) < STEP:
        raise ValueError(f"raw size {w}x{h} below {STEP} pixels")
    (long_raw, short_raw), flip = ((w, h), False) if w >= h else ((h, w), True)
    long_out = min(max_side, long_raw // STEP * STEP)
    short_out = min(_round_step(short_raw * long_out / long_raw), short_raw // STEP * STEP)
    return (long_out, short_out) if flip else (short_out, long_out)


def with_working_size(cam: CameraConfig) -> CameraConfig:
    """`cam` with a working size of 0 filled in from its raw size (camera.H x camera.W)."""
    if cam.H_out > 0 and cam.W_out > 0:
        return cam
    if min(cam.H, cam.W) < STEP or cam.H_out < 0 or cam.W_out < 0:
        raise UserError(
            f"config keys 'camera.H_out' / 'camera.W_out': cannot choose a working size for "
            f"{cam.W}x{cam.H} images (H_out {cam.H_out}, W_out {cam.W_out})"
        )
    if cam.H_out == 0 and cam.W_out == 0:
        h_out, w_out = working_size((cam.H, cam.W))
    elif cam.H_out == 0:
        h_out, w_out = _round_step(cam.W_out * cam.H / cam.W), cam.W_out
    else:
        h_out, w_out = cam.H_out, _round_step(cam.H_out * cam.W / cam.H)
    return dataclasses.replace(cam, H_out=h_out, W_out=w_out)


def camera_for_frames(cam: CameraConfig, raw_hw: tuple[int, int]) -> CameraConfig:
    """`cam` with the raw size of the frames (H, W) and, where 0, the working size from it."""
    return with_working_size(dataclasses.replace(cam, H=int(raw_hw[0]), W=int(raw_hw[1])))
