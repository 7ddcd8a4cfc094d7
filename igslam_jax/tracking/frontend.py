"""DROID/IG-SLAM frontend policy with static shapes: when edges are built, updated and retired.

Keyframes live in slots 0..count-1 in temporal order. Every operation works on a fixed-size
window of NW = `frontend_window + WINDOW_MARGIN` consecutive slots ending at the newest keyframe
(gathered with `dynamic_slice`, solved, scattered back), so one compiled program serves the
whole run:

* `update`: one operator application on the active edges of the window (gathered into
  `max_factors` slots: targets, weights, damping), then `ba_iters` Gauss-Newton iterations of
  dense BA over the window's active and inactive edges (`init_ba_iters` during the warmup
  initialisation). Poses older than
  `count - frontend_window` (and the first `fix_gauge` slots) are held fixed; older slots
  reached by inactive edges keep the gauge, as DROID's window.
* `frontend_phase`: the warmup initialisation at `count == warmup` (neighbourhood edges,
  `init_iters` updates, proximity edges with rad 2, nms 2, β 0.25, `init_iters` updates, retire
  edges with ii < warmup - 4) or, for each later keyframe, the per-keyframe step (retire old
  edges, proximity edges from the 5 newest keyframes into the window, `iters1` updates,
  redundancy test of the second-newest keyframe: removed, or `iters2` more updates); both end
  with the depth covariance and upsampling of the window (`refresh_maps`). One loop, one
  `update` call site.
* `insert_keyframe` / `remove_keyframe`: the keyframe buffer's slot bookkeeping.

The edge buffer and its edge-list builders are in `graph`; global BA is in `backend`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp

from igslam_jax.config import Hyper, SlamConfig
from igslam_jax.geometry import projective
from igslam_jax.tracking import ba, covariance, operator
from igslam_jax.tracking.frame_distance import bidirectional_distance
from igslam_jax.tracking.graph import (
    EdgeBuffer,
    add_edges,
    clear_edges,
    proximity_edges,
    retire_edges,
)
from igslam_jax.tracking.state import KeyframeBuffer, TrackerState

WINDOW_MARGIN = 4  # fixed slots below the optimised window (DROID: inactive edges >= t0 - 3)
NEW_SOURCES = 5  # proximity-edge sources of a new keyframe's step: the newest keyframes
MAX_DEGREE = 24  # BA edge blocks per source frame (overflow is counted)
ETA_SCALE, ETA_EPS = 0.2, 1e-7  # BA depth damping 0.2·damping + 1e-7 (GO/IG-SLAM)


def window_size(cfg: SlamConfig) -> int:
    """NW, the static number of gathered slots."""
    return cfg.tracking.frontend_window + WINDOW_MARGIN


def edge_capacity(cfg: SlamConfig) -> int:
    """E_MAX of the local graph: `max_factors` active edges plus as many inactive ones."""
    return 2 * cfg.tracking.max_factors


# ----------------------------------------------------------------------------------------------
# Window gather / scatter and the update step


def _slice(x: jax.Array, s0: jax.Array, n: int) -> jax.Array:
    return jax.lax.dynamic_slice_in_dim(x, s0, n, axis=0)


def _unslice(x: jax.Array, part: jax.Array, s0: jax.Array) -> jax.Array:
    return jax.lax.dynamic_update_slice_in_dim(x, part.astype(x.dtype), s0, axis=0)


def depth_damping(damping: jax.Array) -> jax.Array:
    """BA depth damping `eta` (N, h, w) from the operator's damping (N, h, w) (GO/IG-SLAM)."""
    return ETA_SCALE * damping + ETA_EPS


