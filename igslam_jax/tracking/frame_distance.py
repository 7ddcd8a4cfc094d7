"""Flow-magnitude distance between keyframes (DROID `frame_distance_kernel`).

For an ordered pair (i → j): `f_full(p)` is the flow of pixel p under the full relative pose
G_ij = G_j·G_i⁻¹, `f_trans(p)` the flow with the rotation removed (the point moved by d_i·t_ij
only). With `v_*` the masks of homogeneous depth Z_j > MIN_DEPTH,

    dist(i → j) = Σ_p [β f_full v_full + (1 − β) f_trans v_trans] / Σ_p [β v_full + (1 − β) v_trans],

and 1000 when the valid fraction (the denominator over h·w) is below 0.75. It decides which
keyframe pairs get edges and whether a new keyframe is redundant. Distances are in pixels of the
official grid (`units.official_scale`), the unit of those thresholds.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from igslam_jax.geometry import projective
from igslam_jax.geometry.camera import pixel_grid
from igslam_jax.tracking.units import official_scale

MIN_DEPTH = 0.25
MIN_VALID_FRACTION = 0.75
FAR = 1000.0


def frame_distance(
    poses: jax.Array,
    disps: jax.Array,
    intrinsics: jax.Array,
    ii: jax.Array,
    jj: jax.Array,
    beta: jax.Array | float = 0.75,
) -> jax.Array:
    """One-directional distance of each pair.

    Args:
        poses: (N, 7) world→camera; disps: (N, h, w); intrinsics: (4,).
        ii, jj: (M,) int slots.
        beta: () weight of the full flow against the translation-only flow.

    Returns:
        (M,) distances in official-grid pixels.
    """
    h, w = disps.shape[-2:]
    grid = pixel_grid(h, w, disps.dtype)
    full = projective.reproject(poses, disps, intrinsics, ii, jj, min_depth=MIN_DEPTH)
    f_full = jnp.linalg.norm(full.coords - grid, axis=-1)
    t = projective.relative_pose(poses, ii, jj)[:, 4:]  # (M, 3)
    fx, fy, cx, cy = intrinsics
    d = disps[ii]
    X = (grid[..., 0] - cx) / fx + d * t[:, None, None, 0]
    Y = (grid[..., 1] - cy) / fy + d * t[:, None, None, 1]
    Z = 1.0 + d * t[:, None, None, 2]
    v_trans = Z > MIN_DEPTH
    Zs = jnp.where(v_trans, Z, 1.0)
    coords_t = jnp.stack([fx * X / Zs + cx, fy * Y / Zs + cy], -1)
    f_trans = jnp.where(v_trans, jnp.linalg.norm(coords_t - grid, axis=-1), 0.0)
    v_full = full.valid > 0
    f_full = jnp.where(v_full, f_full, 0.0)
    num = jnp.sum(beta * f_full * v_full + (1 - beta) * f_trans * v_trans, axis=(1, 2))
    den = jnp.sum(beta * v_full + (1 - beta) * v_trans, axis=(1, 2))
    ok = den >= MIN_VALID_FRACTION * h * w
    dist = official_scale(h, w) * num / jnp.where(ok, den, 1.0)
    return jnp.where(ok, dist, FAR)


def bidirectional_distance(
    poses: jax.Array,
    disps: jax.Array,
    intrinsics: jax.Array,
    ii: jax.Array,
    jj: jax.Array,
    beta: float,
) -> jax.Array:
    """Bidirectional distance ½(dist(i→j) + dist(j→i)) of each pair (DROID `bidirectional=True`).

    Args:
        poses: (N, 7) world→camera; disps: (N, h, w); intrinsics: (4,) grid intrinsics.
        ii, jj: (E,) int32 pairs.
        beta: weight of the full flow (1 - beta on the translation-only flow).

    Returns:
        (E,) distances in official-grid px (1000 where under 75 % of the pixels are valid); no
            gradient.
    """
    one = functools.partial(frame_distance, poses, disps, intrinsics, beta=beta)
    return jax.lax.stop_gradient(0.5 * (one(ii, jj) + one(jj, ii)))


def distance_matrix(
    poses: jax.Array,
    disps: jax.Array,
    intrinsics: jax.Array,
    beta: jax.Array | float = 0.75,
    *,
    bidirectional: bool = True,
) -> jax.Array:
    """Distances between all slot pairs, one source row at a time (memory N·h·w per row).

    Args:
        poses: (N, 7); disps: (N, h, w); intrinsics: (4,); beta: ().
        bidirectional: static; average dist(i→j) and dist(j→i) (DROID's wrapper default).

    Returns:
        (N, N) with D[i, j] = dist(i → j) (symmetrised when bidirectional); 0 on the diagonal.
    """
    n = poses.shape[0]
    jj = jnp.arange(n)

    def row(i):
        return frame_distance(poses, disps, intrinsics, jnp.full((n,), i), jj, beta)

    D = jax.lax.map(row, jnp.arange(n))
    if bidirectional:
        D = 0.5 * (D + D.T)
    return jnp.where(jnp.eye(n, dtype=bool), 0.0, D)
