"""All-pairs correlation pyramid and its radius-r bilinear lookup (tracking spec §3.2).

Generic over the feature source: the DROID network feeds `fnet` features (C = 128, `scale` =
1/16 as the reference), the weight-free matcher can feed any (E, h, w, C) features.

Shapes (per level l, target size h_l = h // 2^l, w_l = w // 2^l):
    pyramid[l]: (E, h, w, h_l, w_l) — source pixel (y, x), then target position (y', x').
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Pyramid = tuple[jax.Array, ...]


def corr_pyramid(
    fmap1: jax.Array, fmap2: jax.Array, levels: int = 4, scale: float = 1.0 / 16.0
) -> Pyramid:
    """Correlation volume of every source pixel with every target pixel, and its pooled levels.

    Level 0 is `V(p, q) = scale·⟨fmap1(p), fmap2(q)⟩`; level l+1 is a 2×2 average pool with
    stride 2 of level l over the target dims only (floor for odd sizes).

    Args:
        fmap1: (E, h, w, C) source features.
        fmap2: (E, h, w, C) target features.
        levels: number of pyramid levels.
        scale: multiplier of the dot product (DROID: (1/4)² = 1/16, independent of C).

    Returns:
        Tuple of `levels` arrays, level l of shape (E, h, w, h // 2^l, w // 2^l).
    """
    vol = jnp.einsum("eyxc,euvc->eyxuv", fmap1, fmap2) * scale
    out = [vol]
    for _ in range(levels - 1):
        e, h, w, hl, wl = vol.shape
        hl2, wl2 = hl // 2, wl // 2
        vol = vol[..., : 2 * hl2, : 2 * wl2].reshape(e, h, w, hl2, 2, wl2, 2).mean(axis=(4, 6))
        out.append(vol)
    return tuple(out)


def _lookup_level(vol: jax.Array, coords: jax.Array, radius: int) -> jax.Array:
    """Bilinear samples of one level on the (2r+1)² integer-offset grid around `coords`.

    Args:
        vol: (E, h, w, hl, wl) one pyramid level.
        coords: (E, h, w, 2) sample centres (x, y) in this level's pixel units.
        radius: r.

    Returns:
        (E, h, w, (2r+1)²), channel (ox+r)·(2r+1) + (oy+r), zero outside the volume.
    """
    e, h, w, hl, wl = vol.shape
    r = radius
    # Every sample shares the fractional part of the centre; clamping far outside the volume
    # keeps the integer cast safe and still yields all-zero samples.
    cx = jnp.clip(coords[..., 0], -(r + 2.0), wl + r + 1.0)
    cy = jnp.clip(coords[..., 1], -(r + 2.0), hl + r + 1.0)
    x0, y0 = jnp.floor(cx), jnp.floor(cy)
    fx, fy = (cx - x0)[..., None, None], (cy - y0)[..., None, None]  # (E, h, w, 1, 1)
    offs = jnp.arange(-r, r + 2)  # 2r+2 integer taps per axis
    xi = x0.astype(jnp.int32)[..., None] + offs  # (E, h, w, 2r+2)
    yi = y0.astype(jnp.int32)[..., None] + offs
    inside = ((xi >= 0) & (xi < wl))[..., :, None] & ((yi >= 0) & (yi < hl))[..., None, :]
    flat = jnp.clip(yi, 0, hl - 1)[..., None, :] * wl + jnp.clip(xi, 0, wl - 1)[..., :, None]
    # taps[..., i, j] = V(y0 + offs[j], x0 + offs[i]): x slow, y fast.
    taps = jnp.take_along_axis(
        vol.reshape(e, h, w, hl * wl), flat.reshape(e, h, w, -1), axis=-1
    ).reshape(flat.shape)
    taps = jnp.where(inside, taps, 0.0)
    out = (
        (1 - fx) * (1 - fy) * taps[..., :-1, :-1]
        + fx * (1 - fy) * taps[..., 1:, :-1]
        + (1 - fx) * fy * taps[..., :-1, 1:]
        + fx * fy * taps[..., 1:, 1:]
    )
    return out.reshape(e, h, w, (2 * r + 1) ** 2)


def corr_lookup(pyramid: Pyramid, coords: jax.Array, radius: int = 3) -> jax.Array:
    """Sample every pyramid level around the reprojected coordinates.

    At level l the centre is `coords / 2^l`; offsets ox, oy ∈ {−r..r} are sampled bilinearly
    with zero padding (as `grid_sample(align_corners=True, padding_mode='zeros')` in pixel units).

    Args:
        pyramid: from `corr_pyramid`, level l of shape (E, h, w, h_l, w_l).
        coords: (E, h, w, 2) reprojection (x, y) of each source pixel into the target frame, in
            1/8-resolution pixels.
        radius: r (DROID: 3).

    Returns:
        (E, h, w, levels·(2r+1)²): level-major; within a level channel (ox+r)·(2r+1) + (oy+r),
        i.e. x offset slow and y offset fast (the order `update.corr_encoder.0` expects).
    """
    coords = coords.astype(pyramid[0].dtype)
    return jnp.concatenate(
        [_lookup_level(vol, coords / 2**lvl, radius) for lvl, vol in enumerate(pyramid)], axis=-1
    )