def bundle_adjust(
    problem: ba.Problem,
    lm: jax.Array,
    ep: jax.Array,
    *,
    cfg: SlamConfig,
    initializing: jax.Array | bool = False,
) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    """The tracker's dense BA (frontend window and global): `ba_iters` GN iterations, or
    `init_ba_iters` while `initializing` (() bool, traced), with `MAX_DEGREE` edge blocks per
    source frame. Returns poses, disps and metrics as `ba.ba`."""
    tc = cfg.tracking
    iters = max(tc.ba_iters, tc.init_ba_iters)
    active = None
    if tc.init_ba_iters != tc.ba_iters:
        active = jnp.where(initializing, tc.init_ba_iters, tc.ba_iters)
    return ba.ba(
        problem, lm, ep, iters=iters, max_degree=MAX_DEGREE, backsub_quirk=tc.backsub_quirk,
        active=active,
    )  # fmt: skip


def window_start(count: jax.Array, nw: int) -> jax.Array:
    """First gathered slot: max(count - NW, 0)."""
    return jnp.maximum(count - nw, 0)


def update(
    state: TrackerState, params: Any, hyper: Hyper, *, cfg: SlamConfig
) -> tuple[TrackerState, dict[str, jax.Array]]:
    """One frontend `update()`: operator step on the window's active edges, then `ba_iters`
    Gauss-Newton iterations of dense BA over its active and inactive edges.

    Returns the new state and metrics: `ba_cost`, `ill_conditioned`, `edge_overflow`,
    `mean_weight` (over active window edges) and `upmask` (NW, h, w, 576 | 0).
    """
    tc = cfg.tracking
    nw = window_size(cfg)
    kf = state.kf
    count = kf.count
    s0 = window_start(count, nw)
    slots = s0 + jnp.arange(nw)
    e = state.edges
    use = _in_window(e, s0, count)
    act = use & e.active
    li = jnp.where(use, e.ii - s0, 0)
    lj = jnp.where(use, e.jj - s0, 0)
    feats = jax.tree_util.tree_map(lambda x: _slice(x, s0, nw), kf.features)
    poses, disps = _slice(kf.poses, s0, nw), _slice(kf.disps, s0, nw)

    # the operator runs on the active edges only, gathered into max_factors slots
    n_act = tc.max_factors
    sel = jnp.nonzero(act, size=n_act, fill_value=0)[0]
    sel_ok = jnp.arange(n_act) < jnp.sum(act)
    put = jnp.where(sel_ok, sel, e.ii.shape[0])  # scatter index; out of range = dropped
    coords1 = projective.reproject(poses, disps, kf.intrinsics, li[sel], lj[sel]).coords
    out = operator.update(
        tc.update_operator, params, feats, state.net[sel], li[sel], lj[sel], coords1,
        e.target[sel], sel_ok, e.age[sel] == 0, forward_backward=tc.matcher_fb,
        robust_k=tc.robust_k,
    )  # fmt: skip
    target = e.target.at[put].set(coords1 + out.delta, mode="drop")
    weight = e.weight.at[put].set(out.weight, mode="drop")
    net = state.net.at[put].set(out.net, mode="drop")
    a4 = act[:, None, None, None]
    is_src = jnp.zeros((nw,), bool).at[li[sel]].max(sel_ok)
    damping = jnp.where(is_src[:, None, None], out.eta, _slice(kf.damping, s0, nw))
    eta = depth_damping(damping)
    problem = ba.Problem(
        poses, disps, kf.intrinsics, li, lj, target, weight, eta, use, _fixed(slots, count, cfg)
    )
    poses, disps, m = bundle_adjust(
        problem, hyper.ba_lm, hyper.ba_ep, cfg=cfg, initializing=~state.initialized
    )
    kf = _replace(
        kf,
        poses=_unslice(kf.poses, poses, s0),
        disps=_unslice(kf.disps, disps, s0),
        damping=_unslice(kf.damping, damping, s0),
    )
    edges = _replace(e, target=target, weight=weight, age=e.age + act.astype(jnp.int32))
    npix = jnp.maximum(jnp.sum(act) * weight[0].size, 1)
    metrics = dict(
        ba_cost=m["cost"][-1],
        ill_conditioned=m["ill_conditioned"],
        edge_overflow=m["edge_overflow"],
        mean_weight=jnp.sum(jnp.where(a4, weight, 0.0)) / npix,
        upmask=out.upmask,
    )
    return _replace(state, kf=kf, edges=edges, net=net), metrics


