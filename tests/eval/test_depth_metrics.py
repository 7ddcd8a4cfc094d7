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


def test_keyframe_depth_metrics_against_numpy(tmp_path):
    """The keyframe depth summary of `igslam run` / `track`: relative errors at the ATE scale
    and the map metric's L1 of each keyframe's depth, against a direct transcription."""
    from types import SimpleNamespace

    import cv2

    from igslam_jax.evaluation import _save_depth_error, keyframe_depth_metrics

    rng = np.random.default_rng(3)
    gts = [rng.uniform(0.5, 4.0, (24, 32)) for _ in range(3)]
    gts[1][:5] = 0.0  # missing depth
    scale = 1.7
    z_est = [g * rng.uniform(0.9, 1.1, g.shape) for g in gts]
    disps = np.stack([scale / np.where(z > 0, z, 1.0) for z in z_est]).astype(np.float32)
    frames = [SimpleNamespace(gt_depth=g) for g in gts]
    m = keyframe_depth_metrics(disps, disps**-4, np.array([0, 1, 2]), frames, scale)
    rel = np.concatenate([np.abs(z - g)[g > 0] / g[g > 0] for z, g in zip(z_est, gts, strict=True)])
    np.testing.assert_allclose(m["kf_depth_rel_median"], np.median(rel), rtol=1e-4)
    np.testing.assert_allclose(m["kf_depth_rel_mean"], rel.mean(), rtol=1e-4)
    l1 = np.mean([_ref(scale / d.astype(np.float64), g) for d, g in zip(disps, gts, strict=True)])
    np.testing.assert_allclose(m["kf_depth_l1_cm"], l1, rtol=1e-3)
    assert m["kf_depth_cov_spearman"] < 1.0
    assert (
        keyframe_depth_metrics(disps, disps, np.array([0]), [SimpleNamespace(gt_depth=None)], 1.0)
        == {}
    )

    _save_depth_error(tmp_path / "d.png", z_est[1], gts[1])
    img = cv2.imread(str(tmp_path / "d.png"))
    assert img.shape == (24, 96, 3)
    assert not img[:5, 32:].any()  # no ground truth: black in the GT and error panels
    assert img[5:, 64:].any()
