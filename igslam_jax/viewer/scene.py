"""What the viewer shows, as plain host arrays, and the conversions from the project's layouts.

Nothing here needs viser: the page (`igslam_jax.viewer.page`) draws these records, the run
directory reader (`igslam_jax.viewer.run_dir`) and the live hook (`igslam_jax.viewer.live`)
build them.

Frames: every position and pose is in the map's world frame (the frame of `map.ply` and of the
estimated trajectory). The ground truth lives in its own frame and, for a monocular run, at its
own scale; `ground_truth_in_map` brings it over with the inverse of the evaluation's alignment.
Cameras follow the OpenCV convention (x right, y down, z forward), as the tracker and viser do.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as onp

from igslam_jax.config import CameraConfig
from igslam_jax.errors import UserError
from igslam_jax.eval.ate import ate_rmse
from igslam_jax.io.trajectory import quat_xyzw_to_matrix

MAP_FIELDS = ("means", "log_scales", "quats", "logit_opacities", "colors")


@dataclasses.dataclass(frozen=True)
class Splats:
    """Gaussians in the form viser draws them.

    Shapes:
        centers: (N, 3) float32 world positions.
        covariances: (N, 3, 3) float32 world covariances R S S^T R^T.
        rgbs: (N, 3) float32 colours in [0, 1].
        opacities: (N, 1) float32 in [0, 1].
    """

    centers: onp.ndarray
    covariances: onp.ndarray
    rgbs: onp.ndarray
    opacities: onp.ndarray

    def __len__(self) -> int:
        return len(self.centers)


@dataclasses.dataclass(frozen=True)
class Camera:
    """The pinhole camera of the input frames at the working size (pixels)."""

    fx: float
    fy: float
    cx: float
    cy: float
    height: int
    width: int

    @classmethod
    def from_config(cls, cam: CameraConfig) -> Camera:
        """The working-size camera of a config's `camera` block."""
        return cls(*cam.intrinsics_out(), height=cam.H_out, width=cam.W_out)

    @property
    def fov(self) -> float:
        """Vertical field of view in radians."""
        return 2.0 * math.atan(0.5 * self.height / self.fy)

    @property
    def aspect(self) -> float:
        return self.width / self.height

    @property
    def intrinsics(self) -> onp.ndarray:
        """(4,) float32 fx, fy, cx, cy."""
        return onp.asarray([self.fx, self.fy, self.cx, self.cy], onp.float32)


@dataclasses.dataclass(frozen=True)
class Keyframe:
    """One keyframe.

    Shapes:
        c2w: (4, 4) float64 camera->world in the map frame.
        image: (H, W, 3) uint8 input frame, or None when it could not be read.
    """

    frame: int  # index of the keyframe in the input stream
    c2w: onp.ndarray
    image: onp.ndarray | None


def splats(gaussians: Mapping[str, onp.ndarray]) -> Splats:
    """The viser form of a map given in the PLY layout (`igslam_jax.io.ply.read_ply`).

    Args:
        gaussians: means (N, 3), log_scales (N, 3), quats (N, 4) w x y z (any norm),
            logit_opacities (N,), colors (N, 3) RGB.
    """
    means = onp.asarray(gaussians["means"], onp.float32)
    wxyz = onp.asarray(gaussians["quats"], onp.float64)
    norm = onp.linalg.norm(wxyz, axis=1, keepdims=True)
    wxyz = onp.where(norm > 1e-12, wxyz / onp.maximum(norm, 1e-12), [1.0, 0.0, 0.0, 0.0])
    R = quat_xyzw_to_matrix(wxyz[:, [1, 2, 3, 0]])  # (N, 3, 3)
    RS = R * onp.exp(onp.asarray(gaussians["log_scales"], onp.float64))[:, None, :]
    logits = onp.asarray(gaussians["logit_opacities"], onp.float64)
    return Splats(
        centers=means,
        covariances=(RS @ RS.transpose(0, 2, 1)).astype(onp.float32),
        rgbs=onp.clip(onp.asarray(gaussians["colors"], onp.float32), 0.0, 1.0),
        opacities=(1.0 / (1.0 + onp.exp(-logits))).astype(onp.float32)[:, None],
    )