def refresh_maps(state: TrackerState, upmask: jax.Array, *, cfg: SlamConfig) -> TrackerState:
    """Depth information and covariance of the window after BA, and upsampled disparity /
    variance.

    Both use the same edges, targets, weights and damping as the window BA. `disp_info` keeps,
    per depth, the largest data part of the depth diagonal of the normal equations over the
    window BAs the keyframe has been through (the window retires a keyframe's edges one by one
    while its depth stays where they put it); the trajectory filler reads it to know which
    depths were measured. Where the reduced system does not factorise, the previous covariance
    is kept.

    Args:
        upmask: (NW, h, w, 576) droid logits of the last update, or (NW, h, w, 0) (bilinear).
    """
    nw = window_size(cfg)
    tc = cfg.tracking
    kf = state.kf
    count = kf.count
    s0 = window_start(count, nw)
    slots = s0 + jnp.arange(nw)
    in_win = slots < count
    disps = _slice(kf.disps, s0, nw)
    e = state.edges
    use = _in_window(e, s0, count)
    problem = ba.Problem(
        poses=_slice(kf.poses, s0, nw),
        disps=disps,
        intrinsics=kf.intrinsics,
        ii=jnp.where(use, e.ii - s0, 0),
        jj=jnp.where(use, e.jj - s0, 0),
        target=e.target,
        weight=e.weight,
        eta=depth_damping(_slice(kf.damping, s0, nw)),
        valid=use,
        fixed=_fixed(slots, count, cfg),
    )
    lin = ba.linearize(problem, max_degree=MAX_DEGREE)
    data = jnp.where(in_win[:, None, None], lin.C.reshape(disps.shape) - problem.eta, 0.0)
    info = jnp.maximum(_slice(kf.disp_info, s0, nw), data)
    cov = _slice(kf.depth_cov, s0, nw)
    if tc.covariance:
        c = covariance.covariance(problem, max_degree=MAX_DEGREE, lin=lin)
        fresh = c.ok & in_win[:, None, None] & jnp.isfinite(c.depth_var)
        cov = jnp.where(fresh, c.depth_var, cov)
    keep = in_win[:, None, None]
    disps_up, cov_up = operator.upsample_keyframes(
        disps, cov, _slice(kf.images, s0, nw), upmask, tc.upsample
    )
    disps_up = jnp.where(keep, disps_up, _slice(kf.disps_up, s0, nw))
    cov_up = jnp.where(keep, cov_up, _slice(kf.depth_cov_up, s0, nw))
    kf = _replace(
        kf,
        depth_cov=_unslice(kf.depth_cov, cov, s0),
        disp_info=_unslice(kf.disp_info, info, s0),
        disps_up=_unslice(kf.disps_up, disps_up, s0),
        depth_cov_up=_unslice(kf.depth_cov_up, cov_up, s0),
    )
    return _replace(state, kf=kf)


# ----------------------------------------------------------------------------------------------
# Keyframe insertion / removal


def _per_slot(kf: KeyframeBuffer) -> dict[str, Any]:
    """The fields of the buffer with a leading KF_MAX axis."""
    return {k: getattr(kf, k) for k in _SLOT_FIELDS}


_SLOT_FIELDS = (
    "poses", "disps", "disps_up", "depth_cov", "depth_cov_up", "damping", "disp_info", "images",
    "features", "tstamp", "frame",
)  # fmt: skip


