"""A small finished run directory for the viewer tests, written directly (no SLAM run): the
tiny synthetic scene's config, 300 random Gaussians in `map.ply`, an estimated trajectory that
is a similarity transform of the ground truth, six keyframes and a `metrics.json`."""

from __future__ import annotations

import json

import numpy as onp
import pytest
from slam_tiny import TINY
from viewer_run import (
    KEYFRAMES,
    NUM_FRAMES,
    NUM_GAUSSIANS,
    estimate_from_ground_truth,
    random_gaussians,
)

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.io.ply import write_ply
from igslam_jax.io.rundir import write_config
from igslam_jax.io.trajectory import write_tum_trajectory


@pytest.fixture(scope="session")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("viewer") / "run"
    out.mkdir()
    cfg = load_config(None, [*TINY, f"data.max_frames={NUM_FRAMES}"])
    write_config(out, cfg)
    dataset = open_dataset(cfg)
    est = estimate_from_ground_truth(dataset.gt_poses)
    stamps = onp.asarray(dataset.timestamps, onp.float64)
    write_tum_trajectory(out / "trajectory.txt", stamps, est)
    kf = list(KEYFRAMES)
    write_tum_trajectory(out / "keyframes.txt", stamps[kf], est[kf])
    write_ply(out / "map.ply", random_gaussians(NUM_GAUSSIANS))
    per_frame = [
        {"frame": i, "psnr": 20.0 + i / 10, "depth_l1_cm": 3.0 - i / 20} for i in (2, 7, 12)
    ]
    metrics = {"ate_rmse_m": 0.01, "psnr": 21.0, "num_keyframes": len(kf), "per_frame": per_frame}
    (out / "metrics.json").write_text(json.dumps(metrics))
    return out
