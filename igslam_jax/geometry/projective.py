"""Dense reprojection between keyframes and its analytic Jacobians (DROID's projective ops).

For edge e = (i → j) and grid pixel p of keyframe i with inverse depth d = d_i(p):

    X_i = π⁻¹(p, d) = (x̄, ȳ, 1, d),   X_j = G_ij · X_i = (R·(x̄, ȳ, 1) + d·t, d) = (X, Y, Z, W),
    coords = π(X_j) = (fx·X/Z + cx, fy·Y/Z + cy),   G_ij = G_j · G_i⁻¹.

`Z` is DROID's homogeneous depth (metric depth in camera j times d_i). As in DROID's Python
reprojection, Z is replaced by 1 where Z < 0.1 (so coords stay finite), and a pixel is valid when
the homogeneous depths Z_i (≡ 1) and Z_j exceed `min_depth` (0.2).

The Jacobians are the exact derivatives of the returned `coords` with respect to left
perturbations G ← exp(ξ)·G of the world→camera poses and to d_i(p). Where Z was replaced they are
the derivatives of the replaced formula (those pixels are invalid anyway).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from igslam_jax.geometry import lie
from igslam_jax.geometry.camera import pixel_grid, unproject

_Z_CLAMP = 0.1  # Z below this is replaced by 1 in the division (DROID Python proj)


class Reprojection(NamedTuple):
    """`reproject(..., jacobians=False)` output (a NamedTuple: unpack or use fields)."""

    coords: jax.Array  # (E, h, w, 2) pixel (x, y) of each source pixel in keyframe jj[e]
    valid: jax.Array  # (E, h, w) 1.0 where Z_i > min_depth and Z_j > min_depth, else 0.0


class ReprojectionJacobians(NamedTuple):
    """`reproject(..., jacobians=True)` output (a NamedTuple: unpack or use fields)."""

    coords: jax.Array  # (E, h, w, 2)
    valid: jax.Array  # (E, h, w)
    Ji: jax.Array  # (E, h, w, 2, 6) d coords / d ξ_i (left perturbation of poses[ii[e]])
    Jj: jax.Array  # (E, h, w, 2, 6) d coords / d ξ_j (left perturbation of poses[jj[e]])
    Jz: jax.Array  # (E, h, w, 2) d coords / d disps[ii[e]] at the same pixel


def relative_pose(poses: jax.Array, ii: jax.Array, jj: jax.Array) -> jax.Array:
    """G_ij = G_j · G_i⁻¹ (camera-i coordinates to camera-j coordinates).

    Args:
        poses: (N, 7) world→camera poses.
        ii, jj: (E,) int source and target keyframe indices.

    Returns:
        (E, 7).
    """
    return lie.compose(poses[jj], lie.inverse(poses[ii]))


def reproject(
    poses: jax.Array,
    disps: jax.Array,
    intrinsics: jax.Array,
    ii: jax.Array,
    jj: jax.Array,
    *,
    jacobians: bool = False,
    min_depth: float = 0.2,
) -> Reprojection | ReprojectionJacobians:
    """Reproject every grid pixel of keyframe ii[e] into keyframe jj[e].

    Args:
        poses: (N, 7) world→camera poses (wxyz_xyz).
        disps: (N, h, w) inverse depths at grid resolution.
        intrinsics: (4,) fx, fy, cx, cy at grid resolution.
        ii, jj: (E,) int edge endpoints (i == j gives the identity relative pose).
        jacobians: static; also return Ji, Jj, Jz.
        min_depth: validity threshold on the homogeneous depths.

    Returns:
        `Reprojection(coords, valid)`, or `ReprojectionJacobians(coords, valid, Ji, Jj, Jz)` when
        `jacobians`; shapes in the class definitions. `valid` has the dtype of `disps`.
    """
    h, w = disps.shape[-2:]
    fx, fy = intrinsics[0], intrinsics[1]
    M = lie.as_matrix(relative_pose(poses, ii, jj))  # (E, 4, 4)
    R = M[:, None, None, :3, :3]  # (E, 1, 1, 3, 3)
    t = M[:, None, None, :3, 3]  # (E, 1, 1, 3)
    X0 = unproject(pixel_grid(h, w, disps.dtype), disps[ii], intrinsics)  # (E, h, w, 4)
    P0, d = X0[..., :3], X0[..., 3]
    P1 = jnp.sum(R * P0[..., None, :], axis=-1) + d[..., None] * t  # (E, h, w, 3)
    X, Y, Z = P1[..., 0], P1[..., 1], P1[..., 2]

    clamped = Z < _Z_CLAMP
    inv_z = 1.0 / jnp.where(clamped, 1.0, Z)
    coords = jnp.stack([fx * X * inv_z + intrinsics[2], fy * Y * inv_z + intrinsics[3]], -1)
    valid = ((X0[..., 2] > min_depth) & (Z > min_depth)).astype(disps.dtype)
    if not jacobians:
        return Reprojection(coords, valid)

    # Projection Jacobian d(u, v)/d(X, Y, Z) = [[a, 0, b], [0, c, e]] (Z column 0 where clamped).
    a = fx * inv_z
    c = fy * inv_z
    b = jnp.where(clamped, 0.0, -a * X * inv_z)
    e = jnp.where(clamped, 0.0, -c * Y * inv_z)

    # Target pose: d X_j / d ξ_j = [W·I, −[P1]×].
    zero = jnp.zeros_like(a)
    Jj_u = jnp.stack([a * d, zero, b * d, b * Y, a * Z - b * X, -a * Y], -1)
    Jj_v = jnp.stack([zero, c * d, e * d, e * Y - c * Z, -e * X, c * X], -1)
    Jj = jnp.stack([Jj_u, Jj_v], -2)

    # Source pose: G_ij ← G_ij·exp(−ξ_i), so d X_j / d ξ_i = [−W·R, R·[P0]×] (= −Jj·Ad(G_ij)).
    # Rows of Jp·R are m_u = a·R_0 + b·R_2 and m_v = c·R_1 + e·R_2; mᵀ[P0]× = m × P0.
    m_u = a[..., None] * R[..., 0, :] + b[..., None] * R[..., 2, :]  # (E, h, w, 3)
    m_v = c[..., None] * R[..., 1, :] + e[..., None] * R[..., 2, :]
    Ji_u = jnp.concatenate([-d[..., None] * m_u, jnp.cross(m_u, P0)], -1)
    Ji_v = jnp.concatenate([-d[..., None] * m_v, jnp.cross(m_v, P0)], -1)
    Ji = jnp.stack([Ji_u, Ji_v], -2)

    # Inverse depth: d X_j / d d = t.
    Jz = jnp.stack([a * t[..., 0] + b * t[..., 2], c * t[..., 1] + e * t[..., 2]], -1)
    return ReprojectionJacobians(coords, valid, Ji, Jj, Jz)


def induced_flow(
    poses: jax.Array, disps: jax.Array, intrinsics: jax.Array, ii: jax.Array, jj: jax.Array
) -> jax.Array:
    """Optical flow induced by poses and depths: reprojected coords − pixel grid.

    Args as `reproject`. Returns (E, h, w, 2).
    """
    h, w = disps.shape[-2:]
    coords = reproject(poses, disps, intrinsics, ii, jj).coords
    return coords - pixel_grid(h, w, disps.dtype)
