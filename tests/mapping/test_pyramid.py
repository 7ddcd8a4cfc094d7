"""Pyramid sizes, bilinear resize vs torch interpolate, intrinsics scaling."""

from __future__ import annotations

import numpy as np
import torch

from igslam_jax.mapping.pyramid import level_size, resize_bilinear, scale_intrinsics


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


def test_intrinsics():
    k = np.array([320.0, 282.35, 319.73, 159.76], np.float32)
    np.testing.assert_allclose(scale_intrinsics(k, 0.64), k * 0.64, rtol=1e-6)
