"""Frontend pieces against independent references: frame distance (numpy formula), proximity
edges (a Python re-statement of spec §6.5 with lists), edge insertion, keyframe removal."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as onp
import pytest

from igslam_jax.geometry import lie
from igslam_jax.tracking import frontend
from igslam_jax.tracking.operator import FrameFeatures
from igslam_jax.tracking.state import init_edges, init_keyframes

H, W = 48, 64
h, w = H // 8, W // 8
INTR = onp.array([48.0, 48.0, 31.5, 23.5])  # full resolution


def _buffer(n_kf: int, kf_max: int = 12, seed: int = 0):
    """A keyframe buffer with n_kf keyframes on a smooth random path and random depths."""
    rng = onp.random.default_rng(seed)
    feats = FrameFeatures(
        fmap=jnp.zeros((h, w, 3)), net=jnp.zeros((h, w, 2)), inp=jnp.zeros((h, w, 2))
    )
    kf = init_keyframes(kf_max, H, W, feats, INTR)
    xi = onp.zeros((kf_max, 6), onp.float32)
    xi[:n_kf, :3] = onp.cumsum(rng.normal(0, 0.05, (n_kf, 3)), axis=0)
    xi[:n_kf, 3:] = onp.cumsum(rng.normal(0, 0.02, (n_kf, 3)), axis=0)
    poses = lie.exp(jnp.asarray(xi))
    disps = onp.ones((kf_max, h, w), onp.float32)
    disps[:n_kf] = rng.uniform(0.3, 0.8, (n_kf, h, w))
    valid = onp.arange(kf_max) < n_kf
    feats = jax.tree_util.tree_map(
        lambda x: jnp.asarray(rng.normal(size=x.shape), jnp.float32), kf.features
    )
    return frontend._replace(
        kf,
        poses=poses,
        disps=jnp.asarray(disps),
        valid=jnp.asarray(valid),
        count=jnp.asarray(n_kf, jnp.int32),
        frame=jnp.where(valid, jnp.arange(kf_max) * 3, -1),
        features=feats,
    )


def _np_dist_one(Gi, Gj, d, intr, beta):
    fx, fy, cx, cy = intr
    G = Gj @ onp.linalg.inv(Gi)
    R, t = G[:3, :3], G[:3, 3]
    v, u = onp.mgrid[0:h, 0:w].astype(onp.float64)
    X = onp.stack([(u - cx) / fx, (v - cy) / fy, onp.ones_like(u)], -1)
    num = den = 0.0
    for rot, b in ((R, beta), (onp.eye(3), 1 - beta)):
        P = X @ rot.T + d[..., None] * t
        ok = P[..., 2] > 0.25
        z = onp.where(ok, P[..., 2], 1.0)
        f = onp.hypot(fx * P[..., 0] / z + cx - u, fy * P[..., 1] / z + cy - v)
        num += b * onp.sum(f * ok)
        den += b * onp.sum(ok)
    official = onp.hypot(48, 64) / onp.hypot(h, w)  # grid px -> px of the 512x384 image's grid
    return 1000.0 if den / (h * w) < 0.75 else official * num / den


def test_frame_distance_matches_numpy_formula():
    kf = _buffer(6)
    mats = onp.asarray(lie.as_matrix(kf.poses), onp.float64)
    disps = onp.asarray(kf.disps, onp.float64)
    intr = onp.asarray(kf.intrinsics, onp.float64)
    ii = onp.array([0, 1, 5, 2])
    jj = onp.array([3, 0, 1, 2])
    for beta in (0.25, 0.75):
        got = frontend.frame_distance(kf.poses, kf.disps, kf.intrinsics, ii, jj, beta)
        ref = [
            0.5
            * (
                _np_dist_one(mats[i], mats[j], disps[i], intr, beta)
                + _np_dist_one(mats[j], mats[i], disps[j], intr, beta)
            )
            for i, j in zip(ii, jj, strict=False)
        ]
        onp.testing.assert_allclose(onp.asarray(got), ref, rtol=1e-4, atol=1e-5)
    assert float(got[3]) == pytest.approx(0.0, abs=1e-6)  # a frame to itself


def _ref_proximity(dist, count, src0, tgt0, n_src, n_tgt, rad, nms, thresh, budget, existing):
    """Spec §6.5 (IG/GO box NMS) with Python lists; dist(i, j) a callable."""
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
    kf = _buffer(count, kf_max=12, seed=count + rad)
    edges = init_edges(16, h, w)
    edges = frontend._replace(
        edges,
        ii=edges.ii.at[:2].set(jnp.asarray([9, 3])),
        jj=edges.jj.at[:2].set(jnp.asarray([2, 0])),
        valid=edges.valid.at[:2].set(True),
    )
    fn = jax.jit(
        functools.partial(
            frontend.proximity_edges, n_src=n_src, n_tgt=n_tgt, rad=rad, nms=nms,
            thresh=thresh, beta=0.75,
        )
    )  # fmt: skip
    ii, jj, valid = fn(kf, edges, jnp.asarray(src0), jnp.asarray(tgt0), jnp.asarray(budget))
    got = sorted((int(a), int(b)) for a, b, v in zip(ii, jj, valid, strict=False) if v)

    @functools.lru_cache(None)
    def dist(i, j):
        return float(
            frontend.frame_distance(
                kf.poses, kf.disps, kf.intrinsics, onp.array([i]), onp.array([j]), 0.75
            )[0]
        )

    ref = _ref_proximity(
        dist, count, src0, tgt0, n_src, n_tgt, rad, nms, thresh, budget, [(9, 2), (3, 0)]
    )
    assert got == ref
    assert len(got) > 2 * rad  # the case is not trivial


def test_add_edges_dedup_retire_and_overflow():
    kf = _buffer(6)
    edges = init_edges(6, h, w)
    net = jnp.zeros((6, h, w, 2))
    ii = jnp.asarray([1, 2, 1, 3, 4])
    jj = jnp.asarray([0, 1, 0, 3, 2])  # (1, 0) twice, (3, 3) a self-edge
    edges, net, dropped = frontend.add_edges(
        edges, net, ii, jj, jnp.ones(5, bool), kf, max_active=10
    )
    pairs = {
        (int(a), int(b)) for a, b, v in zip(edges.ii, edges.jj, edges.valid, strict=False) if v
    }
    assert pairs == {(1, 0), (2, 1), (4, 2)} and int(dropped) == 0
    # hidden state starts at the source keyframe's `net`; target at the reprojection
    slot = int(onp.flatnonzero(onp.asarray(edges.valid & (edges.ii == 4)))[0])
    onp.testing.assert_array_equal(net[slot], kf.features.net[4])
    ref = frontend.projective.reproject(
        kf.poses, kf.disps, kf.intrinsics, onp.array([4]), onp.array([2])
    ).coords[0]
    onp.testing.assert_allclose(edges.target[slot], ref, rtol=1e-6)
    assert float(jnp.max(jnp.abs(edges.weight))) == 0.0

    # age the edges, then add 2 more with a budget of 4 active: the oldest one retires
    edges = frontend._replace(edges, age=jnp.where(edges.ii == 2, 9, jnp.where(edges.valid, 3, 0)))
    edges, net, dropped = frontend.add_edges(
        edges, net, jnp.asarray([5, 5]), jnp.asarray([4, 3]), jnp.ones(2, bool), kf, max_active=4
    )
    act = {(int(a), int(b)) for a, b, v in zip(edges.ii, edges.jj, edges.active, strict=False) if v}
    assert act == {(1, 0), (4, 2), (5, 4), (5, 3)}
    assert bool(jnp.any(edges.valid & ~edges.active & (edges.ii == 2)))  # retired, kept
    # full buffer: 6 slots hold 5 edges, 2 new ones -> the inactive (2, 1) is evicted
    edges, net, dropped = frontend.add_edges(
        edges, net, jnp.asarray([0, 0]), jnp.asarray([4, 5]), jnp.ones(2, bool), kf, max_active=10
    )
    assert int(dropped) == 0 and int(jnp.sum(edges.valid)) == 6
    assert not bool(jnp.any(edges.valid & (edges.ii == 2) & (edges.jj == 1)))
    # no inactive edge left to evict: one more edge is dropped and counted
    edges, net, dropped = frontend.add_edges(
        edges, net, jnp.asarray([3]), jnp.asarray([1]), jnp.ones(1, bool), kf, max_active=10
    )
    assert int(dropped) == 1 and int(jnp.sum(edges.valid)) == 6


def test_remove_keyframe_moves_newest_and_remaps_edges():
    from igslam_jax.tracking import track

    kf = _buffer(6)
    state = track.TrackerState(
        kf=kf,
        edges=init_edges(8, h, w),
        net=jnp.zeros((8, h, w, 2)),
        last_image=jnp.zeros((H, W, 3)),
        initialized=jnp.ones((), bool),
        frames=jnp.asarray(18),
        last_global=jnp.asarray(0),
        metrics={},
    )
    pairs = [(5, 4), (4, 5), (4, 3), (5, 3), (3, 2)]
    e = state.edges
    e = frontend._replace(
        e,
        ii=e.ii.at[:5].set(jnp.asarray([p[0] for p in pairs])),
        jj=e.jj.at[:5].set(jnp.asarray([p[1] for p in pairs])),
        valid=e.valid.at[:5].set(True),
        active=e.active.at[:5].set(True),
    )
    state = frontend._replace(state, edges=e)
    out = frontend.remove_keyframe(state, jnp.asarray(4))
    k = out.kf
    assert int(k.count) == 5 and onp.asarray(k.valid).tolist() == [True] * 5 + [False] * 7
    onp.testing.assert_array_equal(k.poses[4], kf.poses[5])
    onp.testing.assert_array_equal(k.disps[4], kf.disps[5])
    assert int(k.frame[4]) == int(kf.frame[5]) and int(k.frame[5]) == -1
    onp.testing.assert_array_equal(k.poses[5], lie.identity_poses(1)[0])
    onp.testing.assert_array_equal(k.disps[5], 1.0)
    got = sorted(
        (int(a), int(b))
        for a, b, v in zip(out.edges.ii, out.edges.jj, out.edges.valid, strict=False)
        if v
    )
    assert got == [(3, 2), (4, 3)]  # (5, 3) -> (4, 3); edges touching 4 gone


def test_insert_keyframe_initial_values():
    kf = _buffer(3)
    feats = jax.tree_util.tree_map(lambda x: jnp.ones(x.shape[1:]), kf.features)
    img = jnp.full((H, W, 3), 7, jnp.uint8)
    out = frontend.insert_keyframe(kf, feats, img, jnp.asarray(0.5), jnp.asarray(42))
    assert int(out.count) == 4 and bool(out.valid[3]) and int(out.frame[3]) == 42
    onp.testing.assert_array_equal(out.poses[3], kf.poses[2])
    onp.testing.assert_allclose(out.disps[3], float(jnp.mean(kf.disps[2])), rtol=1e-6)
    onp.testing.assert_array_equal(out.images[3], 7)
    onp.testing.assert_array_equal(out.features.net[3], 1.0)
