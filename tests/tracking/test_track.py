"""The jitted tracking step over a short synthetic run: one compilation while keyframes are
added and removed, finite state, bad input (blank, duplicate, shuffled frames) counted and
survived. Tiny images (64 × 48, grid 8 × 6) and short iteration budgets keep it fast."""

from __future__ import annotations

import dataclasses

import chex
import cv2
import jax
import jax.numpy as jnp
import numpy as onp
import pytest

from igslam_jax.config import load_config, program_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.tracking import filler, track

OVERRIDES = [
    "camera.H=48", "camera.W=64", "camera.fx=48", "camera.fy=48", "camera.cx=31.5",
    "camera.cy=23.5", "camera.H_out=48", "camera.W_out=64",
    "data.synthetic.trajectory=", "data.synthetic.num_frames=28", "data.synthetic.fps=6",
    "tracking.kf_max=12", "tracking.frontend_window=8", "tracking.warmup=4",
    "tracking.max_factors=24", "tracking.init_iters=2", "tracking.iters1=2", "tracking.iters2=1",
    "tracking.global_every=3", "tracking.global_iters=1", "tracking.global_e_max=48",
    "hyper.motion_thresh=0.4", "hyper.keyframe_thresh=0.96",
]  # fmt: skip


@pytest.fixture(scope="module")
def run():
    cfg = load_config(None, OVERRIDES)
    ds = SyntheticDataset(cfg, cache_dir=None)
    images = [ds[i].image for i in range(len(ds))]
    blank = onp.zeros_like(images[0])
    # normal frames, then a duplicate, a blank frame, a sudden jump back and forth, normal again
    seq = images[:18] + [images[17], blank, images[2], images[25], images[18]] + images[19:]
    state = track.init_tracker(cfg)
    hyper = cfg.hyper.to_hyper()
    step = track.make_track_step(program_config(cfg))  # the program of `track_sequence`
    outs = []
    for t, img in enumerate(seq):
        state, out = step(state, img, onp.float32(t / 6.0), None, hyper, **track.FRAME)
        outs.append(jax.device_get(out))
        chex.assert_tree_all_finite(state.kf.poses)
    return step, state, outs


def test_compiles_once_with_keyframes_added_and_removed(run):
    step, state, outs = run
    m = jax.device_get(state.metrics)
    assert step._cache_size() == 1
    assert int(m["keyframes_added"]) >= 8
    assert int(m["removed"]) >= 1  # a keyframe removal happened inside the compiled step
    assert int(m["global_ba_runs"]) >= 1
    assert bool(state.initialized)
    counts = [int(o["num_keyframes"]) for o in outs]
    assert any(b < a for a, b in zip(counts, counts[1:], strict=False)) or int(m["removed"]) > 0


def test_state_finite_and_consistent(run):
    _, state, _ = run
    kf = jax.device_get(state.kf)
    n = int(kf.count)
    chex.assert_tree_all_finite((kf.poses, kf.disps, kf.disps_up, kf.depth_cov, kf.depth_cov_up))
    onp.testing.assert_array_equal(kf.valid, onp.arange(len(kf.valid)) < n)
    frames = kf.frame[:n]
    assert onp.all(onp.diff(frames) > 0)  # temporal order in slots 0..count-1
    assert onp.all(kf.frame[n:] == -1)
    e = jax.device_get(state.edges)
    assert onp.all(e.ii[e.valid] < n) and onp.all(e.jj[e.valid] < n)
    assert onp.all(e.ii[e.valid] != e.jj[e.valid])
    assert onp.all(kf.depth_cov[:n] > 0)


def test_bad_input_is_reported_and_tracking_continues(run):
    _, state, outs = run
    m = jax.device_get(state.metrics)
    assert not bool(outs[18]["is_keyframe"])  # duplicate of frame 17: no motion
    assert int(m["duplicate"]) == 1
    assert bool(outs[19]["skipped"]) and not bool(outs[19]["is_keyframe"])  # blank frame
    assert int(m["skipped"]) + int(m["tracking_lost"]) >= 2  # blank + at least one jump
    # tracking continues: after the jump back (frames 20 and 21) a frame is a keyframe again
    # within two frames unless the (tiny) buffer is full, and the frames after it are matched
    assert any(bool(o["is_keyframe"]) for o in outs[21:24]) or int(m["kf_overflow"]) > 0
    assert not bool(outs[24]["skipped"])
    for o in outs:
        assert onp.all(onp.isfinite(o["pose"]))