def _filler(kf: KeyframeBuffer) -> dict[str, Any]:
    """Free-slot values of one slot (as `state.init_keyframes`)."""
    one = lambda x: jnp.ones(x.shape[1:], x.dtype)  # noqa: E731
    zero = lambda x: jnp.zeros(x.shape[1:], x.dtype)  # noqa: E731
    return dict(
        poses=jnp.zeros((7,), kf.poses.dtype).at[0].set(1.0),
        disps=one(kf.disps),
        disps_up=one(kf.disps_up),
        depth_cov=one(kf.depth_cov),
        depth_cov_up=one(kf.depth_cov_up),
        damping=jnp.full(kf.damping.shape[1:], 1e-6, kf.damping.dtype),
        disp_info=zero(kf.disp_info),
        images=zero(kf.images),
        features=jax.tree_util.tree_map(zero, kf.features),
        tstamp=zero(kf.tstamp),
        frame=jnp.full((), -1, jnp.int32),
    )


def _set_slot(kf: KeyframeBuffer, slot: jax.Array, values: dict[str, Any]) -> dict[str, Any]:
    fields = _per_slot(kf)
    return {
        k: jax.tree_util.tree_map(
            lambda x, v: x.at[slot].set(jnp.asarray(v, x.dtype)), fields[k], values[k]
        )
        for k in _SLOT_FIELDS
    }


def insert_keyframe(
    kf: KeyframeBuffer, features: Any, image_u8: jax.Array, tstamp: jax.Array, frame: jax.Array
) -> KeyframeBuffer:
    """Append a keyframe at slot `count` (the caller ensures count < KF_MAX).

    Its pose starts at the previous keyframe's pose and its disparity at the mean of the previous
    keyframe's map; the first keyframe gets the identity and disparity 1.
    """
    slot = kf.count
    prev = jnp.maximum(slot - 1, 0)
    has_prev = slot > 0
    fill = _filler(kf)
    values = dict(
        fill,
        poses=jnp.where(has_prev, kf.poses[prev], fill["poses"]),
        disps=jnp.where(has_prev, jnp.mean(kf.disps[prev]), 1.0) * fill["disps"],
        disps_up=jnp.where(has_prev, jnp.mean(kf.disps[prev]), 1.0) * fill["disps_up"],
        images=image_u8,
        features=features,
        tstamp=tstamp,
        frame=frame,
    )
    fields = _set_slot(kf, slot, values)
    return _replace(kf, **fields, valid=kf.valid.at[slot].set(True), count=kf.count + 1)


def remove_keyframe(state: TrackerState, k: jax.Array) -> TrackerState:
    """Delete keyframe k = count - 2 (DROID `rm_keyframe`): slot k+1 moves to k.

    Edges touching k are deleted; indices k+1 become k.
    """
    kf = state.kf
    nxt = _per_slot(kf)
    moved = {key: jax.tree_util.tree_map(lambda x: x[k + 1], nxt[key]) for key in _SLOT_FIELDS}
    fields = _set_slot(kf, k, moved)
    kf = _replace(kf, **fields)
    fields = _set_slot(kf, k + 1, _filler(kf))
    kf = _replace(kf, **fields, valid=kf.valid.at[k + 1].set(False), count=kf.count - 1)
    e = state.edges
    e = clear_edges(e, (e.ii == k) | (e.jj == k))
    e = _replace(e, ii=jnp.where(e.ii == k + 1, k, e.ii), jj=jnp.where(e.jj == k + 1, k, e.jj))
    return _replace(state, kf=kf, edges=e)


# ----------------------------------------------------------------------------------------------
# Initialisation and the per-keyframe step


def _add(state: TrackerState, ii, jj, valid, max_active: int) -> TrackerState:
    edges, net, dropped = add_edges(
        state.edges, state.net, ii, jj, valid, state.kf, max_active=max_active
    )
    m = dict(state.metrics, edge_overflow=state.metrics["edge_overflow"] + dropped)
    return _replace(state, edges=edges, net=net, metrics=m)


def _init_edges(state: TrackerState, *, cfg: SlamConfig) -> TrackerState:
    """Neighbourhood edges 0 < |i - j| <= 3 among the warmup keyframes (initialisation)."""
    n = cfg.tracking.warmup
    a, b = jnp.meshgrid(jnp.arange(n), jnp.arange(n), indexing="ij")
    a, b = a.reshape(-1), b.reshape(-1)
    near = (jnp.abs(a - b) <= 3) & (a != b)
    return _add(state, a, b, near, cfg.tracking.max_factors)


