"""The one metrics.json record (`evaluation.metrics_json`): the common keys first, in order,
null where a value does not apply; the ATE and image summaries spread into their keys; the
command's own keys after them."""

from __future__ import annotations

import numpy as np

from igslam_jax.evaluation import metrics_json, split_overflow, trajectory_metrics
from igslam_jax.io.rundir import METRIC_KEYS


def test_every_command_shape_starts_with_the_common_keys():
    gt = np.tile(np.eye(4), (6, 1, 1))
    gt[:, :3, 3] = np.random.default_rng(0).normal(size=(6, 3))
    tm = trajectory_metrics(gt, gt, "sim3")
    images = {"psnr": 30.0, "ssim": 0.9, "lpips": None, "depth_l1_cm": 1.5, "num_eval_frames": 2}
    overflow, rest = split_overflow({"kf_overflow": 0, "overflow_tile": 3, "skipped": 1})
    assert overflow == {"kf_overflow": 0, "overflow_tile": 3} and rest == {"skipped": 1}
    track = metrics_json(num_frames=6, fps=2.0, num_keyframes=3, trajectory=tm, **rest)
    mapped = metrics_json(num_frames=6, num_keyframes=2, num_gaussians=9, images=images)
    run = metrics_json(
        num_frames=6, num_keyframes=3, num_gaussians=9, trajectory=tm, images=images, x=1
    )
    for m in (track, mapped, run):
        assert tuple(m)[: len(METRIC_KEYS)] == METRIC_KEYS
        assert m["num_frames"] == 6 and m["peak_rss_mb"] > 0
    assert track["ate_rmse_m"] < 1e-9 and track["ate_scale"] is not None
    assert track["ate_error"] is None and track["skipped"] == 1
    assert all(track[k] is None for k in ("psnr", "ssim", "lpips", "depth_l1_cm", "num_gaussians"))
    assert "num_eval_frames" not in track
    assert mapped["ate_rmse_m"] is None and "ate_scale" not in mapped
    assert mapped["fps"] is None and mapped["overflow"] is None
    assert (mapped["psnr"], mapped["lpips"], mapped["num_eval_frames"]) == (30.0, None, 2)
    assert run["x"] == 1 and list(run)[-1] == "x"


def test_degenerate_ate_is_null_with_its_reason():
    gt = np.tile(np.eye(4), (6, 1, 1))
    gt[:, :3, 3] = np.random.default_rng(1).normal(size=(6, 3))
    m = metrics_json(
        num_frames=6, trajectory=trajectory_metrics(np.tile(np.eye(4), (6, 1, 1)), gt, "sim3")
    )
    assert m["ate_rmse_m"] is None and "coincident" in m["ate_error"]
