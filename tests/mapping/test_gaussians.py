"""Insert / clone / split / prune keep shapes, respect capacity and never corrupt the buffer."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.mapping.gaussians import (
    densify,
    empty_gaussians,
    insert,
    prune,
    quat_to_rotmat,
)


def _cands(n, valid, seed=0):
    rng = np.random.default_rng(seed)
    g = empty_gaussians(n)
    return dataclasses.replace(
        g,
        means=jnp.asarray(rng.normal(size=(n, 3)), jnp.float32),
        log_scales=jnp.asarray(rng.normal(size=(n, 3)) - 3, jnp.float32),
        quats=jnp.asarray(rng.normal(size=(n, 4)), jnp.float32),
        logit_opacities=jnp.asarray(rng.normal(size=n), jnp.float32),
        colors=jnp.asarray(rng.uniform(size=(n, 3)), jnp.float32),
        valid=jnp.asarray(valid),
        kf_id=jnp.arange(n, dtype=jnp.int32),
    )


def _shapes(t):
    return jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), t)


def test_insert_fills_free_slots_in_order_and_counts_overflow():
    buf = empty_gaussians(8)
    buf = dataclasses.replace(buf, valid=buf.valid.at[jnp.array([1, 4])].set(True))
    cand_valid = np.array([True, False, True, True, True, True, True, True, False, True])
    cand = _cands(10, cand_valid)
    out, written, overflow = jax.jit(insert)(buf, cand)
    assert _shapes(out) == _shapes(buf)
    free = [0, 2, 3, 5, 6, 7]
    src = np.flatnonzero(cand_valid)[: len(free)]
    np.testing.assert_array_equal(np.flatnonzero(written), free)
    np.testing.assert_array_equal(np.asarray(out.means)[free], np.asarray(cand.means)[src])
    np.testing.assert_array_equal(np.asarray(out.kf_id)[free], src)
    assert bool(out.valid.all())
    assert int(overflow) == cand_valid.sum() - len(free)
    # occupied slots untouched
    np.testing.assert_array_equal(np.asarray(out.means)[[1, 4]], 0.0)


def test_prune_restores_filler():
    cand = _cands(6, np.ones(6, bool))
    buf, _, _ = insert(empty_gaussians(6), cand)
    remove = jnp.array([True, False, True, False, False, True])
    out = jax.jit(prune)(buf, remove)
    ref = empty_gaussians(6)
    for f in dataclasses.fields(out):
        a, b, c = (np.asarray(getattr(x, f.name)) for x in (out, ref, buf))
        np.testing.assert_array_equal(a[[0, 2, 5]], b[[0, 2, 5]])
        np.testing.assert_array_equal(a[[1, 3, 4]], c[[1, 3, 4]])


def test_clone_and_split():
    g = 12
    cand = _cands(4, np.ones(4, bool), seed=3)
    buf, _, _ = insert(empty_gaussians(g), cand)
    clone = jnp.zeros(g, bool).at[0].set(True)
    split = jnp.zeros(g, bool).at[2].set(True).at[3].set(True)
    out, written, overflow = jax.jit(densify)(buf, clone, split, jax.random.PRNGKey(0))
    assert _shapes(out) == _shapes(buf)
    assert int(overflow) == 0
    assert int(out.valid.sum()) == 4 + 1 + 2
    np.testing.assert_array_equal(np.flatnonzero(written), [2, 3, 4, 5, 6])
    m, s = np.asarray(buf.means), np.asarray(buf.log_scales)
    om, os_ = np.asarray(out.means), np.asarray(out.log_scales)
    # clone: exact copy into slot 4; split children of 2 and 3 in place and in slots 5, 6
    np.testing.assert_array_equal(om[4], m[0])
    np.testing.assert_array_equal(np.asarray(out.kf_id)[[4, 5, 6]], [0, 2, 3])
    for parent, kids in ((2, (2, 5)), (3, (3, 6))):
        np.testing.assert_allclose(os_[list(kids)], s[[parent, parent]] - np.log(1.6), rtol=1e-6)
        # offsets are R(q) e with e ~ N(0, diag(s^2)): in the local frame |e_j| / s_j is O(1)
        rot = np.asarray(quat_to_rotmat(buf.quats[parent]))
        for kid in kids:
            local = rot.T @ (om[kid] - m[parent]) / np.exp(s[parent])
            assert np.all(np.abs(local) < 6) and np.any(np.abs(local) > 1e-3)
    np.testing.assert_array_equal(om[[0, 1]], m[[0, 1]])


def test_split_statistics():
    """Children offsets in the parent's frame have per-axis std s (N(0, diag(s^2)) rotated)."""
    n = 4000
    q = jnp.asarray(np.tile([0.8, 0.2, -0.5, 0.1], (n, 1)), jnp.float32)
    buf = dataclasses.replace(
        empty_gaussians(2 * n),
        quats=jnp.concatenate([q, q]),
        log_scales=jnp.log(jnp.tile(jnp.array([0.1, 0.2, 0.4]), (2 * n, 1))),
        valid=jnp.arange(2 * n) < n,
    )
    out, _, _ = densify(buf, jnp.zeros(2 * n, bool), buf.valid, jax.random.PRNGKey(1))
    rot = np.asarray(quat_to_rotmat(q[0]))
    local = np.asarray(out.means) @ rot  # means started at 0
    np.testing.assert_allclose(local.std(0), [0.1, 0.2, 0.4], rtol=0.05)


def test_densify_overflow_never_corrupts():
    g = 5
    cand = _cands(4, np.ones(4, bool), seed=5)
    buf, _, _ = insert(empty_gaussians(g), cand)
    clone = jnp.array([True, True, True, False, False])
    out, written, overflow = densify(buf, clone, jnp.zeros(g, bool), jax.random.PRNGKey(0))
    assert int(overflow) == 2 and int(out.valid.sum()) == 5
    np.testing.assert_array_equal(np.asarray(out.means)[:4], np.asarray(buf.means)[:4])
    np.testing.assert_array_equal(np.asarray(out.means)[4], np.asarray(buf.means)[0])
    assert np.all(np.isfinite(np.asarray(out.means)))
