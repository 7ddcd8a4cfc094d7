"""The Pallas rasterizer behind a `custom_vjp` (Pallas kernels are not differentiable by JAX).

`rasterize_tiles(feats, pairs, ...)` composites per-Gaussian features over the CSR pair list of
`binning.sort_pairs`: it gathers the pair records in sorted order (XLA), runs the forward kernel,
and reduces the per-pair touch counts per Gaussian with `segment_sum`. Its backward runs the
backward kernel and reduces the per-pair gradient records with `segment_sum` (deterministic, no
atomics). Everything is in float32 (the kernels' precision); feature gradients come back in the
features' dtype.

The pair buffer has a static size E_CAP (`pairs.ids.shape[0]`); pairs beyond it were dropped by
`sort_pairs` (farthest first) and `tile_overflow` counts the tiles that lost candidates, to the
E_CAP limit. There is no per-tile candidate cap: each tile walks its whole range (dynamic
trip count, early exit).
Interpret mode is chosen per platform when the program is lowered (`per_platform`): a
program traced once holds both calls, and lowering for a GPU keeps the compiled (Triton) kernels
while lowering for CPU keeps interpret mode. So `jax.export(..., platforms=["cuda"])` on a CPU
host exports the GPU kernels.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
from igslam_jax.kernels.rasterize.backward import backward_call
from igslam_jax.kernels.rasterize.forward import forward_call, padded_pairs

from igslam_jax.mapping.binning import TilePairs


class _Static(NamedTuple):
    """Static configuration of one rasterize call (hashable: a custom_vjp nondiff argument)."""

    width: int
    height: int
    tile: int
    capacity: int  # G, number of segments
    interpret: bool | None  # None: per platform at lowering (`per_platform`)


def per_platform(call, *args, interpret: bool | None = None, **static):
    """`call(*args, **static, interpret=...)` with interpret mode decided at lowering time:
    on for CPU (Pallas cannot compile there), off for every other platform (Triton on GPUs).
    An explicit `interpret` (tests) skips the choice."""
    if interpret is not None:
        return call(*args, **static, interpret=interpret)
    return jax.lax.platform_dependent(
        *args,
        cpu=functools.partial(call, **static, interpret=True),
        default=functools.partial(call, **static, interpret=False),
    )


def tile_overflow(pairs: TilePairs) -> jax.Array:
    """() int32 tiles that lost pairs to the E_CAP limit (composited over fewer than cover them)."""
    present = pairs.start[1:] - pairs.start[:-1]
    return jnp.sum(present < pairs.counts).astype(jnp.int32)


def pair_records(feats: jax.Array, ids: jax.Array, start: jax.Array):
    """Sorted pair records (F, E_PAD) float32 and their segment ids (E_PAD,) (G on padding)."""
    g, e_cap = feats.shape[0], ids.shape[0]
    e_pad = padded_pairs(e_cap)
    real = jnp.arange(e_cap) < start[-1]
    records = jnp.where(real[:, None], feats[ids], 0.0).astype(jnp.float32)
    records = jnp.pad(records, ((0, e_pad - e_cap), (0, 0))).T
    seg = jnp.pad(jnp.where(real, ids, g), (0, e_pad - e_cap), constant_values=g)
    return records, seg


def _forward(st: _Static, feats, ids, start):
    records, seg = pair_records(feats, ids, start)
    r, g, b, depth, trans, last, counts = per_platform(
        forward_call,
        start,
        records,
        width=st.width,
        height=st.height,
        tile=st.tile,
        interpret=st.interpret,
    )
    touched = jax.ops.segment_sum(counts, seg, num_segments=st.capacity).astype(jnp.float32)
    out = (jnp.stack([r, g, b], -1), depth, 1.0 - trans, touched)
    return out, (records, seg, start, trans, last, jnp.zeros((0,), feats.dtype))


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _rasterize(st: _Static, feats, ids, start):
    return _forward(st, feats, ids, start)[0]


def _rasterize_bwd(st: _Static, res, cts):
    records, seg, start, trans, last, like = res
    g_color, g_depth, g_alpha, _ = cts
    grads = per_platform(
        backward_call,
        start,
        records,
        trans,
        last,
        *(g_color[..., c].astype(jnp.float32) for c in range(3)),
        g_depth.astype(jnp.float32),
        g_alpha.astype(jnp.float32),
        width=st.width,
        height=st.height,
        tile=st.tile,
        interpret=st.interpret,
    )
    d_feats = jax.ops.segment_sum(grads.T, seg, num_segments=st.capacity)
    return d_feats.astype(like.dtype), None, None


_rasterize.defvjp(_forward, _rasterize_bwd)


def rasterize_tiles(
    feats: jax.Array,
    pairs: TilePairs,
    *,
    width: int,
    height: int,
    tile: int = 16,
    interpret: bool | None = None,
):
    """Composite every tile of one view over its sorted pairs (differentiable w.r.t. feats).

    Args:
        feats: (G, F) per-Gaussian features (mean x, y, conic qa, qb, qc, opacity, r, g, b,
            depth); culled Gaussians have opacity 0 or no pairs.
        pairs: the view's `TilePairs` (E_CAP pair slots).
        width, height, tile: image and tile size (static).
        interpret: Pallas interpret mode; None (default): on for CPU, off for GPUs, chosen
            when the program is lowered.

    Returns:
        color (n_tiles, P, 3), depth (n_tiles, P), alpha (n_tiles, P) per tile pixel (P = tile²,
        tiles ty * Gx + tx, pixels py * tile + px), touched (G,) float32 in-image pixels each
        Gaussian was composited at.
    """
    st = _Static(
        width=width,
        height=height,
        tile=tile,
        capacity=feats.shape[0],
        interpret=interpret,
    )
    return _rasterize(st, feats, pairs.ids, pairs.start)
