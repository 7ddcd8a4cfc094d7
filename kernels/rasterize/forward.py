"""Pallas forward tile compositor (Inria's per-pixel front-to-back loop, one program per tile).

Grid: one program per 16 x 16 tile (a `vmap` over views adds a leading grid axis). A program owns
the tile's P = tile² pixels as vectors and walks its depth-sorted CSR pair range front to back in
chunks of CHUNK records, one record at a time inside a chunk, with the Inria rules of the
reference: alpha = min(0.99, o exp(power)); skip if power > 0 or alpha < 1/255; stop (without
compositing) once T (1 - alpha) < 1e-4. The chunk loop has a dynamic trip count and exits early
once every pixel of the tile is done.

Every output element is written by exactly one program (no atomics): the per-tile pixel blocks,
and the per-pair touch counts of the tile's own range [start[t], start[t + 1]) (records skipped
by the early exit get 0). The last tile also owns the padding slots
after the final range, so a count buffer comes back fully written.

Record layout (rows of `records`, F = 10): mean x, mean y, conic qa, qb, qc, opacity, r, g, b,
depth (the reference's candidate features).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt

from igslam_jax.mapping.reference import ALPHA_MAX, ALPHA_MIN, T_MIN

N_FEATS = 10  # record length (layout in the module docstring)
COMPILER_PARAMS = plt.CompilerParams(num_warps=8, num_stages=1)  # GPU: the Triton backend
CHUNK = 16  # records per early-exit check; also the granularity of the count stores
ZERO_WIDTH = 1024  # lanes per zero-fill store (`zero_fill`)


def padded_pairs(max_pairs: int) -> int:
    """Pair-buffer length E_PAD the kernels use: a multiple of CHUNK plus one spare chunk, so
    every CHUNK-wide masked store starting inside the buffer stays inside it."""
    return -(-max_pairs // CHUNK) * CHUNK + CHUNK


def tile_pixels(t, gx: int, tile: int, width: int, height: int):
    """Pixel centres px, py (P,) float32 and in-image mask (P,) of tile t (tiles ty * gx + tx)."""
    p = jnp.arange(tile * tile, dtype=jnp.int32)
    x = (t % gx) * tile + p % tile
    y = (t // gx) * tile + p // tile
    return x.astype(jnp.float32), y.astype(jnp.float32), (x < width) & (y < height)


class TileRange(NamedTuple):
    """What the program of one tile owns (`tile_range`)."""

    begin: jax.Array  # () int32 first pair slot of the tile's range
    end: jax.Array  # () int32 one past the range's last slot
    own_end: jax.Array  # () int32 end of the slots it writes: `end`, E_PAD for the last tile
    px: jax.Array  # (P,) float32 pixel centres x
    py: jax.Array  # (P,) float32 pixel centres y
    inside: jax.Array  # (P,) bool pixel in the image
    lanes: jax.Array  # (CHUNK,) int32 0 .. CHUNK - 1


def tile_range(start_ref, e_pad: int, *, gx: int, tile: int, width: int, height: int) -> TileRange:
    """The prologue of both kernels: this program's tile, its CSR pair range [start[t],
    start[t + 1]) of a (n_tiles + 1,) int32 ref, and its pixels."""
    t = pl.program_id(0)
    n_tiles = pl.num_programs(0)
    begin, end = start_ref[t], start_ref[t + 1]
    own_end = jnp.where(t == n_tiles - 1, e_pad, end)  # last tile owns the padding
    px, py, inside = tile_pixels(t, gx, tile, width, height)
    return TileRange(begin, end, own_end, px, py, inside, jnp.arange(CHUNK, dtype=jnp.int32))


def load_record(rec_ref, k):
    """The F scalars of pair slot k from a (F, E_PAD) record ref."""
    return [rec_ref[c, k] for c in range(N_FEATS)]


def record_alpha(f, valid, px, py):
    """Per-pixel quantities of one record, the reference's arithmetic (reference._alpha).

    Args:
        f: the record's F scalars; valid: () bool; px, py: (P,) pixel centres.

    Returns:
        dx, dy, gauss, raw (= o * gauss), alpha (0 where skipped), used; all (P,).
    """
    dx = f[0] - px
    dy = f[1] - py
    power = -0.5 * (f[2] * dx * dx + f[4] * dy * dy) - f[3] * dx * dy
    gauss = jnp.exp(jnp.minimum(power, 0.0))
    raw = f[5] * gauss
    alpha = jnp.minimum(ALPHA_MAX, raw)
    used = valid & (power <= 0.0) & (alpha >= ALPHA_MIN)
    return dx, dy, gauss, raw, jnp.where(used, alpha, 0.0), used


def zero_fill(ref, lo, hi, rows: int | None = None):
    """Write zeros to ref[..., lo:hi] (last axis) in masked stores of up to ZERO_WIDTH lanes.

    Wide stores matter for the padding the last tile owns (E_PAD - pairs slots): in interpret
    mode every store copies the whole output, so CHUNK-wide stores made the backward quadratic
    in E_PAD (docs/benchmarks.md, "Rasterizer").
    """
    size = ref.shape[-1]
    width = min(ZERO_WIDTH, 1 << (size.bit_length() - 1))  # a power of two (Triton) <= size
    lanes = jnp.arange(width, dtype=jnp.int32)

    def body(s):
        at = jnp.minimum(s, size - width)  # stays inside the buffer; the mask keeps [s, hi)
        mask = (at + lanes >= s) & (at + lanes < hi)
        zeros = jnp.zeros((width,), ref.dtype)
        if rows is None:
            plt.store(ref.at[pl.ds(at, width)], zeros, mask=mask)
        else:
            for c in range(rows):
                plt.store(ref.at[jnp.int32(c), pl.ds(at, width)], zeros, mask=mask)
        return s + width

    lax.while_loop(lambda s: s < hi, body, lo)


def _kernel(
    start_ref,
    rec_ref,
    r_ref,
    g_ref,
    b_ref,
    depth_ref,
    trans_ref,
    last_ref,
    count_ref,
    *,
    gx: int,
    tile: int,
    width: int,
    height: int,
):
    e_pad = count_ref.shape[0]
    begin, end, own_end, px, py, inside, lanes = tile_range(
        start_ref, e_pad, gx=gx, tile=tile, width=width, height=height
    )
    n_p = tile * tile

    def record(j, carry):
        s, trans, alive, r, g, b, depth, last, counts = carry
        k = s + j
        valid = k < end
        f = load_record(rec_ref, jnp.minimum(k, e_pad - 1))
        _, _, _, _, alpha, used = record_alpha(f, valid, px, py)
        t_next = trans * (1.0 - alpha)
        keep = alive & (t_next >= T_MIN)
        comp = keep & used
        w = jnp.where(keep, alpha * trans, 0.0)
        r, g, b, depth = r + w * f[6], g + w * f[7], b + w * f[8], depth + w * f[9]
        last = jnp.where(comp, k - begin + 1, last)
        n = jnp.sum((comp & inside).astype(jnp.int32))
        counts = jnp.where(lanes == j, n, counts)
        return s, jnp.where(keep, t_next, trans), keep, r, g, b, depth, last, counts

    def chunk(carry):
        s, state = carry
        out = lax.fori_loop(0, CHUNK, record, (s, *state, jnp.zeros((CHUNK,), jnp.int32)))
        plt.store(count_ref.at[pl.ds(s, CHUNK)], out[-1], mask=s + lanes < end)
        return s + CHUNK, out[1:-1]

    def more(carry):
        s, state = carry
        return (s < end) & (jnp.max(state[1].astype(jnp.int32)) > 0)

    zeros = jnp.zeros((n_p,), jnp.float32)
    state = (jnp.ones((n_p,), jnp.float32), jnp.ones((n_p,), bool), zeros, zeros, zeros, zeros)
    s, (trans, _, r, g, b, depth, last) = lax.while_loop(
        more, chunk, (begin, (*state, jnp.zeros((n_p,), jnp.int32)))
    )
    zero_fill(count_ref, jnp.minimum(s, end), own_end)
    r_ref[0, :] = r
    g_ref[0, :] = g
    b_ref[0, :] = b
    depth_ref[0, :] = depth
    trans_ref[0, :] = trans
    last_ref[0, :] = last


def forward_call(
    start: jax.Array,
    records: jax.Array,
    *,
    width: int,
    height: int,
    tile: int,
    interpret: bool,
):
    """Run the forward kernel over every tile of one view.

    Args:
        start: (n_tiles + 1,) int32 CSR offsets into the sorted pairs.
        records: (F, E_PAD) float32 pair records in sorted order (E_PAD from `padded_pairs`).
        width, height, tile: image and tile size (static).
        interpret: run the kernel in Pallas interpret mode (CPU).

    Returns:
        r, g, b (n_tiles, P) colour, depth (n_tiles, P), trans (n_tiles, P) final transmittance,
        last (n_tiles, P) int32 1 + local index of the last composited record (0: none),
        counts (E_PAD,) int32 in-image pixels each pair slot was composited at.
    """
    gx, gy = -(-width // tile), -(-height // tile)
    n_tiles, n_p, e_pad = gx * gy, tile * tile, records.shape[1]
    kernel = functools.partial(_kernel, gx=gx, tile=tile, width=width, height=height)
    pix = pl.BlockSpec((1, n_p), lambda t: (t, 0))
    return pl.pallas_call(
        kernel,
        out_shape=(
            *[jax.ShapeDtypeStruct((n_tiles, n_p), jnp.float32)] * 4,
            jax.ShapeDtypeStruct((n_tiles, n_p), jnp.float32),
            jax.ShapeDtypeStruct((n_tiles, n_p), jnp.int32),
            jax.ShapeDtypeStruct((e_pad,), jnp.int32),
        ),
        grid=(n_tiles,),
        in_specs=[
            pl.BlockSpec(),  # whole arrays, indexed by the kernel
            pl.BlockSpec(),
        ],
        out_specs=[
            *[pix] * 6,
            pl.BlockSpec(),
        ],
        interpret=interpret,
        compiler_params=COMPILER_PARAMS,
        name="rasterize_forward",
    )(start, records)
