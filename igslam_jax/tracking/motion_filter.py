"""Keyframe decision for every input frame.

The update operator runs once between the last keyframe and the new frame, from zero motion or
from a predicted reprojection (`start`: `track.track_step` retries a frame it could not match
from zero motion, starting where the keyframe's pixels land at the frame's constant-velocity
pose, so that fast motion stays within the matcher's reach). The frame's flow is the
confidence-weighted mean length of the predicted flow, in pixels of the official grid
(`units.official_scale`); the frame becomes a keyframe when it exceeds `Hyper.motion_thresh`.
Pixels the matcher could not follow (out of view, occluded, blurred) carry little weight, so
they neither inflate nor dilute the flow.

A frame is trusted when enough of what the keyframe can match was matched: the sum of the
weights over the sum of `matchable` (the weight an exact match would get, i.e. the keyframe's
texture), at least `MIN_MATCHED`, over the keyframe pixels that the start puts inside the frame
(all of them from zero motion; from a prediction, those the camera still sees). The ratio does
not depend on how textured the scene is or on the working size, only on whether the new frame
still shows the keyframe's content. An untrusted frame (unrelated view, severe blur, a jump
beyond the matcher's range) is skipped. The decision is not differentiable (its outputs carry
`stop_gradient`)."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from igslam_jax.geometry.camera import pixel_grid
from igslam_jax.tracking import operator
from igslam_jax.tracking.units import official_scale

MIN_MATCHED = 0.5  # matched share of the keyframe's matchable weight for a trusted frame
MIN_MATCHABLE = 0.02  # mean matchable weight below which the keyframe has nothing to match


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MotionDecision:
    """Motion-filter outcome for one frame (all () scalars).

    Fields:
        flow: weighted mean ‖Δ‖ in official-grid px, 0 when untrusted.
        confidence: matched share of the keyframe's matchable weight.
        is_keyframe: flow > thresh and the frame is trusted.
        skipped: the frame is untrusted (too little matched, or non-finite input).
    """

    flow: jax.Array
    confidence: jax.Array
    is_keyframe: jax.Array
    skipped: jax.Array


def motion_filter(
    kind: str,
    params: Any,
    feat_kf: operator.FrameFeatures,
    feat_new: operator.FrameFeatures,
    thresh: jax.Array,
    image_ok: jax.Array,
    start: jax.Array | None = None,
) -> MotionDecision:
    """Decide whether a new frame is a keyframe.

    Args:
        kind: static operator name (`cfg.tracking.update_operator`).
        params: droid parameters (None for the matcher).
        feat_kf: `FrameFeatures` of the last keyframe.
        feat_new: `FrameFeatures` of the new frame.
        thresh: () traced threshold (`Hyper.motion_thresh`, official-grid px).
        image_ok: () bool, the new image is finite and not blank (checked by the caller).
        start: (h, w, 2) grid px, the predicted position of each keyframe pixel in the new
            frame (default: zero motion).

    Returns:
        `MotionDecision`.
    """
    delta, weight, matchable = jax.lax.stop_gradient(
        operator.motion_flow(kind, params, feat_kf, feat_new, start)
    )
    h, w = delta.shape[:2]
    grid = pixel_grid(h, w, delta.dtype)
    start = grid if start is None else jax.lax.stop_gradient(start)
    x, y = start[..., 0], start[..., 1]
    seen = jnp.isfinite(x) & (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)
    finite = jnp.all(jnp.isfinite(delta)) & jnp.all(jnp.isfinite(weight))
    delta = jnp.where(finite, delta, 0.0)
    wgt = jnp.where(finite & seen, weight[..., 0], 0.0)
    total = jnp.sum(jnp.where(seen, matchable[..., 0], 0.0))
    confidence = jnp.sum(wgt) / jnp.maximum(total, 1e-9)
    trusted = finite & image_ok & (total > MIN_MATCHABLE * h * w) & (confidence >= MIN_MATCHED)
    length = jnp.linalg.norm(jnp.where(seen[..., None], start + delta - grid, 0.0), axis=-1)
    mean = jnp.sum(wgt * length) / jnp.maximum(jnp.sum(wgt), 1e-9)
    flow = jnp.where(trusted, official_scale(h, w) * mean, 0.0)
    return MotionDecision(
        flow=flow,
        confidence=confidence,
        is_keyframe=trusted & (flow > thresh),
        skipped=~trusted,
    )
