"""Trajectory filler: keyframe bracketing against numpy `searchsorted`, the pose of a
non-keyframe refined from two ground-truth keyframes of the synthetic scene, an unmatched frame
held at its guess, and the whole trajectory (keyframes kept, only the other frames re-read)."""

from __future__ import annotations

import types

import jax.numpy as jnp
import numpy as onp
import pytest

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.geometry import lie
from igslam_jax.tracking import filler, frontend, operator
from igslam_jax.tracking.state import init_keyframes


def _kf_with_frames(frames, kf_max=8):
    feats = operator.FrameFeatures(
        fmap=jnp.zeros((2, 2, 1)), net=jnp.zeros((2, 2, 0)), inp=jnp.zeros((2, 2, 0))
    )
    kf = init_keyframes(kf_max, 16, 16, feats, onp.array([16.0, 16.0, 8.0, 8.0]))
    n = len(frames)
    fr = onp.full(kf_max, -1)
    fr[:n] = frames
    return frontend._replace(
        kf, frame=jnp.asarray(fr), valid=jnp.arange(kf_max) < n, count=jnp.asarray(n)
    )


@pytest.mark.parametrize("frames", [[0, 3, 7, 12], [0], [0, 1, 2, 9, 20, 21]])
def test_bracket_matches_searchsorted(frames):
    kf = _kf_with_frames(frames)
    fr = onp.asarray(frames)
    for t in range(0, fr[-1] + 4):
        k0 = onp.searchsorted(fr, t, side="right") - 1
        k1 = min(k0 + 1, len(fr) - 1)
        s = 0.0 if k1 == k0 else (t - fr[k0]) / (fr[k1] - fr[k0] + 1e-3)
        g0, g1, gs = filler.bracket(kf, jnp.asarray(t))
        assert (int(g0), int(g1)) == (k0, k1)
        assert float(gs) == pytest.approx(s, abs=1e-6)


def test_extrapolate_is_constant_velocity_at_most_one_interval_ahead():
    """Keyframes at frames 2 and 6 on a constant-twist path G(f) = exp(f·ξ)·G0: the guess for
    frame 8 is G(8) exactly, frame 20 stops at G(10) (one interval ahead), and a first keyframe
    has nothing to extrapolate from."""
    xi = jnp.asarray([0.01, -0.02, 0.03, 0.02, -0.01, 0.015])
    g0 = lie.exp(jnp.asarray([0.1, 0.2, -0.3, 0.05, 0.1, -0.2]))
    path = lambda f: lie.compose(lie.exp(f * xi), g0)  # noqa: E731
    kf = _kf_with_frames([2, 6])
    kf = frontend._replace(kf, poses=kf.poses.at[0].set(path(2.0)).at[1].set(path(6.0)))
    for t, want in ((8, 8.0), (20, 10.0), (6, 6.0)):
        got = filler.extrapolate(kf, jnp.asarray(1), jnp.asarray(t))
        onp.testing.assert_allclose(lie.as_matrix(got), lie.as_matrix(path(want)), atol=1e-5)
    first = filler.extrapolate(kf, jnp.asarray(0), jnp.asarray(5))
    onp.testing.assert_allclose(lie.as_matrix(first), lie.as_matrix(path(2.0)), atol=1e-6)


MEASURED = 1e3  # `disp_info` of a depth that the keyframe's edges measured well


def _two_keyframes(a: int, b: int, t: int):
    """Keyframes a and b of the synthetic scene at their ground-truth poses and depths (every
    depth measured), and the features of frame t."""
    cfg = load_config(
        None,
        ["data.synthetic.trajectory=", "data.synthetic.num_frames=40", "data.synthetic.fps=10"],
    )
    ds = SyntheticDataset(cfg)
    gt = lie.pose_from_c2w_matrix(jnp.asarray(ds.gt_poses, jnp.float32))
    H, W = cfg.camera.H_out, cfg.camera.W_out
    kind = cfg.tracking.update_operator
    feats = [operator.encode(kind, None, jnp.asarray(ds[i].image)) for i in (a, b, t)]
    kf = init_keyframes(4, H, W, feats[0], ds[0].intrinsics)
    depth = [jnp.asarray(ds[i].gt_depth[::8, ::8]) for i in (a, b)]
    kf = frontend.insert_keyframe(kf, feats[0], jnp.zeros((H, W, 3), jnp.uint8), 0.0, a)
    kf = frontend.insert_keyframe(kf, feats[1], jnp.zeros((H, W, 3), jnp.uint8), 0.0, b)
    kf = frontend._replace(
        kf,
        poses=kf.poses.at[0].set(gt[a]).at[1].set(gt[b]),
        disps=kf.disps.at[0].set(1.0 / depth[0]).at[1].set(1.0 / depth[1]),
        disp_info=kf.disp_info.at[:2].set(MEASURED),
    )
    return cfg, ds, kf, feats[2], gt


def _centre_error(pose, want) -> float:
    return float(jnp.linalg.norm(lie.inverse(pose)[4:] - lie.inverse(want)[4:]))


