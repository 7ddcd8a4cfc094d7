"""A new keyframe's starting depth: the last keyframe's depth map carried into its view.

DROID starts a new keyframe at a constant disparity (a fronto-parallel plane at the mean depth
of the recent keyframes), and its few frontend updates then move every pixel from that plane.
Where the scene spans a wide depth range (a floor running from the camera's feet to a far wall)
the plane is far from the truth, the updates stop short of it, and the remaining bias is handed
from keyframe to keyframe as a slow scale drift. Once the new keyframe has a pose guess (its
motion-only estimate against the last keyframe), the last keyframe's grid points can be moved
into the new view instead: each lands on the nearest grid pixel, the nearest surface wins where
several land on one, and a pixel nothing landed on takes the nearest surface among its 3 × 3
neighbours, or else the mean disparity of what landed.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from igslam_jax.geometry import lie
from igslam_jax.geometry.camera import pixel_grid, unproject

MIN_SHARE = 0.25  # share of grid pixels that must be reached, else the constant start is kept


def warp_disparity(
    pose_src: jax.Array,
    disp_src: jax.Array,
    pose_dst: jax.Array,
    intrinsics: jax.Array,
    fallback: jax.Array,
) -> jax.Array:
    """Disparity of the destination view, forward-warped from the source keyframe.

    Args:
        pose_src, pose_dst: (7,) world→camera poses.
        disp_src: (h, w) source inverse depth (grid resolution).
        intrinsics: (4,) fx, fy, cx, cy at grid resolution.
        fallback: () disparity used everywhere when fewer than `MIN_SHARE` of the grid pixels
            are reached (e.g. a pose guess that turned the camera away).

    Returns:
        (h, w) inverse depth of the destination grid pixels.
    """
    h, w = disp_src.shape
    X = unproject(pixel_grid(h, w, disp_src.dtype), disp_src, intrinsics)  # (h, w, 4)
    G = lie.as_matrix(lie.compose(pose_dst, lie.inverse(pose_src)))
    P = X[..., :3] @ G[:3, :3].T + X[..., 3:] * G[:3, 3]  # (x̄, ȳ, 1)·z_src moved, divided by z
    zh = P[..., 2]  # depth in the destination over the source depth
    z_dst = zh / jnp.maximum(disp_src, 1e-6)
    safe = jnp.where(zh > 0.1, zh, 1.0)
    u = jnp.rint(intrinsics[0] * P[..., 0] / safe + intrinsics[2])
    v = jnp.rint(intrinsics[1] * P[..., 1] / safe + intrinsics[3])
    ok = (zh > 0.1) & (disp_src > 0) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    idx = jnp.where(ok, v * w + u, h * w).astype(jnp.int32).reshape(-1)
    inv = jnp.where(ok, 1.0 / z_dst, 0.0).reshape(-1)
    # nearest surface wins: the largest disparity landing on a pixel (slot h·w collects misses)
    disp = jnp.zeros((h * w + 1,), disp_src.dtype).at[idx].max(inv)[:-1].reshape(h, w)
    hit = disp > 0
    near = jax.lax.reduce_window(disp, 0.0, jax.lax.max, (3, 3), (1, 1), "SAME")
    mean = jnp.sum(disp) / jnp.maximum(jnp.sum(hit), 1)
    out = jnp.where(hit, disp, jnp.where(near > 0, near, mean))
    return jnp.where(jnp.mean(hit) >= MIN_SHARE, out, jnp.full_like(out, fallback))
