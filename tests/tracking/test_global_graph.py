"""GO-SLAM global-BA graph vs a Python reference of tracking.md §7.2."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as onp
from _ba_synthetic import make_problem

from igslam_jax.tracking.frame_distance import distance_matrix
from igslam_jax.tracking.global_graph import global_graph


def _np_global(D, kf_valid, radius, nms, thresh, e_max):
    n = D.shape[0]
    idx = [k for k in range(n) if kf_valid[k]]
    sup = onp.zeros((n, n), bool)
    out = []

    def box(i, j):
        sup[max(i - nms, 0) : i + nms + 1, max(j - nms, 0) : j + nms + 1] = True

    for a, b in zip(idx[1:], idx[:-1], strict=True):
        out += [(a, b), (b, a)]
        box(a, b)
    budget = min(6 * len(idx), e_max)
    cands = sorted((D[i, j], i * n + j) for i in idx for j in idx if j <= i - radius)
    for dv, f in cands:
        i, j = divmod(f, n)
        if sup[i, j] or dv > thresh or len(out) >= budget:
            continue
        out += [(i, j), (j, i)]
        box(i, j)
    return out


def test_global_graph_matches_python(x64):
    prob = make_problem(n=12, h=6, w=8, all_pairs=False)
    kf_valid = onp.ones(12, bool)
    kf_valid[[4, 11]] = False
    poses, disps, intr = prob["poses"], prob["disps"], prob["intrinsics"]
    ii, jj, valid, m = global_graph(
        poses, disps, intr, jnp.asarray(kf_valid), 0.75, 25.0, e_max=40, nms=1, k_cand=144
    )
    D = onp.asarray(distance_matrix(poses, disps, intr, 0.75))
    ref = _np_global(D, kf_valid, 1, 1, 25.0, 40)
    got = [(int(i), int(j)) for i, j, v in zip(ii, jj, valid, strict=True) if v]
    assert sorted(got) == sorted(ref)
    assert int(m["n_edges"]) == len(ref) and not bool(m["too_few"])
    assert not any(i in (4, 11) or j in (4, 11) for i, j in got)
    assert len(ref) > 2 * 9  # more than the forced consecutive edges


def test_global_graph_too_few():
    prob = make_problem(n=4, h=4, w=5)
    kf_valid = jnp.array([True, False, False, False])
    _, _, valid, m = global_graph(
        prob["poses"], prob["disps"], prob["intrinsics"], kf_valid, e_max=8
    )
    assert bool(m["too_few"]) and int(jnp.sum(valid)) == 0
