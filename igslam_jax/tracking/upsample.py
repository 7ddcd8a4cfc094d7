"""Upsampling of 1/8-resolution maps to full resolution.

`convex_upsample` is DROID's `cvx_upsample`: every full-resolution pixel is a
softmax-weighted convex combination of the 3×3 coarse neighbourhood around its coarse pixel, with
zero padding outside the image (so borders shrink toward 0, as in the reference). The mask comes
from the update operator's GraphAgg (`upmask`, 576 = 9·8·8 channels for factor 8).

`bilinear_upsample` is the mask-free fallback (weight-free matcher). It follows the BA grid
convention: coarse pixel (u, v) sits at full-resolution coordinate (8u, 8v), so full
pixel X samples coarse coordinate X/8, clamped to the coarse image.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def convex_upsample(x: jax.Array, mask: jax.Array, factor: int = 8) -> jax.Array:
    """Convex upsampling with a learned mask (DROID `cvx_upsample`).

    Mask channel `k·f² + a·f + b` is the logit of neighbour k (row-major 3×3, k = (dy+1)·3 + dx+1)
    for output pixel (f·y + a, f·x + b); the softmax runs over k.

    Args:
        x: (..., h, w) or (..., h, w, C) coarse map (C-channel when `x.ndim == mask.ndim`).
        mask: (..., h, w, 9·factor²) logits.
        factor: upsampling factor f.

    Returns:
        (..., f·h, f·w) or (..., f·h, f·w, C), matching the layout of `x`.
    """
    scalar = x.ndim == mask.ndim - 1
    if scalar:
        x = x[..., None]
    *batch, h, w, c = x.shape
    f = factor
    if mask.shape[-1] != 9 * f * f or tuple(mask.shape[-3:-1]) != (h, w):
        raise ValueError(f"mask shape {mask.shape} does not fit x {x.shape} and factor {f}")
    m = jax.nn.softmax(mask.reshape(*mask.shape[:-1], 9, f, f), axis=-3)  # (..., h, w, 9, f, f)
    pad = [(0, 0)] * len(batch) + [(1, 1), (1, 1), (0, 0)]
    xp = jnp.pad(x, pad)
    # neighbours in row-major (dy, dx) order: (..., h, w, 9, C)
    nb = jnp.stack(
        [
            xp[..., 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w, :]
            for dy in (-1, 0, 1)
            for dx in (-1, 0, 1)
        ],
        axis=-2,
    )
    up = jnp.einsum("...kab,...kc->...abc", m, nb)  # (..., h, w, f, f, C)
    up = jnp.moveaxis(up, -4, -3)  # (..., h, f, w, f, C)
    up = up.reshape(*batch, h * f, w * f, c)
    return up[..., 0] if scalar else up


def bilinear_upsample(x: jax.Array, factor: int = 8) -> jax.Array:
    """Bilinear upsampling on the BA grid convention (coarse pixel u ↔ full pixel factor·u).

    Full-resolution pixel X samples coarse coordinate X/factor; coordinates past the last coarse
    pixel are clamped (edge replication).

    Args:
        x: (..., h, w) coarse map; channels-last maps can be upsampled with `jax.vmap` or by moving
            the channel axis first.
        factor: upsampling factor f.

    Returns:
        (..., f·h, f·w).
    """
    h, w = x.shape[-2:]

    def axis_weights(n: int) -> tuple[jax.Array, jax.Array, jax.Array]:
        t = jnp.arange(n * factor, dtype=jnp.float32) / factor
        t = jnp.clip(t, 0.0, n - 1)
        i0 = jnp.floor(t).astype(jnp.int32)
        i1 = jnp.minimum(i0 + 1, n - 1)
        return i0, i1, (t - i0).astype(x.dtype)

    y0, y1, fy = axis_weights(h)
    x0, x1, fx = axis_weights(w)
    rows = x[..., y0, :] * (1 - fy)[:, None] + x[..., y1, :] * fy[:, None]  # (..., f·h, w)
    return rows[..., x0] * (1 - fx) + rows[..., x1] * fx
