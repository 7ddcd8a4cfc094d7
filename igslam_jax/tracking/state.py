"""Tracking state: the keyframe buffer ("DepthVideo") and the tracker's whole pytree.

Fixed capacities with masks, so that keyframe insertion and removal change no shape and the
tracking step compiles once: KF_MAX keyframe slots, E_MAX edges (`graph.EdgeBuffer`).
Keyframes occupy slots 0..count-1 in temporal order (removing the second-newest keyframe moves
the newest one down one slot, as DROID's `rm_keyframe`). Free slots hold finite filler:
identity pose, disparity 1, covariance 1, zero depth information, images and features.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from igslam_jax.geometry import lie
from igslam_jax.tracking.graph import EdgeBuffer


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class KeyframeBuffer:
    """Keyframes (capacity KF_MAX, grid h × w = H/8 × W/8).

    Shapes:
        poses: (KF_MAX, 7) world→camera `wxyz_xyz`.
        disps: (KF_MAX, h, w) inverse depth (1 in free slots).
        disps_up: (KF_MAX, H, W) upsampled inverse depth.
        depth_cov: (KF_MAX, h, w) depth variance σ²_z (1 until first computed).
        depth_cov_up: (KF_MAX, H, W) upsampled depth variance.
        damping: (KF_MAX, h, w) last η of each keyframe (DROID's `damping`, 1e-6 initially).
        disp_info: (KF_MAX, h, w) what the keyframe's edges have said about each inverse depth
            with the poses held: the largest data part Σ_e 0.001·w_e·‖∂x_e/∂d‖² of its depth
            diagonal in the window BAs so far (0 until the keyframe's first frontend step, and
            wherever no edge matched: such a depth is a guess).
        images: (KF_MAX, H, W, 3) uint8 RGB.
        features: `operator.FrameFeatures` with a leading KF_MAX axis.
        tstamp: (KF_MAX,) float32 seconds since the first frame.
        frame: (KF_MAX,) int32 index of the keyframe in the input stream (-1 in free slots).
        valid: (KF_MAX,) bool occupied slots (= arange(KF_MAX) < count).
        count: () int32 number of keyframes.
        intrinsics: (4,) fx, fy, cx, cy on the grid (full-resolution intrinsics / 8).
    """

    poses: jax.Array
    disps: jax.Array
    disps_up: jax.Array
    depth_cov: jax.Array
    depth_cov_up: jax.Array
    damping: jax.Array
    disp_info: jax.Array
    images: jax.Array
    features: Any
    tstamp: jax.Array
    frame: jax.Array
    valid: jax.Array
    count: jax.Array
    intrinsics: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrackerState:
    """Everything the per-frame tracking step carries.

    Shapes:
        kf: `KeyframeBuffer`.
        edges: `EdgeBuffer` of the local (frontend) graph, capacity E_MAX.
        net: (E_MAX, h, w, C_NET) update-operator hidden state per edge (C_NET = 0 for the
            matcher).
        last_image: (H, W, 3) float32 previous input frame (identical-frame detection, and the
            keyframe of last resort, see `track.track_step`).
        last_features: `operator.FrameFeatures` of the previous input frame.
        last_tstamp: () float32 its timestamp.
        last_flow: () float32 its motion-filter flow against the last keyframe when it was
            trusted and did not become a keyframe (against the fallback keyframe, the frame
            before it, when that was inserted in its step), else 0.
        last_skipped: () bool, it was a valid image that became no keyframe and could not be
            matched to the last keyframe (to the fallback keyframe, when that was inserted in
            its step).
        initialized: () bool, the warmup initialisation has run.
        frames: () int32 frames seen.
        last_global: () int32 keyframe count at the last global BA.
        metrics: dict of () counters and diagnostics (`track.COUNTERS`, `track.DIAGNOSTICS`).
    """

    kf: KeyframeBuffer
    edges: EdgeBuffer
    net: jax.Array
    last_image: jax.Array
    last_features: Any
    last_tstamp: jax.Array
    last_flow: jax.Array
    last_skipped: jax.Array
    initialized: jax.Array
    frames: jax.Array
    last_global: jax.Array
    metrics: dict[str, jax.Array]


def init_keyframes(
    kf_max: int, height: int, width: int, features: Any, intrinsics
) -> KeyframeBuffer:
    """An empty keyframe buffer.

    Args:
        kf_max: KF_MAX.
        height, width: working image size H, W (multiples of 8).
        features: one frame's `FrameFeatures` (template for the shapes; values unused).
        intrinsics: (4,) full-resolution fx, fy, cx, cy.
    """
    h, w = height // 8, width // 8
    return KeyframeBuffer(
        poses=lie.identity_poses(kf_max),
        disps=jnp.ones((kf_max, h, w), jnp.float32),
        disps_up=jnp.ones((kf_max, height, width), jnp.float32),
        depth_cov=jnp.ones((kf_max, h, w), jnp.float32),
        depth_cov_up=jnp.ones((kf_max, height, width), jnp.float32),
        damping=jnp.full((kf_max, h, w), 1e-6, jnp.float32),
        disp_info=jnp.zeros((kf_max, h, w), jnp.float32),
        images=jnp.zeros((kf_max, height, width, 3), jnp.uint8),
        features=jax.tree_util.tree_map(lambda x: jnp.zeros((kf_max, *x.shape), x.dtype), features),
        tstamp=jnp.zeros((kf_max,), jnp.float32),
        frame=jnp.full((kf_max,), -1, jnp.int32),
        valid=jnp.zeros((kf_max,), bool),
        count=jnp.zeros((), jnp.int32),
        intrinsics=jnp.asarray(intrinsics, jnp.float32) / 8.0,
    )


def to_uint8(image: jax.Array) -> jax.Array:
    """(H, W, 3) float RGB in [0, 1] -> uint8 (NaN -> 0)."""
    image = jnp.nan_to_num(image, nan=0.0)
    return jnp.round(jnp.clip(image, 0.0, 1.0) * 255.0).astype(jnp.uint8)
