"""Insertion options: pixel-footprint initial scale and opacity, per-level theta, the
"uncovered" insertion mask, and their config checks."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.config import MappingConfig
from igslam_jax.mapping import gaussians as gs
from igslam_jax.mapping.init import gaussians_from_depth
from igslam_jax.mapping.mapper import level_theta, uncovered

H, W = 24, 32
K = np.array([30.0, 31.0, 15.5, 11.5], np.float32)


def _plane(depth_value=2.0):
    rng = np.random.default_rng(0)
    img = rng.uniform(size=(H, W, 3)).astype(np.float32)
    depth = np.full((H, W), depth_value, np.float32) + rng.uniform(0, 0.5, (H, W)).astype(
        np.float32
    )
    return img, depth, np.eye(4, dtype=np.float32)


def test_pixel_scale_and_opacity_follow_the_formula():
    img, depth, view = _plane()
    theta, ps, op = 3.0, 0.7, 0.9
    g = gaussians_from_depth(
        img,
        depth,
        np.ones((H, W), bool),
        view,
        K,
        jax.random.PRNGKey(1),
        jnp.int32(0),
        theta=theta,
        point_size=0.01,
        init_scale="pixel",
        pixel_scale=ps,
        opacity=op,
    )
    valid = np.asarray(g.valid)
    assert valid.sum() == int(H * W / theta)
    z = np.asarray(g.means)[valid, 2]  # identity pose: world z = camera z
    sigma = ps * np.sqrt(theta) * z / np.sqrt(K[0] * K[1])
    np.testing.assert_allclose(
        np.exp(np.asarray(g.log_scales)[valid]), np.repeat(sigma[:, None], 3, 1), rtol=1e-5
    )
    opac = 1 / (1 + np.exp(-np.asarray(g.logit_opacities)[valid]))
    np.testing.assert_allclose(opac, op, rtol=1e-5)


def test_level_theta_override_and_official_rule():
    cfg = MappingConfig()
    np.testing.assert_allclose(
        [level_theta(cfg, i) for i in range(3)], [17.18, 52.43, 102.4], rtol=1e-3
    )
    cfg = dataclasses.replace(cfg, thetas=(4.0, 3.0, 2.0))
    assert [level_theta(cfg, i) for i in range(3)] == [4.0, 3.0, 2.0]


def test_uncovered_mask_marks_what_the_map_misses():
    img, depth, view = _plane()
    cfg = MappingConfig(k_tile=64, uncovered_depth=0.0)
    left = np.zeros((H, W), bool)
    left[:, : W // 2] = True
    cand = gaussians_from_depth(
        img,
        depth,
        left,
        view,
        K,
        jax.random.PRNGKey(0),
        jnp.int32(0),
        theta=1.0,
        point_size=0.01,
        init_scale="pixel",
        pixel_scale=0.8,
        opacity=0.99,
    )
    g, _, _ = gs.insert(gs.empty_gaussians(1024), cand)
    miss = np.asarray(uncovered(g, view, K, depth, cfg, H, W))
    assert miss[:, W // 2 + 3 :].all()  # nothing there
    assert not miss[2:-2, 2 : W // 2 - 3].any()  # densely covered
    assert np.asarray(uncovered(gs.empty_gaussians(64), view, K, depth, cfg, H, W)).all()
    # the depth test: the same map seen against a target 1 m further away misses everywhere
    far = dataclasses.replace(cfg, uncovered_depth=0.1)
    assert np.asarray(uncovered(g, view, K, depth + 1.0, far, H, W)).all()