def test_previous_frame_becomes_keyframe_when_the_current_one_cannot_be_matched(run):
    """Frame 1 moved (more than half the threshold, not a keyframe); frame 2 cannot be matched
    to the keyframe (a view turned upside down): frame 1 becomes the keyframe, frame 2 is
    skipped. Without the fallback the last keyframe would never move on."""
    step = run[0]
    cfg = load_config(None, OVERRIDES)
    ds = SyntheticDataset(cfg, cache_dir=None)
    img0, img1 = ds[0].image, ds[4].image
    feats = [track.operator.encode("matcher", None, im) for im in (img0, img1)]
    flow = float(track.motion_filter.motion_filter("matcher", None, *feats, 1e9, True).flow)
    assert flow > 0
    hyper = load_config(None, [*OVERRIDES, f"hyper.motion_thresh={1.5 * flow}"]).hyper.to_hyper()
    state = track.init_tracker(cfg)
    outs = []
    for t, img in enumerate((img0, img1, onp.ascontiguousarray(img0[::-1, ::-1]))):
        state, out = step(state, img, onp.float32(t / 6.0), None, hyper)
        outs.append(jax.device_get(out))
    assert [bool(o["is_keyframe"]) for o in outs] == [True, False, True]
    assert bool(outs[2]["skipped"])
    kf = jax.device_get(state.kf)
    assert int(kf.count) == 2
    onp.testing.assert_array_equal(kf.frame[:2], [0, 1])
    onp.testing.assert_array_equal(kf.images[1], onp.asarray(track.to_uint8(img1)))


def _rolling_views(angles, height: int = 48, width: int = 64, seed: int = 3) -> list:
    """Centre crops of one smooth random texture, rolled about the optical axis by each of
    `angles` (degrees)."""
    rng = onp.random.default_rng(seed)
    big = cv2.GaussianBlur(rng.random((160, 160, 3)).astype(onp.float32), (0, 0), 1.5)
    big = (big - big.min()) / (big.max() - big.min())
    y0, x0 = 80 - height // 2, 80 - width // 2
    views = []
    for angle in angles:
        roll = cv2.getRotationMatrix2D((79.5, 79.5), angle, 1.0)
        view = cv2.warpAffine(big, roll, (160, 160), flags=cv2.INTER_LINEAR)
        views.append(onp.ascontiguousarray(view[y0 : y0 + height, x0 : x0 + width]))
    return views


def _roll_hyper(cfg, views, **kw):
    """Knobs with a motion threshold that no frame passes (1.5 times a 9-degree roll)."""
    feats = [track.operator.encode("matcher", None, im) for im in views[:2]]
    near = track.motion_filter.motion_filter("matcher", None, *feats, 1e9, True)
    return cfg.hyper.to_hyper(motion_thresh=1.5 * float(near.flow), **kw)


def _track_views(step, cfg, views, hyper):
    """Track `views` from a fresh state; returns the final state and every frame's output."""
    state = track.init_tracker(cfg)
    outs = []
    for t, img in enumerate(views):
        state, out = step(state, img, onp.float32(t / 6.0), None, hyper)
        outs.append(jax.device_get(out))
        chex.assert_tree_all_finite((state.kf.poses, state.kf.disps))
    return state, outs


def test_fallback_keyframes_chain_through_a_fast_roll(run):
    """A roll of 9 degrees per frame: each frame matches the one before it from zero motion,
    none matches the frame two back. Until initialisation the keyframe must follow the roll
    frame by frame through fallbacks (before, the first fallback keyframe was never left again
    and every later frame was skipped against it). Once the keyframes have poses, frame 5,
    two rolls from the last keyframe, is matched from its constant-velocity prediction and
    becomes a keyframe itself."""
    step = run[0]
    cfg = load_config(None, OVERRIDES)
    views = _rolling_views([9.0 * k for k in range(6)])
    feats = [track.operator.encode("matcher", None, im) for im in views]
    near = track.motion_filter.motion_filter("matcher", None, feats[0], feats[1], 1e9, True)
    far = track.motion_filter.motion_filter("matcher", None, feats[0], feats[2], 1e9, True)
    assert not bool(near.skipped) and bool(far.skipped)  # the premise of the test
    hyper = _roll_hyper(cfg, views)
    state, outs = _track_views(step, cfg, views, hyper)
    kf = jax.device_get(state.kf)
    onp.testing.assert_array_equal(kf.frame[: int(kf.count)], [0, 1, 2, 3, 5])
    assert not bool(outs[5]["skipped"]) and bool(outs[5]["is_keyframe"])


