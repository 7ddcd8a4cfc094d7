"""Depth L1 in centimetres as IG-SLAM's evaluation code computes it.

e = |s * rendered - gt| where gt > 0.01 m (0 elsewhere), clamped at 2 m, averaged over ALL pixels
(masked pixels count as zeros), times 100. IG-SLAM uses a per-frame scale
s = mean(gt) / mean(rendered) over all pixels; Splat-SLAM-style evaluation passes the global Sim(3)
trajectory scale instead (`depth_l1_cm_scaled`).

Shapes:
    rendered, gt: (H, W) depth in metres (gt 0 = missing)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_MIN_GT_DEPTH = 0.01
_MAX_ERROR = 2.0


@jax.jit
def depth_l1_cm_scaled(rendered: jax.Array, gt: jax.Array, scale: jax.Array | float) -> jax.Array:
    """Masked, clamped depth L1 (cm) of `scale * rendered` against `gt`.

    Args:
        rendered: (H, W) rendered depth.
        gt: (H, W) ground-truth depth, 0 where missing.
        scale: () factor applied to the rendered depth.

    Returns:
        () mean error in centimetres over all H x W pixels.
    """
    err = jnp.abs(scale * rendered - gt) * (gt > _MIN_GT_DEPTH)
    return 100.0 * jnp.mean(jnp.minimum(err, _MAX_ERROR))


@jax.jit
def depth_l1_cm(rendered: jax.Array, gt: jax.Array) -> jax.Array:
    """Depth L1 (cm) with IG-SLAM's per-frame scale mean(gt) / mean(rendered).

    Args:
        rendered: (H, W) rendered depth.
        gt: (H, W) ground-truth depth, 0 where missing.

    Returns:
        () mean error in centimetres over all H x W pixels.
    """
    return depth_l1_cm_scaled(rendered, gt, jnp.mean(gt) / jnp.mean(rendered))
