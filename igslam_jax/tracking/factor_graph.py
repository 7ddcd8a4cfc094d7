"""Fixed-capacity factor graph: edge buffer operations and edge builders (tracking.md §6.1-6.5).

Everything is static-shape: edges live in E_MAX slots with a `valid` mask, candidate edges are
fixed-size arrays with a mask, and the greedy proximity selection visits the `k_cand` nearest
candidate pairs (`lax.top_k` on the frame-distance matrix) in a `lax.fori_loop`. Dropped
candidates (full buffer, exhausted budget) are counted in the returned metrics.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class EdgeBuffer:
    """Directed edges i → j with their flow targets; invalid slots hold zeros.

    Fields (E_MAX slots, BA grid h × w):
        ii, jj: (E_MAX,) int32 source / target keyframe slots.
        target: (E_MAX, h, w, 2) target coordinates in frame jj.
        weight: (E_MAX, h, w, 2) confidences (0 on new and invalid edges).
        age: (E_MAX,) int32 updates since insertion.
        valid: (E_MAX,) bool.
    """

    ii: jax.Array
    jj: jax.Array
    target: jax.Array
    weight: jax.Array
    age: jax.Array
    valid: jax.Array


def init_edges(e_max: int, h: int, w: int, dtype=jnp.float32) -> EdgeBuffer:
    """An empty buffer of `e_max` slots."""
    zi = jnp.zeros((e_max,), jnp.int32)
    zf = jnp.zeros((e_max, h, w, 2), dtype)
    return EdgeBuffer(zi, zi, zf, zf, zi, jnp.zeros((e_max,), bool))


def _exists(edges: EdgeBuffer, ii: jax.Array, jj: jax.Array) -> jax.Array:
    """(M,) whether (ii, jj) is already a valid edge."""
    same = (edges.ii[None, :] == ii[:, None]) & (edges.jj[None, :] == jj[:, None])
    return jnp.any(same & edges.valid[None, :], axis=1)


def _first_occurrence(ii: jax.Array, jj: jax.Array, mask: jax.Array) -> jax.Array:
    """(M,) mask entries that are not repeats of an earlier masked candidate."""
    m = ii.shape[0]
    same = (ii[:, None] == ii[None, :]) & (jj[:, None] == jj[None, :]) & mask[None, :]
    earlier = jnp.arange(m)[None, :] < jnp.arange(m)[:, None]
    return mask & ~jnp.any(same & earlier, axis=1)


def add_edges(
    edges: EdgeBuffer, ii: jax.Array, jj: jax.Array, mask: jax.Array, target: jax.Array
) -> tuple[EdgeBuffer, dict[str, jax.Array]]:
    """Insert candidate edges into free slots (DROID `add_factors` without the GRU state).

    Duplicates of valid edges and of earlier candidates and self-edges are skipped; new edges get
    `weight = 0`, `age = 0`. Candidates beyond the free capacity are dropped and counted.

    Args:
        edges: buffer.
        ii, jj: (M,) int candidate slots; mask: (M,) bool.
        target: (M, h, w, 2) initial targets (the current reprojection).

    Returns:
        The buffer and metrics `n_added`, `n_dropped` (int32).
    """
    e_max = edges.valid.shape[0]
    ii = ii.astype(jnp.int32)
    jj = jj.astype(jnp.int32)
    new = mask & (ii != jj) & ~_exists(edges, ii, jj)
    new = _first_occurrence(ii, jj, new)
    rank = jnp.cumsum(new) - 1
    free_slots = jnp.nonzero(~edges.valid, size=e_max, fill_value=e_max)[0]
    n_free = jnp.sum(~edges.valid)
    fits = new & (rank < n_free)
    slot = jnp.where(fits, free_slots[jnp.clip(rank, 0, e_max - 1)], e_max)
    edges = EdgeBuffer(
        ii=edges.ii.at[slot].set(ii, mode="drop"),
        jj=edges.jj.at[slot].set(jj, mode="drop"),
        target=edges.target.at[slot].set(target, mode="drop"),
        weight=edges.weight.at[slot].set(0.0, mode="drop"),
        age=edges.age.at[slot].set(0, mode="drop"),
        valid=edges.valid.at[slot].set(True, mode="drop"),
    )
    metrics = dict(
        n_added=jnp.sum(fits, dtype=jnp.int32), n_dropped=jnp.sum(new & ~fits, dtype=jnp.int32)
    )
    return edges, metrics


def remove_edges(edges: EdgeBuffer, mask: jax.Array) -> EdgeBuffer:
    """Invalidate the slots in `mask` (E_MAX,) and zero their contents (inert filler)."""
    keep = edges.valid & ~mask
    k4 = keep[:, None, None, None]
    return EdgeBuffer(
        ii=jnp.where(keep, edges.ii, 0),
        jj=jnp.where(keep, edges.jj, 0),
        target=jnp.where(k4, edges.target, 0.0),
        weight=jnp.where(k4, edges.weight, 0.0),
        age=jnp.where(keep, edges.age, 0),
        valid=keep,
    )


def age_edges(edges: EdgeBuffer) -> EdgeBuffer:
    """`age += 1` on valid edges (after each update)."""
    return dataclasses.replace(edges, age=edges.age + edges.valid.astype(jnp.int32))


def remove_old(edges: EdgeBuffer, max_age: int) -> EdgeBuffer:
    """Remove valid edges with `age > max_age`."""
    return remove_edges(edges, edges.valid & (edges.age > max_age))


def remove_keyframe_edges(edges: EdgeBuffer, k: jax.Array) -> EdgeBuffer:
    """Remove every edge touching keyframe slot `k` ()."""
    return remove_edges(edges, edges.valid & ((edges.ii == k) | (edges.jj == k)))


def make_room(edges: EdgeBuffer, n_needed: jax.Array) -> EdgeBuffer:
    """Remove the oldest valid edges (ties: lower slot first) until `n_needed` () slots are free."""
    e_max = edges.valid.shape[0]
    n_remove = jnp.maximum(n_needed - jnp.sum(~edges.valid), 0)
    key = jnp.where(edges.valid, edges.age, -1)
    order = jnp.argsort(-key, stable=True)  # oldest first
    rank = jnp.zeros((e_max,), jnp.int32).at[order].set(jnp.arange(e_max, dtype=jnp.int32))
    return remove_edges(edges, edges.valid & (rank < n_remove))


def local_edges(
    kf_valid: jax.Array, t0: jax.Array, t1: jax.Array, radius: int
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Neighbourhood edges (i, j), 0 < |i − j| ≤ radius, both endpoints valid slots in [t0, t1).

    Args:
        kf_valid: (N,) bool; t0, t1: () int window; radius: static.

    Returns:
        ii, jj, mask, each (N·2·radius,).
    """
    n = kf_valid.shape[0]
    offs = jnp.array([o for o in range(-radius, radius + 1) if o != 0], jnp.int32)
    ii = jnp.repeat(jnp.arange(n, dtype=jnp.int32), offs.shape[0])
    jj = ii + jnp.tile(offs, n)
    inside = (jj >= t0) & (jj < t1) & (ii >= t0) & (ii < t1)
    jj_c = jnp.clip(jj, 0, n - 1)
    return ii, jj_c, inside & kf_valid[ii] & kf_valid[jj_c]


