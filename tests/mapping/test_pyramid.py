"""Pyramid sizes, bilinear resize vs torch interpolate, intrinsics scaling."""

from __future__ import annotations

import numpy as np
import torch

from igslam_jax.mapping.pyramid import level_intrinsics, level_size, resize_bilinear


def test_level_sizes_as_the_code():
    assert level_size(320, 640, 0.8) == (256, 512)
    assert level_size(320, 640, 0.64) == (204, 409)
    assert level_size(384, 512, 0.64) == (245, 327)
    assert level_size(240, 320, 0.64) == (153, 204)
    assert level_size(120, 160, 1.0) == (120, 160)
    assert level_size(100, 100, 0.5) == (50, 50)


def test_resize_matches_torch_bilinear():
    rng = np.random.default_rng(0)
    img = rng.uniform(size=(37, 53, 3)).astype(np.float32)
    for h, w in [(29, 42), (23, 33), (37, 53), (50, 70)]:
        got = np.asarray(resize_bilinear(img, h, w))
        t = torch.from_numpy(img).permute(2, 0, 1)[None]
        ref = torch.nn.functional.interpolate(t, size=(h, w), mode="bilinear", align_corners=False)
        np.testing.assert_allclose(got, ref[0].permute(1, 2, 0).numpy(), atol=1e-5)
    dep = img[..., 0]
    got = np.asarray(resize_bilinear(dep, 29, 42))
    ref = torch.nn.functional.interpolate(
        torch.from_numpy(dep)[None, None], size=(29, 42), mode="bilinear", align_corners=False
    )
    np.testing.assert_allclose(got, ref[0, 0].numpy(), atol=1e-5)


def test_level_intrinsics_project_where_the_resize_samples():
    """A point at level pixel (x, y) projects, with the full K, to the full-resolution coordinate
    the resize reads for that pixel (a ramp image holds each pixel's own coordinate)."""
    H, W, h, w = 120, 160, 76, 102
    k = np.array([150.0, 140.0, 79.5, 59.5], np.float32)
    kl = np.asarray(level_intrinsics(k, (H, W), (h, w)))
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float32)
    ramp = np.asarray(resize_bilinear(np.stack([xs, ys], -1), h, w))  # sampled (X, Y)
    for x, y in [(5, 7), (50, 30), (90, 60)]:
        # ray through level pixel (x, y), at depth 2, projected with the full intrinsics
        px, py = (x - kl[2]) / kl[0] * 2.0, (y - kl[3]) / kl[1] * 2.0
        u, v = k[0] * px / 2.0 + k[2], k[1] * py / 2.0 + k[3]
        np.testing.assert_allclose([u, v], ramp[y, x], atol=1e-3)
