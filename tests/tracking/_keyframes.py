"""A small keyframe buffer on a smooth random path (64 × 48 images, grid 8 × 6), shared by the
frontend and graph tests."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as onp

from igslam_jax.geometry import lie
from igslam_jax.tracking.operator import FrameFeatures
from igslam_jax.tracking.state import init_keyframes

H, W = 48, 64
h, w = H // 8, W // 8
INTR = onp.array([48.0, 48.0, 31.5, 23.5])  # full resolution


def keyframe_buffer(n_kf: int, kf_max: int = 12, seed: int = 0):
    """A keyframe buffer with n_kf keyframes on a smooth random path and random depths."""
    rng = onp.random.default_rng(seed)
    feats = FrameFeatures(
        fmap=jnp.zeros((h, w, 3)), net=jnp.zeros((h, w, 2)), inp=jnp.zeros((h, w, 2))
    )
    kf = init_keyframes(kf_max, H, W, feats, INTR)
    xi = onp.zeros((kf_max, 6), onp.float32)
    xi[:n_kf, :3] = onp.cumsum(rng.normal(0, 0.05, (n_kf, 3)), axis=0)
    xi[:n_kf, 3:] = onp.cumsum(rng.normal(0, 0.02, (n_kf, 3)), axis=0)
    poses = lie.exp(jnp.asarray(xi))
    disps = onp.ones((kf_max, h, w), onp.float32)
    disps[:n_kf] = rng.uniform(0.3, 0.8, (n_kf, h, w))
    valid = onp.arange(kf_max) < n_kf
    feats = jax.tree_util.tree_map(
        lambda x: jnp.asarray(rng.normal(size=x.shape), jnp.float32), kf.features
    )
    return dataclasses.replace(
        kf,
        poses=poses,
        disps=jnp.asarray(disps),
        valid=jnp.asarray(valid),
        count=jnp.asarray(n_kf, jnp.int32),
        frame=jnp.where(valid, jnp.arange(kf_max) * 3, -1),
        features=feats,
    )
