"""Depth L1 (cm) against a float64 numpy transcription of the IG-SLAM formula."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from igslam_jax.eval.depth import depth_l1_cm, depth_l1_cm_scaled


def _ref(rendered, gt, scale=None):
    s = gt.mean() / rendered.mean() if scale is None else scale
    e = np.abs(s * rendered - gt)
    e[gt <= 0.01] = 0.0
    return 100.0 * np.minimum(e, 2.0).sum() / gt.size


def _depths(seed=0):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(0.5, 4.0, (24, 32))
    gt[rng.uniform(size=gt.shape) < 0.25] = 0.0  # missing depth
    gt[0, :4] = 0.005  # below the 1 cm validity threshold
    rendered = 0.7 * gt + rng.normal(0, 0.05, gt.shape)
    rendered[3, 3:8] = 9.0  # outliers hit the 2 m clamp
    return rendered, gt


def test_per_frame_scale_matches_numpy():
    r, g = _depths()
    got = float(depth_l1_cm(jnp.asarray(r, jnp.float32), jnp.asarray(g, jnp.float32)))
    assert got == pytest.approx(_ref(r, g), rel=1e-5)


def test_explicit_scale_matches_numpy():
    r, g = _depths(1)
    got = float(depth_l1_cm_scaled(jnp.asarray(r, jnp.float32), jnp.asarray(g, jnp.float32), 1.3))
    assert got == pytest.approx(_ref(r, g, 1.3), rel=1e-5)


def test_clamp_and_mask():
    g = np.zeros((4, 4))
    g[0, 0] = 1.0
    r = np.full((4, 4), 50.0)  # huge errors everywhere, only one valid pixel
    got = float(depth_l1_cm_scaled(jnp.asarray(r), jnp.asarray(g), 1.0))
    assert got == pytest.approx(100.0 * 2.0 / 16)
