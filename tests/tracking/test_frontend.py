"""Frontend keyframe bookkeeping: removal of the second-newest keyframe (slots and edges
remapped) and insertion of a new keyframe (its initial pose and disparity)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as onp
from _keyframes import H, W, h, keyframe_buffer, w

from igslam_jax.geometry import lie
from igslam_jax.tracking import frontend, track
from igslam_jax.tracking.graph import init_edges


def test_remove_keyframe_moves_newest_and_remaps_edges():
    kf = keyframe_buffer(6)
    state = track.TrackerState(
        kf=kf,
        edges=init_edges(8, h, w),
        net=jnp.zeros((8, h, w, 2)),
        last_image=jnp.zeros((H, W, 3)),
        last_features=jax.tree_util.tree_map(lambda x: x[0], kf.features),
        last_tstamp=jnp.zeros(()),
        last_flow=jnp.zeros(()),
        last_skipped=jnp.zeros((), bool),
        initialized=jnp.ones((), bool),
        frames=jnp.asarray(18),
        last_global=jnp.asarray(0),
        metrics={},
    )
    pairs = [(5, 4), (4, 5), (4, 3), (5, 3), (3, 2)]
    e = state.edges
    e = dataclasses.replace(
        e,
        ii=e.ii.at[:5].set(jnp.asarray([p[0] for p in pairs])),
        jj=e.jj.at[:5].set(jnp.asarray([p[1] for p in pairs])),
        valid=e.valid.at[:5].set(True),
        active=e.active.at[:5].set(True),
    )
    state = dataclasses.replace(state, edges=e)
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
    kf = keyframe_buffer(3)
    feats = jax.tree_util.tree_map(lambda x: jnp.ones(x.shape[1:]), kf.features)
    img = jnp.full((H, W, 3), 7, jnp.uint8)
    out = frontend.insert_keyframe(kf, feats, img, jnp.asarray(0.5), jnp.asarray(42))
    assert int(out.count) == 4 and bool(out.valid[3]) and int(out.frame[3]) == 42
    onp.testing.assert_array_equal(out.poses[3], kf.poses[2])
    onp.testing.assert_allclose(out.disps[3], float(jnp.mean(kf.disps[2])), rtol=1e-6)
    onp.testing.assert_array_equal(out.images[3], 7)
    onp.testing.assert_array_equal(out.features.net[3], 1.0)