def valid_gaussians(buffer) -> dict[str, onp.ndarray]:
    """The valid Gaussians of a host copy of a `GaussianBuffer`, in the PLY layout."""
    valid = onp.asarray(buffer.valid, bool)
    return {k: onp.asarray(getattr(buffer, k))[valid] for k in MAP_FIELDS}


def ground_truth_in_map(
    est_c2w: onp.ndarray, gt_c2w: onp.ndarray | None, align: str
) -> tuple[onp.ndarray | None, str | None]:
    """Ground-truth camera positions in the map frame, with the reason when there are none.

    The evaluation aligns the estimate onto the ground truth, gt ~ s R est + t; the viewer
    draws the map as estimated, so it moves the ground truth the other way,
    (R^T (gt - t)) / s, fitted on the frames whose ground-truth pose is finite.

    Args:
        est_c2w: (N, 4, 4) estimated camera->world.
        gt_c2w: (N, 4, 4) ground truth of the same frames (NaN rows where unknown), or None.
        align: sim3 | se3 | none (the run's `eval.align`).

    Returns:
        ((N, 3) positions, NaN rows kept, or None; None or why there are none).
    """
    if gt_c2w is None:
        return None, "the dataset has no ground-truth poses"
    gt = onp.asarray(gt_c2w, onp.float64)[:, :3, 3]
    est = onp.asarray(est_c2w, onp.float64)[:, :3, 3]
    ok = onp.all(onp.isfinite(gt), axis=1) & onp.all(onp.isfinite(est), axis=1)
    if ok.sum() < 3:
        return None, f"{int(ok.sum())} frames with a ground-truth pose (3 are needed)"
    try:
        _, _, (s, R, t) = ate_rmse(gt[ok], est[ok], align)
    except UserError as e:  # a degenerate estimate (e.g. it never moved): no alignment
        return None, str(e)
    return (gt - t) @ R / s, None


def scene_scale(points: onp.ndarray) -> float:
    """A length for sizing frusta and lines: the diagonal of the finite points' bounding box
    (1 when there are none or they coincide).  points: (N, 3)."""
    p = onp.asarray(points, onp.float64).reshape(-1, 3)
    p = p[onp.all(onp.isfinite(p), axis=1)]
    if len(p) == 0:
        return 1.0
    d = float(onp.linalg.norm(p.max(0) - p.min(0)))
    return d if d > 1e-9 else 1.0


def up_direction(c2w: onp.ndarray) -> onp.ndarray:
    """The scene's up direction: the mean of the cameras' up axes (-y in OpenCV), unit length;
    -y of the world when the cameras give none.  c2w: (N, 4, 4); returns (3,)."""
    ups = -onp.asarray(c2w, onp.float64).reshape(-1, 4, 4)[:, :3, 1]
    up = ups[onp.all(onp.isfinite(ups), axis=1)].sum(axis=0)
    n = float(onp.linalg.norm(up))
    return up / n if n > 1e-9 else onp.array([0.0, -1.0, 0.0])


def thumbnail(image: onp.ndarray, max_side: int = 160) -> onp.ndarray:
    """`image` (H, W, 3) uint8 shrunk by an integer factor (block means) so that its longer
    side is at most `max_side`."""
    f = max(1, math.ceil(max(image.shape[:2]) / max_side))
    h, w = image.shape[0] // f * f, image.shape[1] // f * f
    blocks = image[:h, :w].reshape(h // f, f, w // f, f, 3).astype(onp.float32)
    return onp.round(blocks.mean(axis=(1, 3))).astype(onp.uint8)


def to_uint8(image: onp.ndarray) -> onp.ndarray:
    """An (H, W, 3) float image in [0, 1] as uint8 (uint8 input is returned as is)."""
    image = onp.asarray(image)
    if image.dtype == onp.uint8:
        return image
    return onp.round(onp.clip(image, 0.0, 1.0) * 255.0).astype(onp.uint8)