def _box(n: int, i: jax.Array, j: jax.Array, nms: int) -> jax.Array:
    """(N, N) cells within the (2·nms+1)² box around (i, j)."""
    r = jnp.arange(n)
    return (jnp.abs(r[:, None] - i) <= nms) & (jnp.abs(r[None, :] - j) <= nms)


def greedy_pairs(
    dist: jax.Array,
    candidate: jax.Array,
    suppressed: jax.Array,
    nms: int,
    thresh: jax.Array,
    budget: jax.Array,
    *,
    k_cand: int,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Greedy pair selection in ascending distance with box non-maximum suppression.

    Visits the `k_cand` candidate pairs of smallest distance; skips suppressed ones and those with
    `dist > thresh`; stops adding once `budget` () directed edges were reached. Every accepted
    pair (i, j) gives edges (i, j) and (j, i) and suppresses its (2·nms+1)² box.

    Args:
        dist: (N, N) frame distances; candidate: (N, N) bool; suppressed: (N, N) bool.
        nms: static box radius; thresh: () distance limit; budget: () int.
        k_cand: static number of candidates visited.

    Returns:
        ii, jj (2·k_cand,) int32, mask (2·k_cand,) bool, and the number of candidates that passed
        all tests but did not fit the budget.
    """
    n = dist.shape[0]
    key = jnp.where(candidate, dist, jnp.inf).reshape(-1)
    neg, flat = jax.lax.top_k(-key, k_cand)
    ci, cj = (flat // n).astype(jnp.int32), (flat % n).astype(jnp.int32)

    def body(s, carry):
        sup, take, count, over = carry
        i, j = ci[s], cj[s]
        ok = jnp.isfinite(neg[s]) & ~sup[i, j] & (-neg[s] <= thresh)
        fits = ok & (count < budget)
        sup = jnp.where(fits, sup | _box(n, i, j, nms), sup)
        return sup, take.at[s].set(fits), count + 2 * fits, over + (ok & ~fits)

    init = (suppressed, jnp.zeros((k_cand,), bool), jnp.int32(0), jnp.int32(0))
    _, take, _, over = jax.lax.fori_loop(0, k_cand, body, init)
    ii = jnp.concatenate([ci, cj])
    jj = jnp.concatenate([cj, ci])
    return ii, jj, jnp.concatenate([take, take]), over


def proximity_edges(
    dist: jax.Array,
    kf_valid: jax.Array,
    edges: EdgeBuffer,
    t0: jax.Array,
    t1: jax.Array,
    t: jax.Array,
    *,
    rad: int,
    nms: int,
    thresh: jax.Array,
    max_factors: jax.Array,
    k_cand: int,
) -> tuple[jax.Array, jax.Array, jax.Array, dict[str, jax.Array]]:
    """Candidate edges of DROID's `add_proximity_factors` (IG/GO-SLAM box NMS, §6.5).

    Sources i ∈ [t0, t), targets j ∈ [t1, t) with j ≤ i − rad and dist ≤ 100; neighbourhoods of
    existing edges are suppressed; forced local edges j ∈ [i − rad, i) in both directions; then
    the greedy selection of `greedy_pairs` until the edge list exceeds `max_factors`.

    Args:
        dist: (N, N) bidirectional frame distance; kf_valid: (N,) bool; edges: existing edges.
        t0, t1, t: () int (sources from t0, targets from t1, t = number of keyframes).
        rad, nms, k_cand: static; thresh, max_factors: () traced.

    Returns:
        ii, jj, mask (N·rad·2 + 2·k_cand,) for `add_edges`, and metrics `n_over_budget`.
    """
    n = dist.shape[0]
    r = jnp.arange(n)
    src = (r >= t0) & (r < t) & kf_valid
    tgt = (r >= t1) & (r < t) & kf_valid
    sup = jnp.zeros((n, n), bool)

    def suppress_edge(e, sup):
        box = _box(n, edges.ii[e], edges.jj[e], nms)
        return jnp.where(edges.valid[e], sup | box, sup)

    sup = jax.lax.fori_loop(0, edges.valid.shape[0], suppress_edge, sup)
    # forced local edges (i, j), j in [i - rad, i), and their reverse
    offs = jnp.arange(1, rad + 1, dtype=jnp.int32)
    fi = jnp.repeat(r.astype(jnp.int32), rad)
    fj = fi - jnp.tile(offs, n)
    fmask = src[fi] & (fj >= 0) & kf_valid[jnp.clip(fj, 0, n - 1)]
    fj = jnp.clip(fj, 0, n - 1)

    def suppress_forced(e, sup):
        return jnp.where(fmask[e], sup | _box(n, fi[e], fj[e], nms), sup)

    sup = jax.lax.fori_loop(0, fi.shape[0], suppress_forced, sup)
    cand = src[:, None] & tgt[None, :] & (r[None, :] <= r[:, None] - rad) & (dist <= 100.0)
    n_forced = 2 * jnp.sum(fmask, dtype=jnp.int32)
    gi, gj, gmask, over = greedy_pairs(
        dist, cand, sup, nms, thresh, max_factors - n_forced, k_cand=k_cand
    )
    ii = jnp.concatenate([fi, fj, gi])
    jj = jnp.concatenate([fj, fi, gj])
    mask = jnp.concatenate([fmask, fmask, gmask])
    return ii, jj, mask, dict(n_over_budget=over)
