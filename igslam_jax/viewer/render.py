"""The map rendered from a keyframe's pose, with the evaluation's renderer (host side)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as onp

from igslam_jax.config import MappingConfig
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.sequence import eval_renderer
from igslam_jax.viewer.scene import Camera, to_uint8


class MapRenderer:
    """`renderer(gaussians, c2w) -> (H, W, 3) uint8`: one compiled render per map capacity,
    reused across calls (a live run's buffer grows through a few capacity buckets, so it
    compiles once per bucket)."""

    def __init__(self, cfg: MappingConfig, camera: Camera):
        self._render = eval_renderer(cfg, camera.height, camera.width)
        self._intrinsics = jnp.asarray(camera.intrinsics)

    def __call__(self, gaussians: GaussianBuffer, c2w: onp.ndarray) -> onp.ndarray:
        """gaussians: a `GaussianBuffer`; c2w: (4, 4) camera->world."""
        w2c = jnp.asarray(onp.linalg.inv(onp.asarray(c2w, onp.float64)), jnp.float32)
        return to_uint8(onp.asarray(self._render(gaussians, w2c, self._intrinsics).colors))
