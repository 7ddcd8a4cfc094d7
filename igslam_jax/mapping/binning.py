"""Static-shape tile binning: per tile, the K nearest Gaussians whose tile rectangle covers it.

Semantics of Inria's rectangle (specs/mapping.md 2.3 step 8): with p = centre - 0.5 (integer
pixel-centre convention) and radius r, the covered tiles are x in [floor((p.x - r)/tile),
floor((p.x + r + tile - 1)/tile)) clamped to [0, Gx], same for y.

Algorithm (no tiles x G work; specs/mapping.md 4.2): rank the Gaussians by depth once, emit one
(tile, rank) pair per covered tile into a static buffer of `max_pairs` slots in rank order
(`jnp.repeat`), sort the packed int32 keys tile * G + rank (int32 sorts are ~8x faster than float
or multi-operand sorts on XLA:CPU), and read each tile's first K entries. Exact per-tile depth order
(ties by slot index, as a stable radix sort of Inria's keys).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TileBins:
    """Dense per-tile candidate lists, front to back. Tiles are numbered ty * Gx + tx."""

    ids: jax.Array  # (n_tiles, K) int32 Gaussian slot per candidate (0 where padding)
    mask: jax.Array  # (n_tiles, K) bool candidate is real
    counts: jax.Array  # (n_tiles,) int32 number of Gaussians whose rectangle covers the tile
    overflow: jax.Array  # () int32 tiles rendered with fewer candidates than cover them
    radii: jax.Array  # (G,) int32 input radii, zeroed where the rectangle is empty


def tile_grid(width: int, height: int, tile: int) -> tuple[int, int]:
    """(Gx, Gy): number of tile columns and rows covering the image."""
    return -(-width // tile), -(-height // tile)


def default_max_pairs(capacity: int, n_tiles: int, k_tile: int) -> int:
    """Pair-buffer size: >= n_tiles * K (so no tile overflowing => no pair dropped), >= 4 G."""
    return min(capacity * n_tiles, max(n_tiles * k_tile, 4 * capacity))


def tile_rects(
    means2d: jax.Array, radii: jax.Array, *, width: int, height: int, tile: int
) -> jax.Array:
    """(G, 2) centres and (G,) radii -> (G, 4) int32 tile rectangles (x0, y0, x1, y1), end-exclusive."""
    gx, gy = tile_grid(width, height, tile)
    p = lax.stop_gradient(means2d) - 0.5
    r = radii.astype(p.dtype)[:, None]
    hi = jnp.array([gx, gy], p.dtype)
    lo_t = jnp.clip(jnp.floor((p - r) / tile), 0, hi)
    hi_t = jnp.clip(jnp.floor((p + r + tile - 1) / tile), 0, hi)
    rect = jnp.concatenate([lo_t, hi_t], -1)
    return jnp.where(radii[:, None] > 0, rect, 0).astype(jnp.int32)


def bin_gaussians(
    means2d: jax.Array,
    radii: jax.Array,
    depths: jax.Array,
    *,
    width: int,
    height: int,
    tile: int,
    k_tile: int,
    max_pairs: int,
) -> TileBins:
    """Per-tile front-to-back candidate lists of at most `k_tile` Gaussians.

    Args:
        means2d: (G, 2) projected centres, pixel units.
        radii: (G,) int32 screen radii, 0 = culled.
        depths: (G,) camera z (sort key).
        width, height, tile, k_tile, max_pairs: static sizes.

    Returns:
        `TileBins`. `overflow` counts tiles whose list is incomplete: more than `k_tile` covering
        Gaussians (they keep the K nearest), or pairs beyond `max_pairs` dropped (farthest first).
    """
    g = radii.shape[0]
    gx, gy = tile_grid(width, height, tile)
    n_tiles = gx * gy
    rect = tile_rects(means2d, radii, width=width, height=height, tile=tile)
    w = rect[:, 2] - rect[:, 0]
    h = rect[:, 3] - rect[:, 1]
    n_pairs_g = w * h  # (G,) tiles covered
    radii = jnp.where(n_pairs_g > 0, radii, 0)

    # Exact covering counts per tile from a 2D difference array (independent of max_pairs).
    on = (n_pairs_g > 0).astype(jnp.int32)
    diff = jnp.zeros((gy + 1, gx + 1), jnp.int32)
    diff = diff.at[rect[:, 1], rect[:, 0]].add(on)
    diff = diff.at[rect[:, 1], rect[:, 2]].add(-on)
    diff = diff.at[rect[:, 3], rect[:, 0]].add(-on)
    diff = diff.at[rect[:, 3], rect[:, 2]].add(on)
    counts = jnp.cumsum(jnp.cumsum(diff, 0), 1)[:gy, :gx].reshape(n_tiles)

    # Emit pairs in depth order: slot order[i] is the i-th nearest.
    key_depth = jnp.where(radii > 0, lax.stop_gradient(depths), jnp.inf)
    order = jnp.argsort(key_depth).astype(jnp.int32)  # (G,) rank -> slot
    n_sorted = n_pairs_g[order]
    start = jnp.cumsum(n_sorted) - n_sorted  # (G,) first pair of each rank
    total = start[-1] + n_sorted[-1]
    rank = jnp.repeat(jnp.arange(g, dtype=jnp.int32), n_sorted, total_repeat_length=max_pairs)
    pair = jnp.arange(max_pairs, dtype=jnp.int32)
    local = pair - start[rank]
    slot = order[rank]
    w_s = jnp.maximum(w[slot], 1)
    tx = rect[slot, 0] + local % w_s
    ty = rect[slot, 1] + local // w_s
    tile_id = jnp.where(pair < total, ty * gx + tx, n_tiles)

    if (n_tiles + 1) * g < 2**31:
        keys = jnp.sort(tile_id * g + rank)
        sorted_tile, sorted_rank = keys // g, keys % g
    else:
        sorted_tile, sorted_rank = lax.sort((tile_id, rank), num_keys=2)
    first = jnp.searchsorted(sorted_tile, jnp.arange(n_tiles + 1, dtype=jnp.int32)).astype(
        jnp.int32
    )
    present = first[1:] - first[:-1]  # (n_tiles,) pairs that made it into the buffer

    k = jnp.arange(k_tile, dtype=jnp.int32)
    mask = k[None, :] < present[:, None]
    idx = jnp.minimum(first[:-1, None] + k[None, :], max_pairs - 1)
    ids = jnp.where(mask, order[sorted_rank[idx]], 0)
    overflow = jnp.sum(jnp.minimum(present, k_tile) < counts).astype(jnp.int32)
    return TileBins(ids=ids, mask=mask, counts=counts, overflow=overflow, radii=radii)