def _init_proximity(state: TrackerState, *, cfg: SlamConfig) -> TrackerState:
    """Proximity edges over the warmup keyframes (initialisation: rad 2, nms 2, β 0.25).

    DROID adds them without retiring; here the active budget `max_factors` holds (the oldest
    neighbourhood edges retire to inactive), since the operator revises at most that many edges.
    """
    tc = cfg.tracking
    zero = jnp.zeros((), jnp.int32)
    ii, jj, valid = proximity_edges(
        state.kf, state.edges, zero, zero, jnp.asarray(tc.max_factors),
        n_src=tc.warmup, n_tgt=tc.warmup, rad=2, nms=2, thresh=tc.frontend_thresh, beta=0.25,
    )  # fmt: skip
    return _add(state, ii, jj, valid, tc.max_factors)


def _keyframe_edges(state: TrackerState, *, cfg: SlamConfig) -> TrackerState:
    """A new keyframe's edges: retire old ones, free unreachable ones, add proximity edges of
    the `NEW_SOURCES` newest keyframes."""
    tc = cfg.tracking
    count = state.kf.count
    e = state.edges
    e = retire_edges(e, e.active & (e.age > tc.max_age))
    e = clear_edges(e, e.valid & (jnp.minimum(e.ii, e.jj) < count - window_size(cfg)))
    ii, jj, valid = proximity_edges(
        state.kf, e, count - NEW_SOURCES, jnp.maximum(count - tc.frontend_window, 0),
        jnp.asarray(tc.max_factors),
        n_src=NEW_SOURCES, n_tgt=tc.frontend_window, rad=tc.frontend_radius,
        nms=tc.frontend_nms, thresh=tc.frontend_thresh, beta=tc.beta,
    )  # fmt: skip
    return _add(_replace(state, edges=e), ii, jj, valid, tc.max_factors)


def _drop_redundant(state: TrackerState, upmask: jax.Array, *, cfg: SlamConfig):
    """Remove the redundant keyframe count - 2 and remap the window's upsampling logits."""
    nw = window_size(cfg)
    count = state.kf.count
    state = remove_keyframe(state, count - 2)
    s0_old, s0_new = window_start(count, nw), window_start(count - 1, nw)
    a_old = s0_new + jnp.arange(nw)
    a_old = jnp.where(a_old >= count - 2, a_old + 1, a_old)
    return state, upmask[jnp.clip(a_old - s0_old, 0, nw - 1)]


_UPDATE_METRICS = ("ba_cost", "ill_conditioned", "edge_overflow", "mean_weight")


