"""The viewer's conversions: splat covariances and opacities against scipy's rotations, the
ground truth brought into the map frame, polylines across unknown poses, thumbnails."""

from __future__ import annotations

import numpy as onp
from scipy.spatial.transform import Rotation
from viewer_run import SCALE, SIM3, estimate_from_ground_truth, random_gaussians

from igslam_jax.viewer.page import metrics_markdown, polyline
from igslam_jax.viewer.scene import ground_truth_in_map, splats, thumbnail, valid_gaussians


def test_splats_match_an_independent_covariance():
    g = random_gaussians(50, seed=3)
    s = splats(valid_gaussians(g))
    R = Rotation.from_quat(onp.asarray(g.quats)[:, [1, 2, 3, 0]]).as_matrix()
    cov = R @ (onp.exp(2 * g.log_scales)[:, :, None] * R.transpose(0, 2, 1))
    onp.testing.assert_allclose(s.covariances, cov, rtol=1e-5, atol=1e-9)
    onp.testing.assert_allclose(s.opacities[:, 0], 1 / (1 + onp.exp(-g.logit_opacities)), 1e-6)
    onp.testing.assert_array_equal(s.centers, g.means)


def test_ground_truth_lands_on_the_estimate():
    rng = onp.random.default_rng(0)
    gt = onp.tile(onp.eye(4), (20, 1, 1))
    gt[:, :3, 3] = rng.normal(size=(20, 3))
    gt[:, :3, :3] = Rotation.random(20, random_state=1).as_matrix()
    est = estimate_from_ground_truth(gt)
    onp.testing.assert_allclose(est[3, :3, 3], SCALE * SIM3[:3, :3] @ gt[3, :3, 3] + SIM3[:3, 3])
    gt[5] = onp.nan  # a frame without ground truth stays unknown
    moved, why = ground_truth_in_map(est, gt, "sim3")
    assert why is None and onp.isnan(moved[5]).all()
    keep = onp.arange(20) != 5
    onp.testing.assert_allclose(moved[keep], est[keep, :3, 3], atol=1e-9)
    assert ground_truth_in_map(est[:2], gt[:2], "sim3")[0] is None  # too few to align
    assert ground_truth_in_map(est, None, "sim3") == (None, "the dataset has no ground-truth poses")


def test_polyline_skips_unknown_points():
    p = onp.array([[0, 0, 0], [1, 0, 0], [onp.nan] * 3, [2, 0, 0], [3, 0, 0]], float)
    onp.testing.assert_array_equal(polyline(p)[:, :, 0], [[0, 1], [2, 3]])


def test_thumbnail_and_table():
    image = onp.arange(480 * 640 * 3, dtype=onp.uint32).reshape(480, 640, 3) % 251
    small = thumbnail(image.astype(onp.uint8), max_side=160)
    assert small.shape == (120, 160, 3) and small.dtype == onp.uint8
    table = metrics_markdown({"psnr": 31.234, "lpips": None, "overflow": {"overflow_tile": 3}})
    assert "| PSNR [dB] | 31.23 |" in table and "| LPIPS | n/a |" in table
    assert "overflow_tile 3" in table and "SSIM" not in table
