"""All-pairs correlation pyramid and its radius-r bilinear lookup, as DROID's CUDA `corr` kernels.

Generic over the feature source: the DROID network feeds `fnet` features (C = 128, `scale` =
1/16 as the reference), the weight-free matcher can feed any (E, h, w, C) features.

Shapes (per level l, target size h_l = h // 2^l, w_l = w // 2^l):
    pyramid[l]: (E, h, w, h_l, w_l) — source pixel (y, x), then target position (y', x').
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Pyramid = tuple[jax.Array, ...]


def avg_pool2(fmap: jax.Array) -> jax.Array:
    """2×2 average pool with stride 2 (floor): (E, h, w, C) -> (E, h//2, w//2, C)."""
    e, h, w, c = fmap.shape
    h2, w2 = h // 2, w // 2
    return fmap[:, : 2 * h2, : 2 * w2].reshape(e, h2, 2, w2, 2, c).mean(axis=(2, 4))


def corr_pyramid(
    fmap1: jax.Array, fmap2: jax.Array, levels: int = 4, scale: float = 1.0 / 16.0
) -> Pyramid:
    """Correlation volume of every source pixel with every target pixel, and its pooled levels.

    Level 0 is `V(p, q) = scale·⟨fmap1(p), fmap2(q)⟩`; level l+1 is a 2×2 average pool with
    stride 2 of level l over the target dims only (floor for odd sizes). Pooling commutes with
    the dot product, so level l is computed as the correlation with the 2^l-pooled `fmap2`
    (cheaper than pooling the volume, same values up to float rounding).

    Args:
        fmap1: (E, h, w, C) source features.
        fmap2: (E, h, w, C) target features.
        levels: number of pyramid levels.
        scale: multiplier of the dot product (DROID: (1/4)² = 1/16, independent of C).

    Returns:
        Tuple of `levels` arrays, level l of shape (E, h, w, h // 2^l, w // 2^l).
    """
    f1 = fmap1 * scale  # scaling the small operand, not the (h·w)² volume
    out, f2 = [], fmap2
    for lvl in range(levels):
        if lvl:
            f2 = avg_pool2(f2)
        out.append(jnp.einsum("eyxc,euvc->eyxuv", f1, f2))
    return tuple(out)


def _taps(coords: jax.Array, hl: int, wl: int, r: int) -> tuple[jax.Array, ...]:
    """Integer taps of the bilinear samples on the (2r+1)² offset grid around `coords`.

    Every sample shares the fractional part of the centre, so the (2r+1)² bilinear samples need
    only the (2r+2)² integer positions from floor(centre) − r to floor(centre) + r + 1.

    Args:
        coords: (E, h, w, 2) centres (x, y) in level pixels.
        hl, wl: level size.
        r: radius.

    Returns:
        flat: (E, h, w, 2r+2, 2r+2) int index y·wl + x into the level, [i, j] = (x tap i, y tap j);
        inside: same shape, bool, tap inside the level;
        fx, fy: (E, h, w, 1, 1) fractional parts.
    """
    # Clamping far outside the level keeps the integer cast safe and still gives all-zero taps.
    cx = jnp.clip(coords[..., 0], -(r + 2.0), wl + r + 1.0)
    cy = jnp.clip(coords[..., 1], -(r + 2.0), hl + r + 1.0)
    x0, y0 = jnp.floor(cx), jnp.floor(cy)
    fx, fy = (cx - x0)[..., None, None], (cy - y0)[..., None, None]
    offs = jnp.arange(-r, r + 2)
    xi = x0.astype(jnp.int32)[..., None] + offs  # (E, h, w, 2r+2)
    yi = y0.astype(jnp.int32)[..., None] + offs
    inside = ((xi >= 0) & (xi < wl))[..., :, None] & ((yi >= 0) & (yi < hl))[..., None, :]
    flat = jnp.clip(yi, 0, hl - 1)[..., None, :] * wl + jnp.clip(xi, 0, wl - 1)[..., :, None]
    return flat, inside, fx, fy


def _combine(taps: jax.Array, fx: jax.Array, fy: jax.Array) -> jax.Array:
    """(E, h, w, 2r+2, 2r+2) tap values [x, y] -> (E, h, w, (2r+1)²) bilinear samples, x slow."""
    out = (
        (1 - fx) * (1 - fy) * taps[..., :-1, :-1]
        + fx * (1 - fy) * taps[..., 1:, :-1]
        + (1 - fx) * fy * taps[..., :-1, 1:]
        + fx * fy * taps[..., 1:, 1:]
    )
    return out.reshape(*out.shape[:-2], -1)


def _lookup_level(vol: jax.Array, coords: jax.Array, radius: int) -> jax.Array:
    """Bilinear samples of one level: vol (E, h, w, hl, wl), coords (E, h, w, 2) in level pixels.

    Returns:
        (E, h, w, (2r+1)²), channel (ox+r)·(2r+1) + (oy+r), zero outside the volume.
    """
    e, h, w, hl, wl = vol.shape
    flat, inside, fx, fy = _taps(coords, hl, wl, radius)
    taps = jnp.take_along_axis(
        vol.reshape(e, h, w, hl * wl), flat.reshape(e, h, w, -1), axis=-1
    ).reshape(flat.shape)
    return _combine(jnp.where(inside, taps, 0.0), fx, fy)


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


def corr_lookup_onthefly(
    fmap1: jax.Array,
    fmap2: jax.Array,
    coords: jax.Array,
    levels: int = 4,
    radius: int = 3,
    scale: float = 1.0 / 16.0,
) -> jax.Array:
    """`corr_lookup(corr_pyramid(fmap1, fmap2), coords)` without building the volume.

    Memory-light variant (DROID's `AltCorrBlock`): pooling commutes with the dot product, so level
    l correlates `fmap1` with the 2^l-pooled `fmap2` at the (2r+2)² integer taps around each
    centre, one tap at a time (peak memory O(E·h·w·C) instead of O(E·(h·w)²)).

    Args:
        fmap1: (E, h, w, C) source features.
        fmap2: (E, h, w, C) target features.
        coords: (E, h, w, 2) reprojection (x, y) into the target frame, 1/8-resolution pixels.
        levels, radius, scale: as `corr_pyramid` / `corr_lookup`.

    Returns:
        (E, h, w, levels·(2r+1)²), same values and channel order as `corr_lookup`.
    """
    e, h, w, c = fmap1.shape
    coords = coords.astype(fmap1.dtype)
    f1 = fmap1.reshape(e, h * w, c) * scale
    out, f2 = [], fmap2
    for lvl in range(levels):
        if lvl:
            f2 = avg_pool2(f2)
        hl, wl = f2.shape[1:3]
        flat, inside, fx, fy = _taps(coords / 2**lvl, hl, wl, radius)
        f2flat = f2.reshape(e, hl * wl, c)
        idx = jnp.moveaxis(flat.reshape(e, h * w, -1), -1, 0)  # (T, E, h·w)

        def tap(_, ix, f2flat=f2flat):
            g = jnp.take_along_axis(f2flat, ix[..., None], axis=1)  # (E, h·w, C)
            return None, jnp.sum(f1 * g, axis=-1)

        _, taps = jax.lax.scan(tap, None, idx)  # (T, E, h·w)
        taps = jnp.moveaxis(taps, 0, -1).reshape(flat.shape)
        out.append(_combine(jnp.where(inside, taps, 0.0), fx, fy))
    return jnp.concatenate(out, axis=-1)
