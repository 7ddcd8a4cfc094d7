"""Mapping loss vs numpy; masks; NaN/zero/inf depth masked out of loss and gradient."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from igslam_jax.mapping.losses import mapping_loss


def _np_loss(c, d, gc, gd, var, alpha, mode):
    mc = (gc.sum(-1) > 0.01)[..., None]
    md = np.isfinite(gd) & np.isfinite(var) & (gd > 0.01)
    lc = np.abs(np.where(mc, c - gc, 0)).mean()
    v = np.where(md, np.maximum(var, 1e-12), 1.0)
    w = {"inv_std": 1 / np.sqrt(v), "inv_var": 1 / v, "none": np.ones_like(v)}[mode]
    ld = np.where(md, w * np.abs(d - np.where(md, gd, 0)), 0).mean()
    return alpha * lc + (1 - alpha) * ld


@pytest.mark.parametrize("mode", ["inv_std", "inv_var", "none"])
def test_matches_numpy(mode):
    rng = np.random.default_rng(1)
    h, w = 12, 10
    c, gc = rng.uniform(size=(2, h, w, 3)).astype(np.float32)
    gc[0, :3] = 0.0  # black pixels: masked from the colour term
    d, gd = rng.uniform(0.5, 3, size=(2, h, w)).astype(np.float32)
    var = rng.uniform(0.01, 2, size=(h, w)).astype(np.float32)
    gd[1, 1], gd[2, 2], gd[3, 3], gd[4, 4] = np.nan, np.inf, 0.0, -1.0
    var[5, 5] = np.inf
    got = jax.jit(mapping_loss, static_argnames="depth_weight")(
        c, d, gc, gd, var, 0.3, depth_weight=mode
    )
    np.testing.assert_allclose(float(got), _np_loss(c, d, gc, gd, var, 0.3, mode), rtol=1e-5)


def test_bad_depth_gives_finite_gradient_and_no_influence():
    rng = np.random.default_rng(2)
    c, gc = rng.uniform(size=(2, 6, 6, 3)).astype(np.float32)
    d, gd = rng.uniform(0.5, 3, size=(2, 6, 6)).astype(np.float32)
    var = np.ones((6, 6), np.float32)
    bad = gd.copy()
    bad[0, 0], bad[1, 1], bad[2, 2] = np.nan, np.inf, 0.0

    def f(dd, target):
        return mapping_loss(c, dd, gc, target, var, jnp.float32(0.5))

    g = np.asarray(jax.grad(f)(jnp.asarray(d), jnp.asarray(bad)))
    assert np.all(np.isfinite(g))
    assert g[0, 0] == 0 and g[1, 1] == 0 and g[2, 2] == 0 and g[3, 3] != 0
