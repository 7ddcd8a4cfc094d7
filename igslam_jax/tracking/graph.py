"""The tracking factor graph: a fixed-capacity edge buffer and the builders of its edge lists.

Every shape is static so that one compiled program serves the whole run: edges live in E_MAX
slots with `valid` / `active` masks, and candidate edge lists are fixed-size arrays with a mask.
Active edges are revised by the update operator; retired (inactive) edges keep their last
target and weight as fixed BA constraints, as DROID's inactive store.

Both edge-list builders, the frontend's proximity edges and the global-BA flow-distance graph,
select pairs with one greedy algorithm: candidates in ascending frame distance, each accepted
pair suppressing the (2·nms+1)² box of pairs around it (GO-SLAM / IG-SLAM non-maximum
suppression), until an edge budget is reached. Suppression is a padded boolean table updated
with one small `dynamic_update_slice` per accepted pair.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from igslam_jax.geometry import projective
from igslam_jax.tracking import frame_distance as fd

if TYPE_CHECKING:
    from igslam_jax.tracking.state import KeyframeBuffer


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EdgeBuffer:
    """Edges (i → j) of the local factor graph, capacity E_MAX.

    Active edges are revised by the update operator; inactive (retired) edges keep their last
    target and weight as fixed constraints for BA (DROID's `*_inac` store). Free slots hold
    zeros and are inert (`valid` False).

    Shapes:
        ii, jj: (E_MAX,) int32 keyframe slots (0 in free slots).
        target: (E_MAX, h, w, 2) BA target coordinates in frame jj (grid px).
        weight: (E_MAX, h, w, 2) confidence.
        age: (E_MAX,) int32 operator updates since the edge was added.
        active: (E_MAX,) bool revised by the operator.
        valid: (E_MAX,) bool occupied slots (active or inactive).
    """

    ii: jax.Array
    jj: jax.Array
    target: jax.Array
    weight: jax.Array
    age: jax.Array
    active: jax.Array
    valid: jax.Array


def init_edges(e_max: int, h: int, w: int) -> EdgeBuffer:
    """An empty edge buffer of capacity `e_max` on an h × w grid."""
    zi = lambda: jnp.zeros((e_max,), jnp.int32)  # noqa: E731  (distinct buffers: donation)
    zb = lambda: jnp.zeros((e_max,), bool)  # noqa: E731
    zm = lambda: jnp.zeros((e_max, h, w, 2), jnp.float32)  # noqa: E731
    return EdgeBuffer(ii=zi(), jj=zi(), target=zm(), weight=zm(), age=zi(), active=zb(), valid=zb())


# ----------------------------------------------------------------------------------------------
# Edge buffer operations


def add_edges(
    edges: EdgeBuffer,
    net: jax.Array,
    new_ii: jax.Array,
    new_jj: jax.Array,
    new_valid: jax.Array,
    kf: KeyframeBuffer,
    *,
    max_active: int,
) -> tuple[EdgeBuffer, jax.Array, jax.Array]:
    """Insert new active edges into free slots (DROID `add_factors`).

    Pairs already present (active or inactive) or repeated in the list are dropped. When more
    than `max_active` edges would be active, the oldest active edges are retired to inactive.
    Targets start at the current reprojection, weights at 0, the hidden state at `net[ii]` of
    the source keyframe's features. When free slots run out, inactive edges of the oldest
    keyframes are evicted; edges that still find no slot are dropped and counted.

    Args:
        edges: current buffer (E_MAX). net: (E_MAX, h, w, C_NET) hidden states.
        new_ii, new_jj: (M,) int32 candidate pairs; new_valid: (M,) bool.
        kf: keyframe buffer (poses, disps, features for the initial state).
        max_active: static active-edge budget (`max_factors`).

    Returns:
        edges, net, and () int32 number of dropped edges (overflow).
    """
    m = new_ii.shape[0]
    e_max = edges.ii.shape[0]
    exists = jnp.any(
        edges.valid[None, :]
        & (edges.ii[None, :] == new_ii[:, None])
        & (edges.jj[None, :] == new_jj[:, None]),
        axis=1,
    )
    k = jnp.arange(m)
    dup = jnp.any(
        (new_ii[None, :] == new_ii[:, None])
        & (new_jj[None, :] == new_jj[:, None])
        & new_valid[None, :]
        & (k[None, :] < k[:, None]),
        axis=1,
    )
    keep = new_valid & ~exists & ~dup & (new_ii != new_jj)
    n_new = jnp.sum(keep, dtype=jnp.int32)

    # Retire the oldest active edges so that at most max_active remain after insertion.
    n_active = jnp.sum(edges.active, dtype=jnp.int32)
    excess = jnp.maximum(n_active + n_new - max_active, 0)
    age_key = jnp.where(edges.active, edges.age, -1)
    rank = jnp.argsort(jnp.argsort(-age_key, stable=True), stable=True)  # 0 = oldest active
    edges = retire_edges(edges, edges.active & (rank < excess))

    # Not enough free slots: evict inactive edges, oldest keyframes first.
    n_free0 = jnp.sum(~edges.valid, dtype=jnp.int32)
    need = jnp.maximum(n_new - n_free0, 0)
    inactive = edges.valid & ~edges.active
    old_key = jnp.where(inactive, jnp.minimum(edges.ii, edges.jj), jnp.iinfo(jnp.int32).max)
    old_rank = jnp.argsort(jnp.argsort(old_key, stable=True), stable=True)
    edges = clear_edges(edges, inactive & (old_rank < need))

    # k-th kept new edge -> k-th free slot.
    free = ~edges.valid
    free_rank = jnp.cumsum(free) - 1
    new_rank = jnp.cumsum(keep) - 1
    n_free = jnp.sum(free, dtype=jnp.int32)
    placed = keep & (new_rank < n_free)
    # slot_of_rank[r] = index of the r-th free slot
    slot_of_rank = (
        jnp.zeros((e_max,), jnp.int32)
        .at[jnp.where(free, free_rank, e_max)]
        .set(jnp.arange(e_max, dtype=jnp.int32), mode="drop")
    )
    slot = jnp.where(placed, slot_of_rank[jnp.clip(new_rank, 0, e_max - 1)], e_max)

    coords = projective.reproject(kf.poses, kf.disps, kf.intrinsics, new_ii, new_jj).coords
    src_net = kf.features.net[new_ii]
    edges = EdgeBuffer(
        ii=edges.ii.at[slot].set(new_ii, mode="drop"),
        jj=edges.jj.at[slot].set(new_jj, mode="drop"),
        target=edges.target.at[slot].set(coords, mode="drop"),
        weight=edges.weight.at[slot].set(0.0, mode="drop"),
        age=edges.age.at[slot].set(0, mode="drop"),
        active=edges.active.at[slot].set(True, mode="drop"),
        valid=edges.valid.at[slot].set(True, mode="drop"),
    )
    net = net.at[slot].set(src_net.astype(net.dtype), mode="drop")
    return edges, net, n_new - jnp.sum(placed, dtype=jnp.int32)


def clear_edges(edges: EdgeBuffer, drop: jax.Array) -> EdgeBuffer:
    """Free the slots where `drop` (E_MAX,) is True (filler: zeros)."""
    keep = edges.valid & ~drop
    z = lambda x: jnp.where(keep.reshape((-1,) + (1,) * (x.ndim - 1)), x, 0)  # noqa: E731
    return EdgeBuffer(
        ii=z(edges.ii),
        jj=z(edges.jj),
        target=z(edges.target),
        weight=z(edges.weight),
        age=z(edges.age),
        active=edges.active & keep,
        valid=keep,
    )


def retire_edges(edges: EdgeBuffer, retire: jax.Array) -> EdgeBuffer:
    """Move active edges where `retire` (E_MAX,) to the inactive store."""
    return dataclasses.replace(edges, active=edges.active & ~retire)


# ----------------------------------------------------------------------------------------------
# Greedy pair selection with box suppression


def _suppress(
    table: jax.Array,
    ii: jax.Array,
    jj: jax.Array,
    mask: jax.Array,
    r0: jax.Array | int,
    c0: jax.Array | int,
    nms: int,
) -> jax.Array:
    """Mark the (2·nms+1)² boxes around the pairs (ii, jj) where `mask` in a suppression table.

    Args:
        table: (R + 2·nms, C + 2·nms) bool; pair (i, j) is cell (i - r0 + nms, j - c0 + nms),
            so the table covers rows r0..r0+R and columns c0..c0+C with an nms margin.
        ii, jj: (M,) int pairs; mask: (M,) bool.
        r0, c0: () int first row / column pair index.
        nms: static box radius.

    Returns:
        The table with the boxes set (cells off the table are dropped).
    """
    n_rows, n_cols = table.shape[0] - 2 * nms, table.shape[1] - 2 * nms
    r, c = ii - r0, jj - c0
    inside = mask & (r >= -nms) & (r < n_rows + nms) & (c >= -nms) & (c < n_cols + nms)
    off = jnp.arange(-nms, nms + 1)[None, :]
    rr = r[:, None] + nms + off  # box cells in padded coordinates; off-table ones dropped
    cc = c[:, None] + nms + off
    far = table.shape[0] + table.shape[1]
    rr = jnp.where(inside[:, None] & (rr >= 0), rr, far)
    cc = jnp.where(cc >= 0, cc, far)
    return table.at[rr[:, :, None], cc[:, None, :]].set(True, mode="drop")


def _greedy(
    table: jax.Array,
    ci: jax.Array,
    cj: jax.Array,
    dist: jax.Array,
    candidate: jax.Array,
    r0: jax.Array | int,
    c0: jax.Array | int,
    n0: jax.Array,
    max_edges: jax.Array,
    *,
    nms: int,
    thresh: jax.Array | float,
    n_visit: int,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Greedy pair selection in ascending distance with box non-maximum suppression.

    Visits the `n_visit` candidates of smallest distance (ties: lower index first). A pair is
    accepted when it is a candidate, its cell is not suppressed, its distance is at most
    `thresh` and the edge list (`n0` edges, plus 2 per accepted pair: both directions) holds
    fewer than `max_edges` edges; it then suppresses its box.

    Args:
        table: suppression table of `_suppress` (rows from r0, columns from c0).
        ci, cj: (K,) int candidate pairs inside the table; dist: (K,) their distances;
            candidate: (K,) bool.
        r0, c0: () int origin of the table; n0: () int32 edges already in the list.
        max_edges: () int32 edge-list length at which accepting stops.
        nms: static box radius; thresh: () distance limit; n_visit: static, at most K.

    Returns:
        visit (n_visit,) candidate indices in visiting order, take (n_visit,) bool accepted,
        and () int32 the number of visited pairs that passed every test but the edge limit.
    """
    box = jnp.ones((2 * nms + 1, 2 * nms + 1), bool)
    _, visit = jax.lax.top_k(-jnp.where(candidate, dist, jnp.inf), n_visit)

    def body(k, carry):
        tab, take, n, over = carry
        c = visit[k]
        r, q = ci[c] - r0 + nms, cj[c] - c0 + nms
        ok = candidate[c] & ~tab[r, q] & (dist[c] <= thresh)
        fits = ok & (n < max_edges)
        patch = jax.lax.dynamic_slice(tab, (r - nms, q - nms), box.shape) | (box & fits)
        tab = jax.lax.dynamic_update_slice(tab, patch, (r - nms, q - nms))
        return tab, take.at[k].set(fits), n + 2 * fits.astype(jnp.int32), over + (ok & ~fits)

    init = (table, jnp.zeros((n_visit,), bool), n0, jnp.zeros((), jnp.int32))
    _, take, _, over = jax.lax.fori_loop(0, n_visit, body, init)
    return visit, take, over


# ----------------------------------------------------------------------------------------------
# Edge-list builders


def proximity_edges(
    kf: KeyframeBuffer,
    edges: EdgeBuffer,
    src0: jax.Array,
    tgt0: jax.Array,
    budget: jax.Array,
    *,
    n_src: int,
    n_tgt: int,
    rad: int,
    nms: int,
    thresh: float,
    beta: float,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Candidate edge list of `add_proximity_factors` with box NMS (IG/GO-SLAM variant).

    Sources i ∈ [src0, count) (at most n_src), targets j ∈ [tgt0, count) (at most n_tgt). Forced
    local edges j ∈ [i - rad, i) in both directions, then greedy pairs with j <= i - rad in
    ascending bidirectional distance (at most 100), each added in both directions, skipping
    pairs within the (2·nms+1)² box of an existing, forced or accepted edge and pairs farther
    than `thresh`, until the list exceeds `budget` edges.

    Args:
        kf: keyframe buffer (poses, disps, intrinsics, count).
        edges: existing edges (their boxes are suppressed).
        src0, tgt0: () int32 first source / target slot (may be negative: clipped by validity).
        budget: () int32 edge-list length at which the greedy stops (`max_factors`).
        n_src, n_tgt, rad, nms: static sizes; thresh, beta: static distance parameters.

    Returns:
        ii, jj (M,) int32 and valid (M,) bool, M = 2·n_src·rad + 2·n_src·n_tgt.
    """
    count = kf.count
    si = src0 + jnp.arange(n_src)
    sj = tgt0 + jnp.arange(n_tgt)
    src_ok = (si >= 0) & (si < count)
    tgt_ok = (sj >= 0) & (sj < count)

    fi = jnp.repeat(si, rad)
    fj = fi - jnp.tile(jnp.arange(1, rad + 1), n_src)
    f_ok = jnp.repeat(src_ok, rad) & (fj >= 0)

    ci = jnp.repeat(si, n_tgt)
    cj = jnp.tile(sj, n_src)
    c_ok = jnp.repeat(src_ok, n_tgt) & jnp.tile(tgt_ok, n_src) & (cj <= ci - rad)
    tj = jnp.clip(sj, 0)
    d = jax.lax.map(  # one source row at a time keeps memory at n_tgt reprojections
        lambda i: fd.bidirectional_distance(
            kf.poses, kf.disps, kf.intrinsics, jnp.full_like(tj, jnp.clip(i, 0)), tj, beta
        ),
        si,
    ).reshape(-1)
    c_ok = c_ok & (d <= 100.0)

    table = jnp.zeros((n_src + 2 * nms, n_tgt + 2 * nms), bool)
    table = _suppress(table, edges.ii, edges.jj, edges.valid, src0, tgt0, nms)
    table = _suppress(table, fi, fj, f_ok, src0, tgt0, nms)
    n_cand = ci.shape[0]
    n0 = 2 * jnp.sum(f_ok, dtype=jnp.int32)
    visit, take, _ = _greedy(
        table, ci, cj, d, c_ok, src0, tgt0, n0, budget + 1, nms=nms, thresh=thresh, n_visit=n_cand
    )
    acc = jnp.zeros((n_cand,), bool).at[visit].set(take)
    ii = jnp.concatenate([fi, fj, ci, cj]).astype(jnp.int32)
    jj = jnp.concatenate([fj, fi, cj, ci]).astype(jnp.int32)
    valid = jnp.concatenate([f_ok, f_ok, acc, acc])
    return jnp.where(valid, ii, 0), jnp.where(valid, jj, 0), valid


def global_edges(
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
    """GO-SLAM's flow-distance graph over the whole keyframe buffer, for global BA.

    Over the n valid keyframe slots: forced edges between consecutive valid keyframes in both
    directions, each suppressing its (2·nms+1)² box; then pairs with `j ≤ i − radius` and
    bidirectional distance ≤ thresh are accepted greedily in ascending distance with box
    suppression until `(radius + 2)·2·n` edges (capped by e_max), both directions per pair.
    The greedy pass visits only the `k_cand` closest pairs. What does not fit is counted;
    fewer than 3 edges sets `too_few` (the global BA is skipped then).

    Args:
        poses: (KF_MAX, 7); disps: (KF_MAX, h, w); intrinsics: (4,); kf_valid: (KF_MAX,) bool.
        beta, thresh: () traced distance mix and threshold (0.75, 25).
        e_max: static edge capacity (`TrackingConfig.global_e_max`).
        radius, nms: static (1, 5).
        k_cand: static candidates visited by the greedy pass (default e_max; at most KF_MAX²).

    Returns:
        ii, jj (e_max,) int32, valid (e_max,) bool, metrics `n_edges`, `n_dropped`, `too_few`.
    """
    n = kf_valid.shape[0]
    n_visit = min(e_max if k_cand is None else k_cand, n * n)
    D = fd.distance_matrix(poses, disps, intrinsics, beta, bidirectional=True)
    r = jnp.arange(n, dtype=jnp.int32)
    n_kf = jnp.sum(kf_valid, dtype=jnp.int32)
    # previous valid slot of every slot (-1 if none): forced consecutive edges
    last = jax.lax.cummax(jnp.where(kf_valid, r, -1))
    prev = jnp.concatenate([jnp.full((1,), -1, jnp.int32), last[:-1]])
    fmask = kf_valid & (prev >= 0)
    prev_c = jnp.clip(prev, 0, n - 1)

    table = jnp.zeros((n + 2 * nms, n + 2 * nms), bool)
    table = _suppress(table, r, prev_c, fmask, 0, 0, nms)
    ci, cj = jnp.repeat(r, n), jnp.tile(r, n)  # all pairs, row-major
    cand = kf_valid[ci] & kf_valid[cj] & (cj <= ci - radius)
    n0 = 2 * jnp.sum(fmask, dtype=jnp.int32)
    max_edges = jnp.minimum((radius + 2) * 2 * n_kf, e_max)
    visit, take, over = _greedy(
        table,
        ci,
        cj,
        D.reshape(-1),
        cand,
        0,
        0,
        n0,
        max_edges,
        nms=nms,
        thresh=thresh,
        n_visit=n_visit,
    )
    gi, gj = ci[visit], cj[visit]
    ii = jnp.concatenate([r, prev_c, gi, gj])
    jj = jnp.concatenate([prev_c, r, gj, gi])
    mask = jnp.concatenate([fmask, fmask, take, take])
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
