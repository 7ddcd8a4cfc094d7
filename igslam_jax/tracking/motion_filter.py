"""Keyframe decision for every input frame (specs/tracking.md §6.6).

The update operator runs once from zero motion between the last keyframe and the new frame; the
frame becomes a keyframe when the mean predicted flow exceeds `Hyper.motion_thresh` (1/8-grid
pixels). Frames whose flow is not trustworthy are skipped instead: a frame with (almost) no
confident pixel (blank, saturated, or unrelated to the last keyframe), or a non-finite image.
The decision is not differentiable (its outputs carry `stop_gradient`).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from igslam_jax.tracking import operator

MIN_CONFIDENCE = 0.25  # mean confidence below which the flow is not trusted (synthetic: ~0.55)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MotionDecision:
    """Motion-filter outcome for one frame (all () scalars).

    Fields:
        flow: mean ‖Δ‖ over the grid (1/8-grid px), 0 when skipped.
        confidence: mean operator weight over the grid.
        is_keyframe: flow > thresh and the frame is trusted.
        skipped: the frame is untrusted (low confidence or non-finite input).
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
) -> MotionDecision:
    """Decide whether a new frame is a keyframe.

    Args:
        kind: static operator name (`cfg.tracking.update_operator`).
        params: droid parameters (None for the matcher).
        feat_kf: `FrameFeatures` of the last keyframe.
        feat_new: `FrameFeatures` of the new frame.
        thresh: () traced threshold (`Hyper.motion_thresh`, grid px).
        image_ok: () bool, the new image is finite and not blank (checked by the caller).

    Returns:
        `MotionDecision`.
    """
    delta, weight = operator.motion_flow(kind, params, feat_kf, feat_new)
    delta = jax.lax.stop_gradient(delta)
    weight = jax.lax.stop_gradient(weight)
    finite = jnp.all(jnp.isfinite(delta)) & jnp.all(jnp.isfinite(weight))
    delta = jnp.where(finite, delta, 0.0)
    weight = jnp.where(finite, weight, 0.0)
    confidence = jnp.mean(weight)
    trusted = finite & image_ok & (confidence > MIN_CONFIDENCE)
    flow = jnp.where(trusted, jnp.mean(jnp.linalg.norm(delta, axis=-1)), 0.0)
    return MotionDecision(
        flow=flow,
        confidence=confidence,
        is_keyframe=trusted & (flow > thresh),
        skipped=~trusted,
    )
