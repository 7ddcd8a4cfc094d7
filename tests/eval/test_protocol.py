"""Evaluation frame selection and metric reduction, against brute-force definitions."""

from __future__ import annotations

import math

import pytest

from igslam_jax.eval.protocol import eval_frame_indices, summarize


def test_every_fifth_skipping_keyframes():
    kfs = [0, 3, 10, 11, 25]
    assert eval_frame_indices(30, kfs) == [5, 15, 20]
    assert eval_frame_indices(30, kfs, skip_keyframes=False) == [0, 5, 10, 15, 20, 25]


def test_start_offset_counts_tracked_frames():
    # IG-SLAM EuRoC clipping: start 400, 23 tracked frames -> 400, 405, ..., 420 (below 423).
    got = eval_frame_indices(23, [405, 3], every=5, start=400)
    assert got == [i for i in range(400, 423) if i % 5 == 0 and i != 405]


def test_invalid_stride():
    with pytest.raises(ValueError):
        eval_frame_indices(10, [], every=0)


def test_summarize_means_and_missing():
    frames = [
        {"psnr": 30.0, "ssim": 0.9, "depth_l1_cm": None},
        {"psnr": 20.0, "ssim": 0.7},
        {"psnr": 25.0, "ssim": 0.8, "lpips": 0.2},
    ]
    s = summarize(frames)
    assert s["psnr"] == pytest.approx(25.0)
    assert s["ssim"] == pytest.approx(0.8)
    assert s["lpips"] == pytest.approx(0.2)
    assert s["depth_l1_cm"] is None
    assert s["num_eval_frames"] == 3
    assert math.isnan(summarize([{"psnr": float("nan")}, {"psnr": 1.0}])["psnr"])
