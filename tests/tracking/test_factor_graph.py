"""Edge buffer operations, local/proximity builders and frame distance vs Python references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as onp
from _ba_synthetic import make_problem

from igslam_jax.geometry import lie
from igslam_jax.tracking import factor_graph as fg
from igslam_jax.tracking.frame_distance import distance_matrix, frame_distance


def _edge_set(edges):
    v = onp.asarray(edges.valid)
    return {
        (int(i), int(j))
        for i, j in zip(onp.asarray(edges.ii)[v], onp.asarray(edges.jj)[v], strict=True)
    }


def test_add_remove_age_make_room():
    h, w = 2, 3
    edges = fg.init_edges(6, h, w)
    ii = jnp.array([0, 1, 0, 2, 1, 3, 3], jnp.int32)
    jj = jnp.array([1, 0, 1, 2, 2, 0, 1], jnp.int32)
    mask = jnp.array([1, 1, 1, 1, 1, 0, 1], bool)
    tgt = jnp.arange(7 * h * w * 2, dtype=jnp.float32).reshape(7, h, w, 2)
    edges, m = fg.add_edges(edges, ii, jj, mask, tgt)
    # (0,1) twice -> once; (2,2) self-edge skipped; (3,0) masked out
    assert _edge_set(edges) == {(0, 1), (1, 0), (1, 2), (3, 1)}
    assert int(m["n_added"]) == 4 and int(m["n_dropped"]) == 0
    slot = int(onp.flatnonzero((onp.asarray(edges.ii) == 3) & onp.asarray(edges.valid))[0])
    onp.testing.assert_array_equal(edges.target[slot], tgt[6])
    assert float(jnp.abs(edges.weight).max()) == 0.0
    edges = fg.age_edges(fg.age_edges(edges))
    edges, m = fg.add_edges(
        edges,
        jnp.array([0, 2, 4], jnp.int32),
        jnp.array([1, 3, 5], jnp.int32),
        jnp.ones(3, bool),
        tgt[:3],
    )
    assert int(m["n_added"]) == 2 and int(m["n_dropped"]) == 0  # (0,1) exists
    edges, m = fg.add_edges(
        edges, jnp.array([5], jnp.int32), jnp.array([6], jnp.int32), jnp.ones(1, bool), tgt[:1]
    )
    assert int(m["n_dropped"]) == 1  # buffer full
    assert sorted(onp.asarray(edges.age)[onp.asarray(edges.valid)].tolist()) == [0, 0, 2, 2, 2, 2]
    edges = fg.make_room(edges, jnp.int32(3))  # removes three of the four age-2 edges
    assert int(jnp.sum(edges.valid)) == 3
    assert sorted(onp.asarray(edges.age)[onp.asarray(edges.valid)].tolist()) == [0, 0, 2]
    edges = fg.remove_old(edges, 1)
    assert _edge_set(edges) == {(2, 3), (4, 5)}
    edges = fg.remove_keyframe_edges(edges, jnp.int32(5))
    assert _edge_set(edges) == {(2, 3)}
    inv = ~onp.asarray(edges.valid)
    assert onp.all(onp.asarray(edges.target)[inv] == 0)


def test_local_edges_brute_force():
    kf_valid = jnp.array([1, 1, 1, 0, 1, 1, 1, 1], bool)
    ii, jj, mask = fg.local_edges(kf_valid, jnp.int32(1), jnp.int32(7), 2)
    got = {(int(i), int(j)) for i, j, m in zip(ii, jj, mask, strict=True) if m}
    ref = {
        (i, j)
        for i in range(1, 7)
        for j in range(1, 7)
        if 0 < abs(i - j) <= 2 and kf_valid[i] and kf_valid[j]
    }
    assert got == ref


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
    return float((beta * ff * vf + (1 - beta) * ft * vt).sum() / den)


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


def _np_proximity(dist, kf_valid, existing, t0, t1, t, rad, nms, thresh, max_factors):
    n = dist.shape[0]
    sup = onp.zeros((n, n), bool)

    def box(i, j):
        sup[max(i - nms, 0) : i + nms + 1, max(j - nms, 0) : j + nms + 1] = True

    for i, j in existing:
        box(i, j)
    out = []
    for i in range(t0, t):
        for j in range(i - rad, i):
            if j >= 0 and kf_valid[i] and kf_valid[j]:
                out += [(i, j), (j, i)]
                box(i, j)
    cands = sorted(
        (dist[i, j], i * n + j)
        for i in range(t0, t)
        for j in range(t1, t)
        if kf_valid[i] and kf_valid[j] and j <= i - rad and dist[i, j] <= 100
    )
    for dv, f in cands:
        i, j = divmod(f, n)
        if sup[i, j] or dv > thresh:
            continue
        if len(out) >= max_factors:
            continue
        out += [(i, j), (j, i)]
        box(i, j)
    return out


def test_proximity_edges_match_python_greedy():
    rng = onp.random.default_rng(0)
    n = 14
    a = rng.uniform(0, 30, (n, n))
    dist = onp.asarray(
        0.5 * (a + a.T) + onp.abs(onp.arange(n)[:, None] - onp.arange(n)) * 2.0, onp.float32
    )
    kf_valid = onp.ones(n, bool)
    kf_valid[12:] = False
    edges = fg.init_edges(8, 1, 1)
    edges, _ = fg.add_edges(
        edges,
        jnp.array([9, 8], jnp.int32),
        jnp.array([2, 9], jnp.int32),
        jnp.ones(2, bool),
        jnp.zeros((2, 1, 1, 2)),
    )
    kw = dict(rad=2, nms=1, thresh=jnp.float32(25.0), max_factors=jnp.int32(60), k_cand=n * n)
    ii, jj, mask, _ = fg.proximity_edges(
        jnp.asarray(dist),
        jnp.asarray(kf_valid),
        edges,
        jnp.int32(2),
        jnp.int32(0),
        jnp.int32(12),
        **kw,
    )
    got = [(int(i), int(j)) for i, j, m in zip(ii, jj, mask, strict=True) if m]
    ref = _np_proximity(dist, kf_valid, [(9, 2), (8, 9)], 2, 0, 12, 2, 1, 25.0, 60)
    assert sorted(got) == sorted(ref) and len(got) == len(set(got))
    assert len(ref) > 2 * 2 * 10  # the greedy pass contributed


def test_builders_compile_once():
    kf_valid = jnp.ones(10, bool)
    f = jax.jit(fg.proximity_edges, static_argnames=("rad", "nms", "k_cand"))
    edges = fg.init_edges(16, 1, 1)
    for t in (5, 7, 10):
        dist = jnp.asarray(onp.random.default_rng(t).uniform(0, 30, (10, 10)), jnp.float32)
        f(
            dist,
            kf_valid,
            edges,
            jnp.int32(t - 3),
            jnp.int32(0),
            jnp.int32(t),
            rad=2,
            nms=1,
            thresh=jnp.float32(25),
            max_factors=jnp.int32(30),
            k_cand=50,
        )
    assert f._cache_size() == 1
