"""A small finished run directory for the viewer tests, written directly (no SLAM run): the
tiny synthetic scene's config, 300 random Gaussians in `map.ply`, an estimated trajectory that
is a similarity transform of the ground truth, six keyframes and a `metrics.json`."""

from __future__ import annotations

import json

import numpy as onp
import pytest
from slam_tiny import TINY

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.io.ply import write_ply
from igslam_jax.io.rundir import write_config
from igslam_jax.io.trajectory import write_tum_trajectory
from igslam_jax.mapping.gaussians import GaussianBuffer

NUM_FRAMES = 30
NUM_GAUSSIANS = 300
KEYFRAMES = tuple(range(0, NUM_FRAMES, 5))
# the estimate = S @ ground truth: scale 0.5, 30 degrees about z, a shift (a monocular run's
# estimate lives in its own frame and scale)
_C, _S = onp.cos(onp.pi / 6), onp.sin(onp.pi / 6)
SIM3 = onp.array([[_C, -_S, 0, 0.3], [_S, _C, 0, -0.2], [0, 0, 1, 0.1], [0, 0, 0, 1]])
SCALE = 0.5


def random_gaussians(n: int, seed: int = 0) -> GaussianBuffer:
    """`n` random valid Gaussians (host arrays) around the origin, ~1 m across."""
    rng = onp.random.default_rng(seed)
    quats = rng.normal(size=(n, 4)).astype(onp.float32)
    return GaussianBuffer(
        means=(rng.uniform(-0.5, 0.5, (n, 3)) + [0, 0, 2]).astype(onp.float32),
        log_scales=onp.log(rng.uniform(0.02, 0.06, (n, 3))).astype(onp.float32),
        quats=quats / onp.linalg.norm(quats, axis=1, keepdims=True),
        logit_opacities=rng.normal(1.0, 0.5, n).astype(onp.float32),
        colors=rng.uniform(0, 1, (n, 3)).astype(onp.float32),
        valid=onp.ones(n, bool),
        kf_id=onp.zeros(n, onp.int32),
    )


def estimate_from_ground_truth(gt_c2w: onp.ndarray) -> onp.ndarray:
    """(N, 4, 4) camera->world of a run whose estimate is `SIM3` (scale `SCALE`) of `gt_c2w`."""
    est = onp.array(gt_c2w, onp.float64)
    est[:, :3, 3] = SCALE * gt_c2w[:, :3, 3] @ SIM3[:3, :3].T + SIM3[:3, 3]
    est[:, :3, :3] = SIM3[:3, :3] @ gt_c2w[:, :3, :3]
    return est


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
