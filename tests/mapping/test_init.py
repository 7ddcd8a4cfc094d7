"""Initialisation from depth: count, back-projection, 3-NN scale (brute force), bad depth."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.mapping.init import gaussians_from_depth, level_number, sampling_factor


def test_sampling_factors():
    assert [level_number(s) for s in (0.64, 0.8, 1.0)] == [3, 2, 1]
    np.testing.assert_allclose(
        [sampling_factor(128.0, L) for L in (3, 2, 1)], [17.18, 52.43, 102.4], rtol=1e-3
    )


def _setup(h=24, w=32, seed=0):
    rng = np.random.default_rng(seed)
    img = rng.uniform(size=(h, w, 3)).astype(np.float32)
    depth = rng.uniform(1.0, 3.0, size=(h, w)).astype(np.float32)
    ang = 0.3
    rot = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    view = np.eye(4, dtype=np.float32)
    view[:3, :3], view[:3, 3] = rot, [0.1, -0.2, 0.5]
    k = np.array([30.0, 31.0, 15.5, 11.5], np.float32)
    return img, depth, view, k


def test_backprojection_scales_and_bad_depth():
    img, depth, view, k = _setup()
    depth[0, :] = np.nan
    depth[1, :] = np.inf
    depth[2, :] = 0.0
    keep = np.ones(depth.shape, bool)
    keep[:, :4] = False
    theta = 4.0
    f = jax.jit(gaussians_from_depth, static_argnames=("theta", "point_size"))
    g = f(
        img, depth, keep, view, k, jax.random.PRNGKey(0), jnp.int32(7), theta=theta, point_size=0.02
    )
    ok = np.isfinite(depth) & (depth > 0) & keep
    valid = np.asarray(g.valid)
    assert valid.sum() == int(ok.sum() / theta)
    means = np.asarray(g.means)[valid]
    # project back: every mean lands on an integer pixel with an allowed depth
    cam = means @ view[:3, :3].T + view[:3, 3]
    u = k[0] * cam[:, 0] / cam[:, 2] + k[2]
    v = k[1] * cam[:, 1] / cam[:, 2] + k[3]
    ui, vi = np.round(u).astype(int), np.round(v).astype(int)
    np.testing.assert_allclose(u, ui, atol=1e-3)
    np.testing.assert_allclose(v, vi, atol=1e-3)
    assert ok[vi, ui].all()
    np.testing.assert_allclose(cam[:, 2], depth[vi, ui], rtol=1e-5)
    assert len(set(zip(vi, ui, strict=True))) == len(ui)  # without replacement
    np.testing.assert_array_equal(np.asarray(g.kf_id)[valid], 7)
    np.testing.assert_allclose(np.asarray(g.colors)[valid], np.floor(img[vi, ui] * 255) / 255)
    # brute-force 3-NN scale
    d2 = ((means[:, None] - means[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    dbar = np.sort(d2, axis=1)[:, :3].mean(1)
    ref = 0.5 * np.log(0.02 * np.maximum(dbar, 1e-7))
    np.testing.assert_allclose(
        np.asarray(g.log_scales)[valid], np.repeat(ref[:, None], 3, 1), rtol=1e-4, atol=1e-4
    )
    assert np.all(np.isfinite(np.asarray(g.means))) and np.all(
        np.isfinite(np.asarray(g.log_scales))
    )
    np.testing.assert_array_equal(np.asarray(g.logit_opacities)[valid], 0.0)


def test_all_invalid_depth_gives_no_gaussians():
    img, depth, view, k = _setup()
    depth[:] = np.nan
    g = gaussians_from_depth(
        img,
        depth,
        np.ones(depth.shape, bool),
        view,
        k,
        jax.random.PRNGKey(0),
        jnp.int32(0),
        theta=4.0,
        point_size=0.01,
    )
    assert not np.asarray(g.valid).any()
    assert np.all(np.isfinite(np.asarray(g.means)))
