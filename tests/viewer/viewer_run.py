"""What the viewer tests build their small finished run from (`conftest.run_dir`): random
Gaussians, and an estimated trajectory that is a known similarity transform of the ground
truth."""

from __future__ import annotations

import numpy as onp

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
    """`n` random valid Gaussians (host arrays) in a 1 m cube around (0, 0, 2)."""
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
