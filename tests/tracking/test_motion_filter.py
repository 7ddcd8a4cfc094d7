"""The motion filter on rendered views of the built-in room with known camera motion: the flow it
measures equals the ground-truth flow (from the true depth and poses, numpy), in official-grid
pixels at every working size, and the official threshold admits keyframes for slow and fast
real-camera motion, under an exposure step too."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as onp
import pytest
from scipy.spatial.transform import Rotation

from igslam_jax.data.synthetic_scene import scene_from_seed
from igslam_jax.tracking import motion_filter, operator

OFFICIAL_THRESH = 4.0  # base.yaml hyper.motion_thresh


def _moved(c2w: onp.ndarray, forward_m: float, yaw_deg: float, right_m: float = 0.0):
    """c2w moved along its own optical axis / x axis and turned about its own y axis."""
    step = onp.eye(4)
    step[:3, :3] = Rotation.from_euler("y", yaw_deg, degrees=True).as_matrix()
    step[:3, 3] = (right_m, 0.0, forward_m)
    return c2w @ step


def _intrinsics(width: int, height: int) -> onp.ndarray:
    f = 0.8 * width  # TUM's 517 px at 640 wide
    return onp.array([f, f, (width - 1) / 2, (height - 1) / 2])


def _gt_official_flow(depth0, c2w0, c2w1, intr, weight) -> float:
    """Weighted mean ground-truth flow of the grid pixels of view 0 in view 1, in official-grid
    px (grids compared by their diagonals; the official grid is 64 × 48)."""
    fx, fy, cx, cy = intr
    H, W = depth0.shape
    h, w = H // 8, W // 8
    v, u = onp.meshgrid(onp.arange(h) * 8.0, onp.arange(w) * 8.0, indexing="ij")
    z = depth0[v.astype(int), u.astype(int)]
    pts = onp.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], -1)
    rel = onp.linalg.inv(c2w1) @ c2w0
    q = pts @ rel[:3, :3].T + rel[:3, 3]
    flow = onp.hypot(fx * q[..., 0] / q[..., 2] + cx - u, fy * q[..., 1] / q[..., 2] + cy - v) / 8
    return float(onp.sum(weight * flow) / onp.sum(weight) * onp.hypot(64, 48) / onp.hypot(w, h))


_encode = jax.jit(lambda image: operator.encode("matcher", None, image))
_decide = jax.jit(
    lambda a, b, thresh: motion_filter.motion_filter("matcher", None, a, b, thresh, True)
)
_flow = jax.jit(lambda a, b: operator.motion_flow("matcher", None, a, b))
_decide_from = jax.jit(
    lambda a, b, thresh, start: motion_filter.motion_filter(
        "matcher", None, a, b, thresh, True, start
    )
)
_flow_from = jax.jit(lambda a, b, start: operator.motion_flow("matcher", None, a, b, start))


def _gt_grid_coords(depth0, c2w0, c2w1, intr) -> onp.ndarray:
    """(h, w, 2) grid px where each grid pixel of view 0 lands in view 1 (numpy)."""
    fx, fy, cx, cy = intr
    H, W = depth0.shape
    v, u = onp.meshgrid(onp.arange(H // 8) * 8.0, onp.arange(W // 8) * 8.0, indexing="ij")
    z = depth0[v.astype(int), u.astype(int)]
    pts = onp.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], -1)
    rel = onp.linalg.inv(c2w1) @ c2w0
    q = pts @ rel[:3, :3].T + rel[:3, 3]
    return onp.stack([fx * q[..., 0] / q[..., 2] + cx, fy * q[..., 1] / q[..., 2] + cy], -1) / 8


def _views(size, poses):
    scene = scene_from_seed(0)
    intr = _intrinsics(*size)
    return intr, [scene.render(c2w, intr, *size) for c2w in poses]


def _check(intr, views, poses, k, gain=1.0):
    """Decision of view k against view 0, and the ground-truth flow under its weights."""
    (rgb0, depth0), (rgb1, _) = views[0], views[k]
    f0 = _encode(jnp.asarray(rgb0))
    f1 = _encode(jnp.asarray(onp.clip(rgb1 * gain, 0.0, 1.0)))
    dec = _decide(f0, f1, OFFICIAL_THRESH)
    _, weight, _ = _flow(f0, f1)
    gt = _gt_official_flow(depth0, poses[0], poses[k], intr, onp.asarray(weight)[..., 0])
    return dec, gt


def test_slow_motion_at_320x240_becomes_a_keyframe_before_it_is_lost():
    """About 1 cm and 0.4° per frame (a handheld TUM camera): every frame is trusted, the flow
    follows the ground truth, and the official threshold admits a keyframe."""
    c2w0 = scene_from_seed(0).rig.poses(onp.zeros(1))[0]
    poses = [_moved(c2w0, 0.004 * k, 0.4 * k, 0.008 * k) for k in range(13)]
    intr, views = _views((320, 240), poses)
    first_keyframe = None
    for k in (1, 3, 6, 9, 12):
        dec, gt = _check(intr, views, poses, k)
        assert not bool(dec.skipped), k
        assert float(dec.flow) == pytest.approx(gt, rel=0.1, abs=0.15), k
        if bool(dec.is_keyframe) and first_keyframe is None:
            first_keyframe = k
    assert first_keyframe is not None and first_keyframe <= 9


def test_fast_forward_motion_is_a_keyframe():
    """30 cm forward and 5° of yaw in one step at 160 × 120: the flow is measured (not lost) and
    passes the official threshold."""
    c2w0 = scene_from_seed(0).rig.poses(onp.zeros(1))[0]
    poses = [c2w0, _moved(c2w0, 0.30, 5.0)]
    intr, views = _views((160, 120), poses)
    dec, gt = _check(intr, views, poses, 1)
    assert gt > OFFICIAL_THRESH
    assert not bool(dec.skipped) and bool(dec.is_keyframe)
    assert float(dec.flow) == pytest.approx(gt, rel=0.1)


def test_exposure_step_keeps_the_frame_trusted():
    """A +35 % auto-exposure gain step (clipped at white) between the keyframe and the frame:
    the frame stays trusted and its flow equals the flow without the step."""
    c2w0 = scene_from_seed(0).rig.poses(onp.zeros(1))[0]
    poses = [c2w0, _moved(c2w0, 0.03, 1.5, 0.02)]
    intr, views = _views((320, 240), poses)
    plain, gt = _check(intr, views, poses, 1)
    step, _ = _check(intr, views, poses, 1, gain=1.35)
    assert not bool(step.skipped)
    assert float(step.confidence) > motion_filter.MIN_MATCHED
    assert float(step.flow) == pytest.approx(float(plain.flow), rel=0.05)
    assert float(step.flow) == pytest.approx(gt, rel=0.1)


def test_unrelated_view_is_skipped():
    """A view of another part of the room (120° turn) shares nothing with the keyframe."""
    c2w0 = scene_from_seed(0).rig.poses(onp.zeros(1))[0]
    poses = [c2w0, _moved(c2w0, 0.0, 120.0)]
    intr, views = _views((160, 120), poses)
    dec, _ = _check(intr, views, poses, 1)
    assert bool(dec.skipped) and not bool(dec.is_keyframe)
    assert float(dec.flow) == 0.0


def test_fast_turn_is_matched_from_the_predicted_motion():
    """A 22° turn with 25 cm sideways in one step at 160 × 120: from zero motion the frame is out
    of the matcher's reach (and a third of the keyframe leaves the view), so it is skipped.
    Started from a prediction one grid pixel off the true reprojection (a constant-velocity
    guess), it is trusted, counted over the pixels still in view, and its flow is the
    ground-truth flow."""
    c2w0 = scene_from_seed(0).rig.poses(onp.zeros(1))[0]
    poses = [c2w0, _moved(c2w0, 0.05, 22.0, 0.25)]
    intr, views = _views((160, 120), poses)
    (rgb0, depth0), (rgb1, _) = views
    f0, f1 = _encode(jnp.asarray(rgb0)), _encode(jnp.asarray(rgb1))
    assert bool(_decide(f0, f1, OFFICIAL_THRESH).skipped)
    true = _gt_grid_coords(depth0, *poses, intr)
    start = jnp.asarray(true + onp.array([1.0, -0.5]), jnp.float32)
    dec = _decide_from(f0, f1, OFFICIAL_THRESH, start)
    assert not bool(dec.skipped) and bool(dec.is_keyframe)
    delta, weight, _ = _flow_from(f0, f1, start)
    w = onp.asarray(weight)[..., 0]
    err = onp.linalg.norm(onp.asarray(start + delta) - true, axis=-1)
    assert onp.sum(w * err) / onp.sum(w) < 0.3  # grid px: the match is the true one
    seen = (true[..., 0] >= 0) & (true[..., 0] <= 19) & (true[..., 1] >= 0) & (true[..., 1] <= 14)
    assert 0.3 < seen.mean() < 0.9  # the premise: part of the keyframe left the view
    gt = _gt_official_flow(depth0, *poses, intr, w * seen)
    assert float(dec.flow) == pytest.approx(gt, rel=0.1)
