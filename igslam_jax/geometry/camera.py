"""Pinhole camera with inverse depth, and the intrinsics of the resize-and-crop loaders.

Intrinsics are `(fx, fy, cx, cy)` arrays of shape (4,). Pixel coordinates are `(x, y)` =
`(column, row)` with integer values at pixel centres of the grid they belong to (DROID's
convention: 1/8-grid pixel `u` is full-resolution coordinate `8u`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def pixel_grid(h: int, w: int, dtype=jnp.float32) -> jax.Array:
    """Integer pixel coordinates. Returns (h, w, 2) with [..., 0] = column x, [..., 1] = row y."""
    y, x = jnp.meshgrid(jnp.arange(h, dtype=dtype), jnp.arange(w, dtype=dtype), indexing="ij")
    return jnp.stack([x, y], axis=-1)


def unproject(coords: jax.Array, disps: jax.Array, intrinsics: jax.Array) -> jax.Array:
    """Homogeneous points X = (x̄, ȳ, 1, d), x̄ = (x − cx)/fx, ȳ = (y − cy)/fy.

    Args:
        coords: (..., 2) pixel coordinates (x, y).
        disps: (...,) inverse depth d (broadcast against coords[..., 0]).
        intrinsics: (4,) fx, fy, cx, cy.

    Returns:
        (..., 4); the metric point is X[:3] / d.
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    xb = (coords[..., 0] - cx) / fx
    yb = (coords[..., 1] - cy) / fy
    xb, yb, disps = jnp.broadcast_arrays(xb, yb, disps)
    return jnp.stack([xb, yb, jnp.ones_like(xb), disps], axis=-1)


def unproject_points(coords: jax.Array, depth: jax.Array, intrinsics: jax.Array) -> jax.Array:
    """Metric camera-frame points (x̄·z, ȳ·z, z).

    Args:
        coords: (..., 2) pixel coordinates (x, y).
        depth: (...,) metric depth z.
        intrinsics: (4,) fx, fy, cx, cy.

    Returns:
        (..., 3).
    """
    X = unproject(coords, jnp.zeros_like(depth), intrinsics)
    return X[..., :3] * depth[..., None]


def project(X: jax.Array, intrinsics: jax.Array) -> jax.Array:
    """Pinhole projection (fx·X/Z + cx, fy·Y/Z + cy); a 4th homogeneous coordinate is ignored.

    Args:
        X: (..., 3) or (..., 4) camera-frame points (Z must be non-zero).
        intrinsics: (4,) fx, fy, cx, cy.

    Returns:
        (..., 2) pixel coordinates (x, y).
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    inv_z = 1.0 / X[..., 2]
    return jnp.stack([fx * X[..., 0] * inv_z + cx, fy * X[..., 1] * inv_z + cy], axis=-1)


def scale_intrinsics(intrinsics: jax.Array, sx, sy) -> jax.Array:
    """Scale (fx, cx) by sx and (fy, cy) by sy (an image resize by sx × sy). (..., 4) -> (..., 4)."""
    intrinsics = jnp.asarray(intrinsics)
    return intrinsics * jnp.asarray([sx, sy, sx, sy], intrinsics.dtype)


def grid_intrinsics(intrinsics: jax.Array, factor: int = 8) -> jax.Array:
    """Intrinsics of DROID's 1/`factor` feature grid: intrinsics / factor. (..., 4) -> (..., 4)."""
    return jnp.asarray(intrinsics) / factor


def resize_crop_intrinsics(
    intrinsics: jax.Array,
    raw_hw: tuple[int, int],
    resized_hw: tuple[int, int],
    edge_hw: tuple[int, int] = (0, 0),
) -> jax.Array:
    """GO-SLAM/IG-SLAM loader rule: resize (aspect not kept), then crop edges off every side.

    Args:
        intrinsics: (..., 4) raw fx, fy, cx, cy.
        raw_hw: (H, W) of the raw image.
        resized_hw: (H_out + 2·H_edge, W_out + 2·W_edge), the size before cropping.
        edge_hw: (H_edge, W_edge) rows / columns cropped from each side.

    Returns:
        (..., 4) intrinsics of the cropped image: fx, cx scaled by W_resized / W, fy, cy by
        H_resized / H, then cx −= W_edge, cy −= H_edge.
    """
    (h, w), (hr, wr), (eh, ew) = raw_hw, resized_hw, edge_hw
    out = scale_intrinsics(intrinsics, wr / w, hr / h)
    return out - jnp.asarray([0.0, 0.0, ew, eh], out.dtype)