def test_fallback_keyframes_survive_the_redundancy_test(run):
    """The roll speeds up from 9 to 18 degrees per frame after initialisation, with a keyframe
    threshold that calls every keyframe redundant. No frame matches the last keyframe, from
    zero motion or from its constant-velocity prediction, so each previous frame becomes a
    fallback keyframe, and the current frame matches it only from the prediction. A fallback
    keyframe skips the redundancy test: otherwise it would remove the keyframe it bridges from
    and match only the keyframe two rolls back, and tracking would be lost."""
    step = run[0]
    cfg = load_config(None, OVERRIDES)
    views = _rolling_views([0, 9, 18, 27, 36, 54, 72, 90])
    hyper = _roll_hyper(cfg, views, keyframe_thresh=1e6)
    state, _ = _track_views(step, cfg, views, hyper)
    kf, m = jax.device_get((state.kf, state.metrics))
    onp.testing.assert_array_equal(kf.frame[: int(kf.count)], range(7))
    assert int(m["tracking_lost"]) == 0 and int(m["removed"]) == 0


def test_frames_after_a_break_are_tried_and_counted_as_lost(run):
    """After initialisation the view cuts to three frames of an unrelated texture, then the
    roll resumes. The first unrelated frame makes the previous frame a fallback keyframe; each
    later one makes the unrelated frame before it a candidate keyframe, which the frontend
    cannot match and rolls back: two `tracking_lost`, the keyframes unchanged, and tracking
    goes on when the roll resumes. Before, a frame after a break was never tried again, and
    nothing but `skipped` told of the break."""
    step = run[0]
    cfg = load_config(None, OVERRIDES)
    views = _rolling_views([0, 9, 18, 27, 36])
    views += _rolling_views([0, 30, 60], seed=11) + _rolling_views([45])
    hyper = _roll_hyper(cfg, views)
    state, outs = _track_views(step, cfg, views, hyper)
    kf, m = jax.device_get((state.kf, state.metrics))
    onp.testing.assert_array_equal(kf.frame[: int(kf.count)], [0, 1, 2, 3, 4])
    assert [bool(o["lost"]) for o in outs] == [False] * 6 + [True, True, False]
    assert int(m["tracking_lost"]) == 2
    assert not bool(outs[8]["skipped"])


def test_a_keyframe_is_lost_only_when_its_best_edge_fails():
    """Two edges out of the newest keyframe, one matched at 0.8 of what its pixels could get,
    one at 0.1 (an older keyframe beyond the matcher's reach): the keyframe's matched share is
    the best edge's, 0.8, not their mean, which a fast turn would push under the threshold."""
    cfg = load_config(None, OVERRIDES)
    state = track.init_tracker(cfg)
    kf, e = state.kf, state.edges
    h, w = kf.disps.shape[1:]
    rng = onp.random.default_rng(0)
    matchable = jnp.asarray(rng.uniform(0.2, 1.0, (h, w, 2)), jnp.float32)
    kf = dataclasses.replace(kf, count=jnp.asarray(3), valid=jnp.arange(kf.valid.shape[0]) < 3)
    edges = [(2, 0, 0.1), (2, 1, 0.8), (0, 1, 0.0)]  # (ii, jj, matched fraction)
    weight = e.weight
    for k, (_, _, f) in enumerate(edges):
        weight = weight.at[k].set(f * matchable)
    n = len(edges)
    e = dataclasses.replace(
        e,
        ii=e.ii.at[:n].set([a for a, _, _ in edges]),
        jj=e.jj.at[:n].set([b for _, b, _ in edges]),
        valid=e.valid.at[:n].set(True),
        weight=weight,
    )
    share = track._new_kf_matched(dataclasses.replace(state, kf=kf, edges=e), matchable)
    assert float(share) == pytest.approx(0.8, rel=1e-5)


def test_track_sequence_final_ba_in_the_step_and_filler(monkeypatch):
    """The final global BA runs through the per-frame program (one compilation in all), the
    filler fills every frame, and a tracker that never initialised skips the filler."""
    cfg = load_config(None, OVERRIDES)
    ds = SyntheticDataset(cfg, cache_dir=None)
    res = track.track_sequence(cfg, cfg.hyper.to_hyper(), ds, progress=False)
    m = res.metrics
    assert m["compilations"] == 1 and m["global_ba_runs"] >= 1
    assert set(m["seconds"]) == {
        "first_step", "tracking", "global_ba", "filler_compile_wait", "filler"
    }  # fmt: skip
    assert onp.all(onp.isfinite(res.c2w)) and len(res.c2w) == len(ds)
    onp.testing.assert_array_equal(res.kf_c2w, res.c2w[res.kf_frames])

    def never(*args, **kwargs):
        raise AssertionError("the filler ran for a tracker that never initialised")

    monkeypatch.setattr(filler, "fill_trajectory", never)
    still = cfg.hyper.to_hyper(motion_thresh=100.0)
    res = track.track_sequence(cfg, still, ds, progress=False)
    assert not bool(res.state.initialized) and res.metrics["compilations"] == 1
    onp.testing.assert_allclose(res.c2w, onp.broadcast_to(onp.eye(4), res.c2w.shape), atol=1e-6)