def test_depth_marginal_weight_is_the_flow_variance_plus_the_depth_variance():
    w = jnp.asarray([[0.0, 0.5], [1.0, 1.0]]).reshape(2, 1, 1, 2)
    jz = jnp.asarray([[3.0, 4.0], [1.0, 0.0]]).reshape(2, 1, 1, 2)  # ‖∂x/∂d‖² = 25 and 1
    info = jnp.asarray([2.0, 0.0]).reshape(2, 1, 1)
    got = filler.depth_marginal_weight(w, jz, info)
    # variance 1/(0.001·w) + 25/2 per coordinate; a depth with no information gives nothing
    want = [[0.0, 1.0 / (1.0 / (0.001 * 0.5) + 12.5) / 0.001], [0.0, 0.0]]
    onp.testing.assert_allclose(onp.asarray(got).reshape(2, 2), want, rtol=1e-5, atol=1e-8)
    same = filler.depth_marginal_weight(w, jz, jnp.full((2, 1, 1), 1e12))
    onp.testing.assert_allclose(same, w, rtol=1e-6)


def test_unmeasured_depths_do_not_pull_the_pose():
    """Keyframe b's depth is doubled over the left half of the image, where its edges matched
    nothing (`disp_info` 0): frame t past b (one keyframe, constant velocity) is fitted to the
    right half. Counted as measured (as before the filler read `disp_info`), the wrong half
    pulls the camera centre away from ground truth. Measured: 2.6 cm told, 7.4 cm untold (true
    depths everywhere: 0.3 cm; the constant-velocity guess: 13 cm)."""
    a, b, t = 0, 8, 12
    cfg, ds, kf, feats, gt = _two_keyframes(a, b, t)
    hyper = cfg.hyper.to_hyper()
    left = jnp.arange(kf.disps.shape[2]) < kf.disps.shape[2] // 2
    wrong = jnp.where(left, 2.0, 1.0) * kf.disps[1]
    bad = frontend._replace(kf, disps=kf.disps.at[1].set(wrong))
    told = frontend._replace(bad, disp_info=bad.disp_info.at[1].set(jnp.where(left, 0.0, MEASURED)))
    errs = {}
    for name, buf in (("told", told), ("untold", bad)):
        pose, _ = filler.fill_frame(buf, feats, jnp.asarray(t), None, hyper, cfg=cfg)
        errs[name] = _centre_error(pose, gt[t])
    assert errs["told"] < 0.04 and errs["untold"] > 2 * errs["told"], errs


def test_fill_frame_refines_interpolated_pose():
    a, b, t = 0, 12, 4
    cfg, ds, kf, feats_t, gt = _two_keyframes(a, b, t)
    kind = cfg.tracking.update_operator
    hyper = cfg.hyper.to_hyper()
    pose, share = filler.fill_frame(kf, feats_t, jnp.asarray(t), None, hyper, cfg=cfg)
    init = lie.interpolate(gt[a], gt[b], (t - a) / (b - a + 1e-3))

    err, err0 = _centre_error(pose, gt[t]), _centre_error(init, gt[t])
    # Measured: 9.1 cm interpolation error -> 4.4 cm. BA on ground-truth targets from the same
    # start reaches 1e-6 m, so the remainder is the matcher's outliers (p90 0.27 grid px).
    assert err < 0.6 * err0 and err < 0.06, (err, err0)
    assert float(share) > operator.LOST_MATCHED, float(share)

    # the whole trajectory: keyframes keep their buffer pose exactly, only the other frames are
    # read again, and each gets fill_frame's pose
    class Frames:
        reads: list[int] = []

        def __len__(self):
            return b + 1

        def __getitem__(self, i):
            self.reads.append(i)
            return ds[i]

    frames = Frames()
    out, held = filler.fill_trajectory(types.SimpleNamespace(kf=kf), frames, None, hyper, cfg=cfg)
    assert sorted(frames.reads) == [i for i in range(b + 1) if i not in (a, b)]
    onp.testing.assert_array_equal(out[[a, b]], kf.poses[:2])
    onp.testing.assert_allclose(out[t], pose, atol=1e-5)
    assert not held[[a, b, t]].any()

    # a frame the keyframes cannot match (here frame t turned upside down) keeps its guess.
    # Measured: matched share 0.04; refined anyway, its centre lands 74 cm off (the guess: 9 cm)
    upside_down = operator.encode(kind, None, jnp.asarray(ds[t].image[::-1, ::-1]))
    moved, share = filler.fill_frame(kf, upside_down, jnp.asarray(t), None, hyper, cfg=cfg)
    assert float(share) <= operator.LOST_MATCHED, float(share)
    images = jnp.asarray(onp.stack([ds[t].image[::-1, ::-1], ds[t].image]))
    kept, held = filler.fill_chunk(kf, images, jnp.asarray([t, t]), None, hyper, cfg=cfg)
    assert held.tolist() == [True, False]
    onp.testing.assert_allclose(kept[0], filler.guess(kf, jnp.asarray(t)), atol=1e-6)
    onp.testing.assert_allclose(kept[1], pose, atol=1e-5)
