"""The tracking edge graph against independent Python / numpy references: frame distance
(explicit 3D points), edge insertion (dedup, retirement, eviction, overflow), clearing and
retiring, the frontend's proximity edges and the global flow-distance graph (brute-force greedy
box suppression with lists and sets)."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as onp
import pytest
from _ba_synthetic import make_problem
from _keyframes import h, keyframe_buffer, w

from igslam_jax.geometry import lie, projective
from igslam_jax.tracking import graph
from igslam_jax.tracking.frame_distance import (
    bidirectional_distance,
    distance_matrix,
    frame_distance,
)


def _np_frame_distance(poses, disps, intr, i, j, beta):
    """Per-pixel numpy reference with explicit 3D points."""
    h, w = disps.shape[1:]
    fx, fy, cx, cy = onp.asarray(intr)
    v, u = onp.meshgrid(onp.arange(h), onp.arange(w), indexing="ij")
    G = onp.asarray(lie.as_matrix(lie.compose(poses[j], lie.inverse(poses[i]))))
    R, t = G[:3, :3], G[:3, 3]
    d = onp.asarray(disps[i])
    ray = onp.stack([(u - cx) / fx, (v - cy) / fy, onp.ones_like(u, float)], -1)
    Xf = ray @ R.T + d[..., None] * t  # homogeneous: R·ray + d·t
    Xt = ray + d[..., None] * t
    out = []
    for X in (Xf, Xt):
        ok = X[..., 2] > 0.25
        Z = onp.where(ok, X[..., 2], 1)
        f = onp.hypot(fx * X[..., 0] / Z + cx - u, fy * X[..., 1] / Z + cy - v)
        out.append((onp.where(ok, f, 0), ok))
    (ff, vf), (ft, vt) = out
    den = (beta * vf + (1 - beta) * vt).sum()
    if den < 0.75 * h * w:
        return 1000.0
    official = onp.hypot(48, 64) / onp.hypot(h, w)  # grid px -> px of the 512x384 image's grid
    return float(official * (beta * ff * vf + (1 - beta) * ft * vt).sum() / den)


def test_frame_distance_matches_numpy(x64):
    prob = make_problem(n=4, h=6, w=8)
    poses, disps, intr = prob["poses"], prob["disps"], prob["intrinsics"]
    ii = jnp.array([0, 1, 3, 2], jnp.int32)
    jj = jnp.array([1, 0, 0, 2], jnp.int32)
    got = frame_distance(poses, disps, intr, ii, jj, 0.75)
    ref = [
        _np_frame_distance(poses, disps, intr, int(i), int(j), 0.75)
        for i, j in zip(ii, jj, strict=True)
    ]
    onp.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)
    assert abs(float(got[3])) < 1e-12  # self pair
    # a pose behind the camera: too few valid pixels -> 1000
    far = poses.at[1].set(lie.compose(lie.exp(jnp.array([0, 0, -5.0, 0, 0, 0])), poses[1]))
    assert float(frame_distance(far, disps, intr, ii[:1], jj[:1], 0.75)[0]) == 1000.0
    D = distance_matrix(poses, disps, intr, 0.75)
    onp.testing.assert_allclose(D[0, 1], 0.5 * (ref[0] + ref[1]), rtol=1e-10)
    onp.testing.assert_allclose(D, D.T)
    for beta in (0.25, 0.75):
        both = bidirectional_distance(poses, disps, intr, ii, jj, beta)
        ref = [
            0.5
            * (
                _np_frame_distance(poses, disps, intr, int(i), int(j), beta)
                + _np_frame_distance(poses, disps, intr, int(j), int(i), beta)
            )
            for i, j in zip(ii, jj, strict=True)
        ]
        onp.testing.assert_allclose(both, ref, rtol=1e-10, atol=1e-12)


def _pairs(ii, jj, mask):
    return sorted((int(a), int(b)) for a, b, m in zip(ii, jj, mask, strict=True) if m)


def _ref_proximity(dist, count, src0, tgt0, n_src, n_tgt, rad, nms, thresh, budget, existing):
    """The frontend's proximity edges (IG/GO box NMS) with Python lists and a set of
    suppressed cells; dist(i, j) a callable."""
    sup = set()

    def box(i, j):
        for a in range(i - nms, i + nms + 1):
            for b in range(j - nms, j + nms + 1):
                sup.add((a, b))

    for i, j in existing:
        box(i, j)
    out = []
    for i in range(max(src0, 0), min(src0 + n_src, count)):
        for j in range(i - rad, i):
            if j >= 0:
                out += [(i, j), (j, i)]
                box(i, j)
    cands = []
    for i in range(max(src0, 0), min(src0 + n_src, count)):
        for j in range(max(tgt0, 0), min(tgt0 + n_tgt, count)):
            if j <= i - rad and dist(i, j) <= 100:
                cands.append((dist(i, j), i, j))
    for d, i, j in sorted(cands, key=lambda c: c[0]):
        if (i, j) in sup or d > thresh:
            continue
        if len(out) > budget:
            break
        out += [(i, j), (j, i)]
        box(i, j)
    return sorted(out)


@pytest.mark.parametrize(
    "count,src0,tgt0,n_src,n_tgt,rad,nms,thresh,budget",
    [
        (10, 5, 0, 5, 10, 2, 1, 25.0, 100),  # frontend-like
        (8, 0, 0, 8, 8, 2, 2, 25.0, 100),  # init-like
        (10, 0, 0, 12, 12, 1, 2, 2.0, 12),  # global-like, tight threshold and budget
    ],
)
def test_proximity_edges_match_reference(count, src0, tgt0, n_src, n_tgt, rad, nms, thresh, budget):
    kf = keyframe_buffer(count, kf_max=12, seed=count + rad)
    edges = graph.init_edges(16, h, w)
    edges = dataclasses.replace(
        edges,
        ii=edges.ii.at[:2].set(jnp.asarray([9, 3])),
        jj=edges.jj.at[:2].set(jnp.asarray([2, 0])),
        valid=edges.valid.at[:2].set(True),
    )
    fn = jax.jit(
        functools.partial(
            graph.proximity_edges, n_src=n_src, n_tgt=n_tgt, rad=rad, nms=nms,
            thresh=thresh, beta=0.75,
        )
    )  # fmt: skip
    ii, jj, valid = fn(kf, edges, jnp.asarray(src0), jnp.asarray(tgt0), jnp.asarray(budget))
    got = sorted((int(a), int(b)) for a, b, v in zip(ii, jj, valid, strict=False) if v)

    @functools.lru_cache(None)
    def dist(i, j):
        return float(
            bidirectional_distance(
                kf.poses, kf.disps, kf.intrinsics, onp.array([i]), onp.array([j]), 0.75
            )[0]
        )

    ref = _ref_proximity(
        dist, count, src0, tgt0, n_src, n_tgt, rad, nms, thresh, budget, [(9, 2), (3, 0)]
    )
    assert got == ref
    assert len(got) > 2 * rad  # the case is not trivial


def test_add_edges_dedup_retire_and_overflow():
    kf = keyframe_buffer(6)
    edges = graph.init_edges(6, h, w)
    net = jnp.zeros((6, h, w, 2))
    ii = jnp.asarray([1, 2, 1, 3, 4])
    jj = jnp.asarray([0, 1, 0, 3, 2])  # (1, 0) twice, (3, 3) a self-edge
    edges, net, dropped = graph.add_edges(edges, net, ii, jj, jnp.ones(5, bool), kf, max_active=10)
    pairs = {
        (int(a), int(b)) for a, b, v in zip(edges.ii, edges.jj, edges.valid, strict=False) if v
    }
    assert pairs == {(1, 0), (2, 1), (4, 2)} and int(dropped) == 0
    # hidden state starts at the source keyframe's `net`; target at the reprojection
    slot = int(onp.flatnonzero(onp.asarray(edges.valid & (edges.ii == 4)))[0])
    onp.testing.assert_array_equal(net[slot], kf.features.net[4])
    ref = projective.reproject(
        kf.poses, kf.disps, kf.intrinsics, onp.array([4]), onp.array([2])
    ).coords[0]
    onp.testing.assert_allclose(edges.target[slot], ref, rtol=1e-6)
    assert float(jnp.max(jnp.abs(edges.weight))) == 0.0

    # age the edges, then add 2 more with a budget of 4 active: the oldest one retires
    edges = dataclasses.replace(
        edges, age=jnp.where(edges.ii == 2, 9, jnp.where(edges.valid, 3, 0))
    )
    edges, net, dropped = graph.add_edges(
        edges, net, jnp.asarray([5, 5]), jnp.asarray([4, 3]), jnp.ones(2, bool), kf, max_active=4
    )
    act = {(int(a), int(b)) for a, b, v in zip(edges.ii, edges.jj, edges.active, strict=False) if v}
    assert act == {(1, 0), (4, 2), (5, 4), (5, 3)}
    assert bool(jnp.any(edges.valid & ~edges.active & (edges.ii == 2)))  # retired, kept
    # full buffer: 6 slots hold 5 edges, 2 new ones -> the inactive (2, 1) is evicted
    edges, net, dropped = graph.add_edges(
        edges, net, jnp.asarray([0, 0]), jnp.asarray([4, 5]), jnp.ones(2, bool), kf, max_active=10
    )
    assert int(dropped) == 0 and int(jnp.sum(edges.valid)) == 6
    assert not bool(jnp.any(edges.valid & (edges.ii == 2) & (edges.jj == 1)))
    # no inactive edge left to evict: one more edge is dropped and counted
    edges, net, dropped = graph.add_edges(
        edges, net, jnp.asarray([3]), jnp.asarray([1]), jnp.ones(1, bool), kf, max_active=10
    )
    assert int(dropped) == 1 and int(jnp.sum(edges.valid)) == 6


def _edges(pairs, e_max, active=True):
    """A buffer holding `pairs` in its first slots with distinct targets and weights."""
    e = graph.init_edges(e_max, h, w)
    k = len(pairs)
    return dataclasses.replace(
        e,
        ii=e.ii.at[:k].set(jnp.asarray([p[0] for p in pairs])),
        jj=e.jj.at[:k].set(jnp.asarray([p[1] for p in pairs])),
        target=e.target.at[:k].set(1.0 + jnp.arange(k, dtype=jnp.float32)[:, None, None, None]),
        weight=e.weight.at[:k].set(0.5),
        age=e.age.at[:k].set(jnp.arange(1, k + 1)),
        active=e.active.at[:k].set(active),
        valid=e.valid.at[:k].set(True),
    )


def test_clear_edges_leaves_inert_zeros_and_retire_keeps_contents():
    e = _edges([(1, 0), (2, 1), (3, 2), (3, 1)], 6)
    drop = jnp.asarray([False, True, False, True, True, False])
    out = graph.clear_edges(e, drop)
    v = onp.asarray(out.valid)
    assert v.tolist() == [True, False, True, False, False, False]
    assert not onp.any(onp.asarray(out.active) & ~v)
    for name in ("ii", "jj", "target", "weight", "age"):
        x = onp.asarray(getattr(out, name))
        assert onp.all(x[~v] == 0), name
        onp.testing.assert_array_equal(x[v], onp.asarray(getattr(e, name))[v])
    # a cleared slot is free again: add_edges fills the lowest free slot first
    kf = keyframe_buffer(6)
    net = jnp.zeros((6, h, w, 2))
    out2, _, dropped = graph.add_edges(
        out, net, jnp.asarray([5]), jnp.asarray([4]), jnp.ones(1, bool), kf, max_active=10
    )
    assert int(dropped) == 0 and (int(out2.ii[1]), int(out2.jj[1])) == (5, 4)
    # retiring keeps the edge (valid, same target and weight) but makes it inactive
    ret = graph.retire_edges(e, jnp.asarray([True, False, False, True, False, False]))
    assert onp.asarray(ret.active).tolist() == [False, True, True, False, False, False]
    onp.testing.assert_array_equal(ret.valid, e.valid)
    onp.testing.assert_array_equal(ret.target, e.target)
    onp.testing.assert_array_equal(ret.weight, e.weight)


def test_proximity_edges_compile_once():
    f = jax.jit(
        functools.partial(
            graph.proximity_edges, n_src=5, n_tgt=8, rad=2, nms=1, thresh=25.0, beta=0.75
        )
    )
    edges = graph.init_edges(16, h, w)
    for count in (5, 7, 10):
        kf = keyframe_buffer(count, seed=count)
        f(kf, edges, kf.count - 5, jnp.maximum(kf.count - 8, 0), jnp.asarray(30))
    assert f._cache_size() == 1


def _np_global(D, kf_valid, radius, nms, thresh, e_max, k_cand):
    """Global graph with lists: forced consecutive edges, then the k_cand closest pairs."""
    n = D.shape[0]
    idx = [k for k in range(n) if kf_valid[k]]
    sup = onp.zeros((n, n), bool)
    out = []

    def box(i, j):
        sup[max(i - nms, 0) : i + nms + 1, max(j - nms, 0) : j + nms + 1] = True

    for a, b in zip(idx[1:], idx[:-1], strict=True):
        out += [(a, b), (b, a)]
        box(a, b)
    budget = min((radius + 2) * 2 * len(idx), e_max)
    cands = sorted((D[i, j], i * n + j) for i in idx for j in idx if j <= i - radius)
    over = 0
    for dv, f in cands[:k_cand]:
        i, j = divmod(f, n)
        if sup[i, j] or dv > thresh:
            continue
        if len(out) >= budget:
            over += 1
            continue
        out += [(i, j), (j, i)]
        box(i, j)
    return out, over


@pytest.mark.parametrize(
    "nms,radius,thresh,e_max,k_cand",
    [
        (1, 1, 25.0, 40, 144),  # every pair visited
        (1, 2, 25.0, 200, 144),  # budget (radius + 2)·2·n, not e_max
        (1, 1, 25.0, 40, 24),  # only the 24 closest pairs visited (30 edges with all)
        (0, 1, 25.0, 24, 144),  # budget reached: the rest is counted
    ],
)
def test_global_edges_match_python(x64, nms, radius, thresh, e_max, k_cand):
    prob = make_problem(n=12, h=6, w=8, all_pairs=False)
    kf_valid = onp.ones(12, bool)
    kf_valid[[4, 11]] = False
    poses, disps, intr = prob["poses"], prob["disps"], prob["intrinsics"]
    ii, jj, valid, m = graph.global_edges(
        poses,
        disps,
        intr,
        jnp.asarray(kf_valid),
        0.75,
        thresh,
        e_max=e_max,
        radius=radius,
        nms=nms,
        k_cand=k_cand,
    )
    D = onp.asarray(distance_matrix(poses, disps, intr, 0.75))
    ref, over = _np_global(D, kf_valid, radius, nms, thresh, e_max, k_cand)
    assert _pairs(ii, jj, valid) == sorted(ref)
    assert int(m["n_edges"]) == len(ref) and not bool(m["too_few"])
    assert int(m["n_dropped"]) == 2 * over
    assert not any(i in (4, 11) or j in (4, 11) for i, j in ref)
    assert len(ref) > 2 * 9  # more than the forced consecutive edges


def test_global_edges_too_few():
    prob = make_problem(n=4, h=4, w=5)
    kf_valid = jnp.array([True, False, False, False])
    _, _, valid, m = graph.global_edges(
        prob["poses"], prob["disps"], prob["intrinsics"], kf_valid, e_max=8
    )
    assert bool(m["too_few"]) and int(jnp.sum(valid)) == 0
