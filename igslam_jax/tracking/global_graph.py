"""GO-SLAM flow-distance graph over the whole keyframe buffer, for global BA (tracking.md §7.2).

Over the valid keyframe slots (n of them): forced edges between consecutive valid keyframes in
both directions, each suppressing its (2·nms+1)² box; then pairs with `j ≤ i − radius` and
bidirectional distance ≤ thresh are accepted greedily in ascending distance with box NMS until
`6·n` edges (`(radius + 2)·2·n` for radius 1), both directions per pair. The result is a static
E_MAX-slot edge list; what does not fit is counted. Fewer than 3 edges sets `too_few` (the
reference skips the BA then).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from igslam_jax.tracking.factor_graph import _box, greedy_pairs
from igslam_jax.tracking.frame_distance import distance_matrix


def global_graph(
    poses: jax.Array,
    disps: jax.Array,
    intrinsics: jax.Array,
    kf_valid: jax.Array,
    beta: jax.Array | float = 0.75,
    thresh: jax.Array | float = 25.0,
    *,
    e_max: int,
    radius: int = 1,
    nms: int = 5,
    k_cand: int | None = None,
) -> tuple[jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
    """Edge list of the global BA.

    Args:
        poses: (KF_MAX, 7); disps: (KF_MAX, h, w); intrinsics: (4,); kf_valid: (KF_MAX,) bool.
        beta, thresh: () traced distance mix and threshold (0.75, 25).
        e_max: static edge capacity (`TrackingConfig.global_e_max`).
        radius, nms: static (1, 5).
        k_cand: static candidates visited by the greedy pass (default e_max).

    Returns:
        ii, jj (e_max,) int32, valid (e_max,) bool, metrics `n_edges`, `n_dropped`, `too_few`.
    """
    n = kf_valid.shape[0]
    k_cand = e_max if k_cand is None else min(k_cand, n * n)
    D = distance_matrix(poses, disps, intrinsics, beta, bidirectional=True)
    r = jnp.arange(n, dtype=jnp.int32)
    n_kf = jnp.sum(kf_valid, dtype=jnp.int32)
    # previous valid slot of every slot (-1 if none): forced consecutive edges
    last = jax.lax.cummax(jnp.where(kf_valid, r, -1))
    prev = jnp.concatenate([jnp.full((1,), -1, jnp.int32), last[:-1]])
    fmask = kf_valid & (prev >= 0)
    prev_c = jnp.clip(prev, 0, n - 1)

    def suppress(e, sup):
        return jnp.where(fmask[e], sup | _box(n, r[e], prev_c[e], nms), sup)

    sup = jax.lax.fori_loop(0, n, suppress, jnp.zeros((n, n), bool))
    both = kf_valid[:, None] & kf_valid[None, :]
    cand = both & (r[None, :] <= r[:, None] - radius)
    budget = jnp.minimum((radius + 2) * 2 * n_kf, e_max) - 2 * jnp.sum(fmask, dtype=jnp.int32)
    gi, gj, gmask, over = greedy_pairs(D, cand, sup, nms, thresh, budget, k_cand=k_cand)
    ii = jnp.concatenate([r, prev_c, gi])
    jj = jnp.concatenate([prev_c, r, gj])
    mask = jnp.concatenate([fmask, fmask, gmask])
    # compact the masked candidates into e_max slots
    rank = jnp.cumsum(mask) - 1
    slot = jnp.where(mask & (rank < e_max), rank, e_max)
    out_ii = jnp.zeros((e_max,), jnp.int32).at[slot].set(ii, mode="drop")
    out_jj = jnp.zeros((e_max,), jnp.int32).at[slot].set(jj, mode="drop")
    n_edges = jnp.minimum(jnp.sum(mask, dtype=jnp.int32), e_max)
    valid = jnp.arange(e_max) < n_edges
    metrics = dict(
        n_edges=n_edges,
        n_dropped=over * 2 + jnp.maximum(jnp.sum(mask, dtype=jnp.int32) - e_max, 0),
        too_few=n_edges < 3,
    )
    return out_ii, out_jj, valid, metrics
