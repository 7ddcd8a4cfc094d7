"""Keyframe image pyramid (coarse-to-fine mapping levels, as the official IG-SLAM code).

Level sizes follow the official code: repeated x0.8 with int truncation (640x320 -> 512x256 ->
409x204); a scale that is not a power of 0.8 uses int(size * scale) directly. Resizing is
bilinear with half-pixel centres and no antialiasing (torch `interpolate(mode="bilinear",
align_corners=False)`, which torchvision 0.13 uses for tensors). `level_intrinsics` scales K by
the level's true size ratio with the half-pixel correction that this resize implies (pixel
centres at integer coordinates at every level); the official code multiplies K by the nominal
scale, which puts its coarse levels a fraction of a pixel off their images.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

PYRAMID_FACTOR = 0.8


def level_index(scale: float) -> int:
    """l such that scale = 0.8**l (rounded); -1 if the scale is not a power of 0.8."""
    l = round(math.log(scale) / math.log(PYRAMID_FACTOR))
    return l if abs(PYRAMID_FACTOR**l - scale) < 1e-6 else -1


def level_size(height: int, width: int, scale: float) -> tuple[int, int]:
    """(height, width) of the pyramid level with nominal `scale` (static Python ints)."""
    l = level_index(scale)
    if l < 0:
        return int(height * scale), int(width * scale)
    for _ in range(l):
        height, width = int(height * PYRAMID_FACTOR), int(width * PYRAMID_FACTOR)
    return height, width


def level_intrinsics(
    intrinsics: jax.Array, full: tuple[int, int], level: tuple[int, int]
) -> jax.Array:
    """Intrinsics of a `resize_bilinear` level.

    The resize samples full-resolution coordinate (x + 0.5) W / w - 0.5 for level pixel x, so a
    point at full-resolution pixel X sits at level pixel (X + 0.5) w / W - 0.5.

    Args:
        intrinsics: (..., 4) fx, fy, cx, cy at the full size.
        full: static (H, W) full size; level: static (h, w) level size.

    Returns:
        (..., 4) the level's fx, fy, cx, cy.
    """
    sy, sx = level[0] / full[0], level[1] / full[1]
    s = jnp.array([sx, sy, sx, sy], jnp.float32)
    shift = jnp.array([0.0, 0.0, 0.5 * sx - 0.5, 0.5 * sy - 0.5], jnp.float32)
    return intrinsics * s + shift


def _axis_weights(n_in: int, n_out: int) -> tuple[jax.Array, jax.Array, jax.Array]:
    """torch align_corners=False source indices (i0, i1) and weights of i1 along one axis."""
    src = (jnp.arange(n_out, dtype=jnp.float32) + 0.5) * (n_in / n_out) - 0.5
    src = jnp.maximum(src, 0.0)
    i0 = jnp.minimum(jnp.floor(src).astype(jnp.int32), n_in - 1)
    i1 = jnp.minimum(i0 + 1, n_in - 1)
    return i0, i1, src - i0


def resize_bilinear(img: jax.Array, height: int, width: int) -> jax.Array:
    """Bilinear resize of (H, W, ...) to (height, width, ...), half-pixel, no antialias."""
    if img.shape[:2] == (height, width):
        return img
    y0, y1, wy = _axis_weights(img.shape[0], height)
    x0, x1, wx = _axis_weights(img.shape[1], width)
    extra = (1,) * (img.ndim - 2)
    wy = wy.reshape((-1, 1) + extra).astype(img.dtype)
    wx = wx.reshape((1, -1) + extra).astype(img.dtype)
    rows = img[y0] * (1 - wy) + img[y1] * wy
    return rows[:, x0] * (1 - wx) + rows[:, x1] * wx
