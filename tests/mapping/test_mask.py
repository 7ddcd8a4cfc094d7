"""Covariance mask vs an independent scipy.ndimage construction of the official mask_utils."""

from __future__ import annotations

import jax
import numpy as np
import scipy.ndimage as ndi

from igslam_jax.mapping.mask import covariance_mask


def _scipy_mask(var, threshold=0.2, k=32):
    n = (var - var.min()) / (var.max() - var.min())
    high = (ndi.maximum_filter(n, size=k, mode="mirror") > threshold).astype(float)
    r = (k - 1) // 2
    box = np.ones((2 * r + 1, 2 * r + 1))

    def maj(x):
        return (ndi.convolve(x, box, mode="constant", cval=0.0) > k * k / 2).astype(float)

    return maj(1.0 - maj(high)) > 0.5


def _blobs(h, w, seed):
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    v = 0.01 * rng.uniform(size=(h, w))
    for _ in range(3):
        cy, cx, s = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(3, 12)
        v += rng.uniform(0.5, 2) * np.exp(-((yy - cy) ** 2 + (xx - cx) ** 2) / (2 * s * s))
    return v.astype(np.float32)


def test_matches_scipy_and_really_masks():
    f = jax.jit(covariance_mask)
    for seed, (h, w) in enumerate([(76, 102), (96, 128), (120, 160)]):
        var = _blobs(h, w, seed)
        got = np.asarray(f(var))
        ref = _scipy_mask(var.astype(np.float64))
        assert (got != ref).sum() == 0, (seed, (got != ref).sum())
        assert 0 < got.sum() < got.size  # it really removes pixels, and keeps some
        # the high-variance peak is masked out
        assert not got[np.unravel_index(np.argmax(var), var.shape)]


def test_other_threshold_and_kernel_and_off():
    var = _blobs(64, 80, 7)
    got = np.asarray(covariance_mask(var, threshold=0.4, kernel=16))
    np.testing.assert_array_equal(got, _scipy_mask(var.astype(np.float64), 0.4, 16))
    assert np.asarray(covariance_mask(var, enabled=False)).all()
    # a constant map: all interior valid, the outermost border invalid (truncated majority)
    const = np.asarray(covariance_mask(np.ones((60, 70), np.float32)))
    assert const[20:40, 20:50].all() and not const[0].any() and not const[:, -1].any()


def test_relative_mask_is_scale_free_and_keeps_well_matched_far_surfaces():
    """The relative mask is the same for a scene scaled by s (depth x s, variance x s²); on a
    scene whose disparity std is uniform (every surface equally well matched) it keeps the far
    half that the paper's min-max mask drops (its depth variance grows as z⁴)."""
    h, w = 64, 80
    depth = np.tile(np.linspace(1.0, 4.0, h, dtype=np.float32)[:, None], (1, w))
    sigma_d = np.full((h, w), 0.01, np.float32)
    yy, xx = np.mgrid[:h, :w]
    sigma_d += 0.05 * np.exp(-((yy - 20) ** 2 + (xx - 40) ** 2) / 50.0)  # a badly matched blob
    var = (sigma_d * depth**2) ** 2  # sigma_z = sigma_d z²
    f = jax.jit(covariance_mask, static_argnames=("threshold", "kernel", "uncertainty"))
    rel = np.asarray(f(var, depth, threshold=3.0, kernel=8, uncertainty="relative"))
    for s in (0.1, 7.0):
        scaled = np.asarray(
            f(var * s * s, depth * s, threshold=3.0, kernel=8, uncertainty="relative")
        )
        np.testing.assert_array_equal(scaled, rel)
    assert not rel[20, 40]  # the badly matched blob goes
    assert rel[h - 12 : h - 6, 8:-8].all()  # the far end stays
    paper = np.asarray(f(var, depth, threshold=0.2, kernel=8))
    assert not paper[h - 12 : h - 6, 8:-8].any()  # the paper's mask drops it
