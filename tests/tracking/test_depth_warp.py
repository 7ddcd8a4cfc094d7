"""A new keyframe's starting depth: the last keyframe's depth carried into the new view."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as onp
import pytest

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.geometry import lie
from igslam_jax.tracking.depth_warp import warp_disparity

GRID = 8


@pytest.fixture(scope="module")
def room():
    cfg = load_config(None, ["data.synthetic.trajectory=fr1_xyz", "data.synthetic.num_frames=60"])
    return SyntheticDataset(cfg)


def _grid_view(frame):
    """World→camera pose (7,), grid disparity (h, w) and grid intrinsics of a frame."""
    z = frame.gt_depth[::GRID, ::GRID]
    disp = jnp.asarray(onp.where(z > 0, 1.0 / onp.maximum(z, 1e-6), 0.0), jnp.float32)
    pose = lie.pose_from_c2w_matrix(jnp.asarray(frame.gt_pose, jnp.float32))
    return pose, disp, jnp.asarray(frame.intrinsics, jnp.float32) / GRID


def test_identity_motion_returns_the_source_map():
    rng = onp.random.default_rng(0)
    disp = jnp.asarray(rng.uniform(0.2, 1.0, (24, 32)), jnp.float32)
    eye = lie.identity_poses(1)[0]
    k = jnp.asarray([32.0, 32.0, 15.5, 11.5])
    out = warp_disparity(eye, disp, eye, k, jnp.float32(0.5))
    onp.testing.assert_allclose(out, disp, rtol=1e-5)


def test_warped_depth_matches_the_depth_rendered_at_the_new_pose(room):
    """Frame 30's ground-truth depth carried to frame 45's pose agrees with the depth rendered
    there (an independent render of the same room), far better than the constant start."""
    pose_i, disp_i, k = _grid_view(room[30])
    pose_j, disp_j, _ = _grid_view(room[45])
    out = onp.asarray(warp_disparity(pose_i, disp_i, pose_j, k, jnp.mean(disp_i)))
    truth = onp.asarray(disp_j)
    ok = truth > 0
    rel = onp.abs(out[ok] / truth[ok] - 1.0)
    flat = onp.abs(float(jnp.mean(disp_i)) / truth[ok] - 1.0)
    unmoved = onp.abs(onp.asarray(disp_i)[ok] / truth[ok] - 1.0)
    assert onp.median(rel) < 0.02
    assert onp.median(rel) < 0.6 * onp.median(unmoved)
    assert onp.mean(rel < 0.05) > 0.85
    assert onp.median(rel) < 0.2 * onp.median(flat)


def test_a_view_that_sees_nothing_of_the_source_keeps_the_fallback(room):
    pose_i, disp_i, k = _grid_view(room[30])
    turned = lie.compose(lie.exp(jnp.asarray([0.0, 0.0, 0.0, 0.0, jnp.pi, 0.0])), pose_i)
    out = warp_disparity(pose_i, disp_i, turned, k, jnp.float32(0.37))
    onp.testing.assert_allclose(out, 0.37)