def frontend_phase(
    state: TrackerState,
    init: jax.Array,
    params: Any,
    hyper: Hyper,
    *,
    cfg: SlamConfig,
    bridge: jax.Array | bool = False,
) -> TrackerState:
    """Warmup initialisation (`init`) or the per-keyframe step, one program.

    `bridge` () bool: the newest keyframe is a fallback keyframe (the frame after it could not
    be matched to the keyframe before it). Its redundancy test is skipped: the second-newest
    keyframe is the one it bridges from, and removing it would leave the new keyframe linked
    only to older keyframes, at the larger motion that made the fallback necessary.

    Both are a fixed loop of `max(2·init_iters, iters1 + iters2)` slots with a single `update`
    call site (compiled once) and events at given iterations:

    * init: neighbourhood edges at 0, proximity edges at `init_iters`, updates while
      k < 2·init_iters, then retire edges with ii < warmup - 4;
    * keyframe: retire/proximity edges at 0, redundancy test at `iters1` (remove the
      second-newest keyframe and stop, or continue), updates while k < iters1 + iters2.

    Finally depth covariance and upsampled maps of the window are refreshed.
    """
    tc = cfg.tracking
    n_loop = max(2 * tc.init_iters, tc.iters1 + tc.iters2)
    h, w = state.kf.disps.shape[1:]
    c_up = 0 if tc.update_operator == "matcher" else operator.UPMASK
    upmask0 = jnp.zeros((window_size(cfg), h, w, c_up), jnp.float32)
    n_updates = jnp.where(init, 2 * tc.init_iters, tc.iters1 + tc.iters2)
    nothing = lambda s: s  # noqa: E731

    def body(k, carry):
        st, upmask, stop, m = carry
        st = jax.lax.cond(
            k == 0,
            lambda s: jax.lax.cond(
                init, functools.partial(_init_edges, cfg=cfg),
                functools.partial(_keyframe_edges, cfg=cfg), s,
            ),
            nothing, st,
        )  # fmt: skip
        st = jax.lax.cond(
            init & (k == tc.init_iters), functools.partial(_init_proximity, cfg=cfg), nothing, st
        )
        kf = st.kf
        count = kf.count
        dist = bidirectional_distance(
            kf.poses, kf.disps, kf.intrinsics, (count - 3)[None], (count - 2)[None], tc.beta
        )[0]
        redundant = ~init & ~bridge & ~stop & (k == tc.iters1) & (dist < hyper.keyframe_thresh)
        st, upmask = jax.lax.cond(
            redundant,
            functools.partial(_drop_redundant, cfg=cfg),
            lambda s, u: (s, u),
            st, upmask,
        )  # fmt: skip
        stop = stop | redundant
        run = ~stop & (k < n_updates)
        st, m_new = jax.lax.cond(
            run,
            functools.partial(update, params=params, hyper=hyper, cfg=cfg),
            lambda s: (s, dict({k: m[k] for k in _UPDATE_METRICS}, upmask=upmask)),
            st,
        )  # fmt: skip
        upmask = m_new.pop("upmask")
        ill = m["ill_conditioned"] | (run & m_new["ill_conditioned"])
        m = dict(
            m_new,
            ill_conditioned=ill,
            edge_overflow=jnp.maximum(m["edge_overflow"], m_new["edge_overflow"]),
            removed=m["removed"] | redundant,
        )
        return st, upmask, stop, m

    m0 = dict(
        ba_cost=jnp.zeros((), jnp.float32),
        ill_conditioned=jnp.zeros((), bool),
        edge_overflow=jnp.zeros((), jnp.int32),
        mean_weight=jnp.zeros((), jnp.float32),
        removed=jnp.zeros((), bool),
    )
    state, upmask, _, m = jax.lax.fori_loop(
        0, n_loop, body, (state, upmask0, jnp.zeros((), bool), m0)
    )
    e = state.edges
    old = init & e.active & (e.ii < tc.warmup - 4)
    state = _replace(state, edges=retire_edges(e, old), initialized=state.initialized | init)
    state = refresh_maps(state, upmask, cfg=cfg)
    met = dict(state.metrics)
    met["ba_cost"] = m["ba_cost"]
    met["mean_weight"] = m["mean_weight"]
    met["ill_conditioned"] = met["ill_conditioned"] + m["ill_conditioned"].astype(jnp.int32)
    met["edge_overflow"] = met["edge_overflow"] + m["edge_overflow"]
    met["removed"] = met["removed"] + m["removed"].astype(jnp.int32)
    return _replace(state, metrics=met)


def _replace(x, **kw):
    return dataclasses.replace(x, **kw)


def _in_window(e: EdgeBuffer, s0: jax.Array, count: jax.Array) -> jax.Array:
    return e.valid & (e.ii >= s0) & (e.jj >= s0) & (e.ii < count) & (e.jj < count)


def _fixed(slots: jax.Array, count: jax.Array, cfg: SlamConfig) -> jax.Array:
    tc = cfg.tracking
    return (slots < jnp.maximum(count - tc.frontend_window, tc.fix_gauge)) | (slots >= count)
