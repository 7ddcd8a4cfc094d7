"""Pallas backward tile compositor: back-to-front gradient recurrences of alpha compositing.

Same grid as the forward kernel. A program walks its tile's records from the last contributor
(the maximum of the forward's per-pixel `last`) back to the first, in CHUNK-aligned chunks,
recovering per pixel T_k = T_{k+1} / (1 - alpha_k) from the stored final transmittance and
keeping the cotangent-weighted colour / depth composited behind k:

    behind_k = sum_{j > k} w_j (g_C . c_j + g_D z_j),
    dL/dalpha_k = T_k (g_C . c_k + g_D z_k) - (behind_k - g_A T_final) / (1 - alpha_k).

The alpha clamp gets its true derivative (zero where o exp(power) > 0.99), as the reference. Per
pair slot the program writes the record gradient summed over its pixels (F floats, the forward's
record layout); `api` reduces them per Gaussian with `segment_sum`. Every slot of the record
buffer is written by exactly one program (the last tile also owns the padding), so the result is
deterministic and atomic-free.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from igslam_jax.kernels.rasterize.forward import (
    CHUNK,
    COMPILER_PARAMS,
    N_FEATS,
    load_record,
    record_alpha,
    tile_range,
    zero_fill,
)
from jax import lax
from jax.experimental import pallas as pl
from jax.experimental.pallas import triton as plt

from igslam_jax.mapping.reference import ALPHA_MAX


def _kernel(
    start_ref,
    rec_ref,
    trans_ref,
    last_ref,
    g_r_ref,
    g_g_ref,
    g_b_ref,
    g_depth_ref,
    g_alpha_ref,
    grad_ref,
    *,
    gx: int,
    tile: int,
    width: int,
    height: int,
):
    e_pad = grad_ref.shape[1]
    begin, end, own_end, px, py, _, lanes = tile_range(
        start_ref, e_pad, gx=gx, tile=tile, width=width, height=height
    )
    n_p = tile * tile

    last = last_ref[0, :]
    g_r, g_g, g_b = g_r_ref[0, :], g_g_ref[0, :], g_b_ref[0, :]
    g_d = g_depth_ref[0, :]
    g_a_tf = g_alpha_ref[0, :] * trans_ref[0, :]  # g_A T_final
    n_chunks = (jnp.max(last) + CHUNK - 1) // CHUNK

    def record(i, carry):
        s, trans, behind, acc = carry
        j = CHUNK - 1 - i
        k = s + j
        f = load_record(rec_ref, jnp.minimum(k, e_pad - 1))
        dx, dy, gauss, raw, alpha, used = record_alpha(f, k < end, px, py)
        comp = used & (k - begin < last)
        one_minus = 1.0 - alpha
        t_k = jnp.where(comp, trans / one_minus, trans)
        w = jnp.where(comp, alpha * t_k, 0.0)
        e = g_r * f[6] + g_g * f[7] + g_b * f[8] + g_d * f[9]
        d_alpha = t_k * e - (behind - g_a_tf) / one_minus
        d_raw = jnp.where(comp & (raw < ALPHA_MAX), d_alpha, 0.0)
        q = d_raw * f[5] * gauss  # dL/dpower
        s0, s1 = jnp.sum(q * dx), jnp.sum(q * dy)
        grads = (
            -(f[2] * s0 + f[3] * s1),
            -(f[3] * s0 + f[4] * s1),
            -0.5 * jnp.sum(q * dx * dx),
            -jnp.sum(q * dx * dy),
            -0.5 * jnp.sum(q * dy * dy),
            jnp.sum(d_raw * gauss),
            jnp.sum(w * g_r),
            jnp.sum(w * g_g),
            jnp.sum(w * g_b),
            jnp.sum(w * g_d),
        )
        acc = tuple(jnp.where(lanes == j, v, a) for v, a in zip(grads, acc, strict=True))
        return s, t_k, behind + w * e, acc

    def chunk(c, carry):
        trans, behind = carry
        s = begin + (n_chunks - 1 - c) * CHUNK
        acc = tuple(jnp.zeros((CHUNK,), jnp.float32) for _ in range(N_FEATS))
        _, trans, behind, acc = lax.fori_loop(0, CHUNK, record, (s, trans, behind, acc))
        mask = s + lanes < end
        for ch in range(N_FEATS):
            plt.store(grad_ref.at[jnp.int32(ch), pl.ds(s, CHUNK)], acc[ch], mask=mask)
        return trans, behind

    init = (trans_ref[0, :], jnp.zeros((n_p,), jnp.float32))
    lax.fori_loop(0, n_chunks, chunk, init)
    zero_fill(grad_ref, jnp.minimum(begin + n_chunks * CHUNK, end), own_end, rows=N_FEATS)


def backward_call(
    start: jax.Array,
    records: jax.Array,
    trans: jax.Array,
    last: jax.Array,
    g_r: jax.Array,
    g_g: jax.Array,
    g_b: jax.Array,
    g_depth: jax.Array,
    g_alpha: jax.Array,
    *,
    width: int,
    height: int,
    tile: int,
    interpret: bool,
) -> jax.Array:
    """Run the backward kernel over every tile of one view.

    Args:
        start: (n_tiles + 1,) int32 CSR offsets; records: (F, E_PAD) float32 pair records.
        trans: (n_tiles, P) forward final transmittance; last: (n_tiles, P) int32 forward `last`.
        g_r, g_g, g_b, g_depth, g_alpha: (n_tiles, P) cotangents of the forward outputs.
        width, height, tile: static sizes; interpret: Pallas interpret mode (CPU).

    Returns:
        (F, E_PAD) float32 gradient of the loss w.r.t. each pair record, summed over its tile.
    """
    gx, gy = -(-width // tile), -(-height // tile)
    n_tiles, n_p = gx * gy, tile * tile
    kernel = functools.partial(_kernel, gx=gx, tile=tile, width=width, height=height)
    pix = pl.BlockSpec((1, n_p), lambda t: (t, 0))
    return pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct(records.shape, jnp.float32),
        grid=(n_tiles,),
        in_specs=[
            pl.BlockSpec(),  # whole arrays, indexed by the kernel
            pl.BlockSpec(),
            *[pix] * 7,
        ],
        out_specs=pl.BlockSpec(),
        interpret=interpret,
        compiler_params=COMPILER_PARAMS,
        name="rasterize_backward",
    )(start, records, trans, last, g_r, g_g, g_b, g_depth, g_alpha)
