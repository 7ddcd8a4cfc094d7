"""Upsampling of 1/8-resolution maps to full resolution.

`convex_upsample` is DROID's `cvx_upsample`: every full-resolution pixel is a
softmax-weighted convex combination of the 3×3 coarse neighbourhood around its coarse pixel, with
zero padding outside the image (so borders shrink toward 0, as in the reference). The mask comes
from the update operator's GraphAgg (`upmask`, 576 = 9·8·8 channels for factor 8).

`bilinear_upsample` is the plain mask-free upsampling. It follows the BA grid convention: coarse
pixel (u, v) sits at full-resolution coordinate (8u, 8v), so full pixel X samples coarse
coordinate X/8, clamped to the coarse image.

`confidence_upsample` is the weight-free matcher's default: a normalised convolution on the
same grid convention. Full pixel X averages the 4 x 4 coarse pixels around X/8 with weights
exp(-|X/8 - q|² / 2 sigma²) times a per-coarse-pixel confidence (and, optionally, a colour
similarity to a guide image, as joint bilateral upsampling), so a BA point that no edge
constrains (its disparity slid to the clamp, its variance huge) gets no say in its neighbours'
depth, where bilinear interpolation spreads it over 16 x 16 pixels.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax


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


UPSAMPLE_TAPS = 4  # coarse taps per axis of `confidence_upsample`
UPSAMPLE_SIGMA = 0.6  # its spatial Gaussian sigma, in coarse pixels


def confidence_upsample(
    x: jax.Array,
    confidence: jax.Array,
    guide: jax.Array | None = None,
    *,
    factor: int = 8,
    sigma: float = UPSAMPLE_SIGMA,
    sigma_color: float = 0.1,
) -> jax.Array:
    """Confidence-weighted (optionally joint bilateral) upsampling on the BA grid convention.

    Full pixel X = (Xx, Xy) gets sum_q w_q x_q / sum_q w_q over the 4 x 4 coarse pixels q around
    X / factor (those inside the coarse image), with
    w_q = exp(-|X / factor - q|² / (2 sigma²)) · confidence_q
    [· exp(-|guide(X) - guide(factor q)|² / (2 sigma_color²)) with a guide].

    Args:
        x: (..., h, w) coarse map (several maps: stack them on a trailing axis of size C and
            pass (..., h, w, C); the weights are shared).
        confidence: (..., h, w) non-negative weight of each coarse pixel.
        guide: optional (..., factor·h, factor·w, G) guide image (colour in [0, 1]).
        factor: static upsampling factor f; sigma, sigma_color: static.

    Returns:
        (..., f·h, f·w) or (..., f·h, f·w, C), matching `x`.
    """
    scalar = x.ndim == confidence.ndim
    if scalar:
        x = x[..., None]
    h, w = confidence.shape[-2:]
    ty = jnp.arange(factor * h, dtype=jnp.float32) / factor  # coarse coordinate of each row
    tx = jnp.arange(factor * w, dtype=jnp.float32) / factor
    log_conf = jnp.log(jnp.maximum(confidence, 1e-30))
    at_grid = None if guide is None else guide[..., ::factor, ::factor, :]  # (..., h, w, G)

    def taps():
        """(log weight (..., f·h, f·w), row index (f·h, 1), column index (1, f·w)) per tap."""
        lo = 1 - UPSAMPLE_TAPS // 2
        for a in range(lo, lo + UPSAMPLE_TAPS):
            iy = jnp.floor(ty).astype(jnp.int32) + a
            ly = jnp.where((iy >= 0) & (iy < h), -((ty - iy) ** 2) / (2 * sigma**2), -jnp.inf)
            iy = jnp.clip(iy, 0, h - 1)[:, None]
            for b in range(lo, lo + UPSAMPLE_TAPS):
                ix = jnp.floor(tx).astype(jnp.int32) + b
                lx = jnp.where((ix >= 0) & (ix < w), -((tx - ix) ** 2) / (2 * sigma**2), -jnp.inf)
                ix = jnp.clip(ix, 0, w - 1)[None, :]
                logw = ly[:, None] + lx[None, :] + log_conf[..., iy, ix]
                if guide is not None:
                    diff = guide - at_grid[..., iy, ix, :]
                    logw = logw - jnp.sum(diff * diff, -1) / (2 * sigma_color**2)
                yield logw, iy, ix

    # weights relative to each pixel's largest (a constant per pixel: the same average, and no
    # underflow of every tap where colours differ)
    top = lax.stop_gradient(functools.reduce(jnp.maximum, (t[0] for t in taps())))
    num, den = 0.0, 0.0
    for logw, iy, ix in taps():
        wt = jnp.exp(jnp.where(jnp.isfinite(logw), logw - top, -jnp.inf))
        num = num + wt[..., None] * x[..., iy, ix, :]
        den = den + wt
    up = num / den[..., None]
    return up[..., 0] if scalar else up
