"""Static-shape binning: per compositing block, the K nearest Gaussians that can reach it.

Semantics of Inria's tile rectangle (its preprocess `getRect`): with p the projected centre
(pixel centres at integer coordinates) and radius r, the covered tiles are x in [floor((p.x - r)/tile),
floor((p.x + r + tile - 1)/tile)) clamped to [0, Gx], same for y. A pixel is composited over a
Gaussian only if its tile is in that rectangle.

Compositing runs on smaller blocks (block x block pixels, block dividing tile). A block lists a
Gaussian only if (a) the block lies in the Gaussian's tile rectangle and (b) the block meets the
box where alpha >= 1/255 is possible (`Projection.extents`). (b) drops only pairs whose every
pixel the compositor would skip, so the image is exactly Inria's whenever no block overflows,
while blocks hold 2-4x fewer candidates than 16 x 16 tiles (fewer scan steps for the same K).

Algorithm (no tiles x G work, so the cost follows the pairs, not the capacity): rank the Gaussians by depth once, emit one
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
    """Dense per-block candidate lists, front to back. Blocks are numbered by * Bx + bx."""

    ids: jax.Array  # (n_blocks, K) int32 Gaussian slot per candidate (0 where padding)
    mask: jax.Array  # (n_blocks, K) bool candidate is real
    counts: jax.Array  # (n_blocks,) int32 number of Gaussians listed for the block (before K)
    overflow: jax.Array  # () int32 blocks rendered with fewer candidates than they list
    radii: jax.Array  # (G,) int32 input radii, zeroed where the tile rectangle is empty


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TilePairs:
    """CSR tile -> Gaussian pairs, front to back inside every tile (the Pallas backend's input)."""

    ids: jax.Array  # (max_pairs,) int32 Gaussian slot of each sorted pair (real below start[-1])
    start: jax.Array  # (n_tiles + 1,) int32 first pair of each tile; start[-1] = pairs kept
    counts: jax.Array  # (n_tiles,) int32 number of Gaussians whose rectangle covers the tile
    radii: jax.Array  # (G,) int32 input radii, zeroed where the rectangle is empty


def tile_grid(width: int, height: int, tile: int) -> tuple[int, int]:
    """(Gx, Gy): number of tile (or block) columns and rows covering the image."""
    return -(-width // tile), -(-height // tile)


def default_max_pairs(capacity: int, n_blocks: int, k_tile: int) -> int:
    """Pair-buffer size: >= n_blocks * K (so no block overflowing => no pair dropped), >= 8 G."""
    return min(capacity * n_blocks, max(n_blocks * k_tile, 8 * capacity))


def tile_rects(
    means2d: jax.Array, radii: jax.Array, *, width: int, height: int, tile: int
) -> jax.Array:
    """(G, 2) centres and (G,) radii -> (G, 4) int32 tile rectangles (x0, y0, x1, y1), end-exclusive."""
    gx, gy = tile_grid(width, height, tile)
    p = lax.stop_gradient(means2d)
    r = radii.astype(p.dtype)[:, None]
    hi = jnp.array([gx, gy], p.dtype)
    lo_t = jnp.clip(jnp.floor((p - r) / tile), 0, hi)
    hi_t = jnp.clip(jnp.floor((p + r + tile - 1) / tile), 0, hi)
    rect = jnp.concatenate([lo_t, hi_t], -1)
    return jnp.where(radii[:, None] > 0, rect, 0).astype(jnp.int32)


def stable_argsort(x: jax.Array) -> jax.Array:
    """`jnp.argsort(x, stable=True)` of a (G,) float32 vector from single-operand int32 sorts.

    XLA:CPU sorts one int32 operand several times faster than a key with an index (16384
    depths: 2.4 vs 6.1 ms): the floats become order-preserving int32 (-0.0 as +0.0, NaN last),
    their sort and `searchsorted` give each element the number of smaller keys, and sorting
    rank * G + index orders equal keys by index. Other dtypes (float64 renders) and G >= 65536
    use `jnp.argsort`. Returns (G,) int32.
    """
    g = x.shape[0]
    if x.dtype != jnp.float32 or g * g >= 2**32:
        return jnp.argsort(x, stable=True).astype(jnp.int32)
    x = jnp.where(jnp.isnan(x), jnp.nan, jnp.where(x == 0, 0.0, x))
    bits = lax.bitcast_convert_type(x, jnp.int32)
    key = bits ^ ((bits >> 31) & 0x7FFFFFFF)  # sign-magnitude -> two's complement order
    rank = jnp.searchsorted(jnp.sort(key), key, side="left").astype(jnp.int32)
    idx = jnp.arange(g, dtype=jnp.int32)
    if g * g < 2**31:
        return jnp.sort(rank * g + idx) % g
    packed = rank.astype(jnp.uint32) * jnp.uint32(g) + idx.astype(jnp.uint32)
    return (jnp.sort(packed) % jnp.uint32(g)).astype(jnp.int32)


def _sorted_pairs(rect, depths, *, n_cols: int, n_rows: int, max_pairs: int):
    """Pairs (cell, Gaussian) for every cell of every rectangle, sorted by cell then depth.

    Args:
        rect: (G, 4) int32 cell rectangles (x0, y0, x1, y1), end-exclusive (empty = culled).
        depths: (G,) camera z (sort key).
        n_cols, n_rows, max_pairs: static sizes.

    Returns:
        ids (max_pairs,) slots of the sorted pairs, start (n_cells + 1,) CSR offsets,
        counts (n_cells,) exact number of rectangles covering each cell (independent of
        max_pairs; pairs beyond it are dropped farthest first).
    """
    g = rect.shape[0]
    n_cells = n_cols * n_rows
    w = rect[:, 2] - rect[:, 0]
    n_pairs_g = w * (rect[:, 3] - rect[:, 1])  # (G,) cells covered

    # Exact counts per cell from a 2D difference array.
    on = (n_pairs_g > 0).astype(jnp.int32)
    diff = jnp.zeros((n_rows + 1, n_cols + 1), jnp.int32)
    diff = diff.at[rect[:, 1], rect[:, 0]].add(on)
    diff = diff.at[rect[:, 1], rect[:, 2]].add(-on)
    diff = diff.at[rect[:, 3], rect[:, 0]].add(-on)
    diff = diff.at[rect[:, 3], rect[:, 2]].add(on)
    counts = jnp.cumsum(jnp.cumsum(diff, 0), 1)[:n_rows, :n_cols].reshape(n_cells)

    # Emit pairs in depth order: slot order[i] is the i-th nearest.
    key_depth = jnp.where(n_pairs_g > 0, lax.stop_gradient(depths), jnp.inf)
    order = stable_argsort(key_depth)  # (G,) rank -> slot
    n_sorted = n_pairs_g[order]
    start = jnp.cumsum(n_sorted) - n_sorted  # (G,) first pair of each rank
    total = start[-1] + n_sorted[-1]
    rank = jnp.repeat(jnp.arange(g, dtype=jnp.int32), n_sorted, total_repeat_length=max_pairs)
    pair = jnp.arange(max_pairs, dtype=jnp.int32)
    local = pair - start[rank]
    slot = order[rank]
    w_s = jnp.maximum(w[slot], 1)
    cx = rect[slot, 0] + local % w_s
    cy = rect[slot, 1] + local // w_s
    cell = jnp.where(pair < total, cy * n_cols + cx, n_cells)

    if (n_cells + 1) * g < 2**31:
        keys = jnp.sort(cell * g + rank)
        sorted_cell, sorted_rank = keys // g, keys % g
    else:
        sorted_cell, sorted_rank = lax.sort((cell, rank), num_keys=2)
    first = jnp.searchsorted(sorted_cell, jnp.arange(n_cells + 1, dtype=jnp.int32))
    return order[sorted_rank], first.astype(jnp.int32), counts


def _live_radii(means2d, radii, *, width: int, height: int, tile: int):
    """Tile rectangles (G, 4) and radii zeroed where the rectangle is empty (Inria's cull)."""
    rect = tile_rects(means2d, radii, width=width, height=height, tile=tile)
    empty = (rect[:, 2] <= rect[:, 0]) | (rect[:, 3] <= rect[:, 1])
    return rect, jnp.where(empty, 0, radii)


def sort_pairs(
    means2d: jax.Array,
    radii: jax.Array,
    depths: jax.Array,
    *,
    width: int,
    height: int,
    tile: int,
    max_pairs: int,
) -> TilePairs:
    """All (tile, Gaussian) pairs in a static buffer, sorted by tile then depth.

    Args:
        means2d: (G, 2) projected centres, pixel units.
        radii: (G,) int32 screen radii, 0 = culled.
        depths: (G,) camera z (sort key).
        width, height, tile, max_pairs: static sizes.

    Returns:
        `TilePairs`; pairs beyond `max_pairs` are dropped, farthest first.
    """
    gx, gy = tile_grid(width, height, tile)
    rect, radii = _live_radii(means2d, radii, width=width, height=height, tile=tile)
    ids, start, counts = _sorted_pairs(rect, depths, n_cols=gx, n_rows=gy, max_pairs=max_pairs)
    return TilePairs(ids=ids, start=start, counts=counts, radii=radii)


def block_rects(
    means2d: jax.Array,
    tile_rect: jax.Array,
    extents: jax.Array,
    *,
    width: int,
    height: int,
    tile: int,
    block: int,
) -> jax.Array:
    """(G, 4) int32 block rectangles (x0, y0, x1, y1), end-exclusive: tile rect ∩ alpha box.

    Args:
        means2d: (G, 2) centres; tile_rect: (G, 4) from `tile_rects` (empty = culled);
        extents: (G, 2) alpha >= 1/255 box half sizes (< 0: nowhere).
    """
    bx, by = tile_grid(width, height, block)
    rect = jnp.minimum(tile_rect * (tile // block), jnp.array([bx, by, bx, by]))
    c = lax.stop_gradient(means2d)  # pixel i lies in block floor(i / block)
    hi = jnp.array([bx, by], c.dtype)
    lo_e = jnp.clip(jnp.floor((c - extents) / block), 0, hi).astype(jnp.int32)
    hi_e = jnp.clip(jnp.floor((c + extents) / block) + 1, 0, hi).astype(jnp.int32)
    lo = jnp.maximum(rect[:, :2], lo_e)
    up = jnp.maximum(jnp.minimum(rect[:, 2:], hi_e), lo)
    return jnp.where((extents[:, :1] >= 0), jnp.concatenate([lo, up], -1), 0)


def bin_gaussians(
    means2d: jax.Array,
    radii: jax.Array,
    depths: jax.Array,
    extents: jax.Array,
    *,
    width: int,
    height: int,
    tile: int,
    block: int,
    k_tile: int,
    max_pairs: int,
) -> TileBins:
    """Per-block front-to-back candidate lists of at most `k_tile` Gaussians.

    Args:
        means2d: (G, 2) projected centres, pixel units.
        radii: (G,) int32 screen radii, 0 = culled.
        depths: (G,) camera z (sort key).
        extents: (G, 2) half sizes of the alpha >= 1/255 box (< 0: nowhere).
        width, height, tile, block, k_tile, max_pairs: static sizes (block divides tile).

    Returns:
        `TileBins`. `overflow` counts blocks whose list is incomplete: more than `k_tile`
        Gaussians (they keep the K nearest), or pairs beyond `max_pairs` dropped (farthest first).
    """
    bx, by = tile_grid(width, height, block)
    tile_rect, radii = _live_radii(means2d, radii, width=width, height=height, tile=tile)
    rect = block_rects(
        means2d, tile_rect, extents, width=width, height=height, tile=tile, block=block
    )
    pair_ids, first, counts = _sorted_pairs(rect, depths, n_cols=bx, n_rows=by, max_pairs=max_pairs)
    present = first[1:] - first[:-1]  # (n_blocks,) pairs that made it into the buffer
    k = jnp.arange(k_tile, dtype=jnp.int32)
    mask = k[None, :] < present[:, None]
    idx = jnp.minimum(first[:-1, None] + k[None, :], max_pairs - 1)
    ids = jnp.where(mask, pair_ids[idx], 0)
    overflow = jnp.sum(jnp.minimum(present, k_tile) < counts).astype(jnp.int32)
    return TileBins(ids=ids, mask=mask, counts=counts, overflow=overflow, radii=radii)
