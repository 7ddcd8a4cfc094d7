"""Convex and bilinear upsampling against naive numpy loops."""

from __future__ import annotations

import jax
import numpy as np

from igslam_jax.tracking.upsample import bilinear_upsample, convex_upsample


def _naive_convex(x: np.ndarray, mask: np.ndarray, f: int) -> np.ndarray:
    """x (h, w), mask (h, w, 9·f·f): explicit loop over output pixels and neighbours."""
    h, w = x.shape
    out = np.zeros((h * f, w * f))
    for y in range(h):
        for xx in range(w):
            for a in range(f):
                for b in range(f):
                    logits = np.array([mask[y, xx, k * f * f + a * f + b] for k in range(9)])
                    wgt = np.exp(logits - logits.max())
                    wgt /= wgt.sum()
                    acc = 0.0
                    for k in range(9):
                        dy, dx = k // 3 - 1, k % 3 - 1
                        yy, xn = y + dy, xx + dx
                        if 0 <= yy < h and 0 <= xn < w:
                            acc += wgt[k] * x[yy, xn]
                    out[f * y + a, f * xx + b] = acc
    return out


def test_convex_upsample_matches_naive_loop():
    rng = np.random.default_rng(0)
    f, h, w = 4, 3, 5
    x = rng.normal(size=(2, h, w)).astype(np.float32)
    mask = rng.normal(size=(2, h, w, 9 * f * f)).astype(np.float32) * 2
    got = np.asarray(jax.jit(convex_upsample, static_argnums=2)(x, mask, f))
    assert got.shape == (2, h * f, w * f)
    for n in range(2):
        np.testing.assert_allclose(got[n], _naive_convex(x[n], mask[n], f), rtol=1e-5, atol=1e-6)


def test_convex_upsample_channels_last_equals_per_channel():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(4, 6, 3)).astype(np.float32)
    mask = rng.normal(size=(4, 6, 576)).astype(np.float32)
    up = jax.jit(convex_upsample)
    got = np.asarray(up(x, mask))
    assert got.shape == (32, 48, 3)
    for c in range(3):
        np.testing.assert_allclose(got[..., c], up(x[..., c], mask), atol=1e-6)


def test_convex_upsample_constant_interior_and_zero_border():
    # A constant map stays constant away from the border; the border darkens (zero padding).
    x = np.full((4, 5), 2.0, np.float32)
    mask = np.zeros((4, 5, 576), np.float32)
    got = np.asarray(jax.jit(convex_upsample)(x, mask))
    np.testing.assert_allclose(got[8:24, 8:32], 2.0, rtol=1e-6)
    np.testing.assert_allclose(got[0, 0], 2.0 * 4 / 9, rtol=1e-6)


def test_bilinear_upsample_grid_convention():
    rng = np.random.default_rng(2)
    f, h, w = 8, 3, 4
    x = rng.normal(size=(h, w)).astype(np.float32)
    got = np.asarray(jax.jit(bilinear_upsample, static_argnums=1)(x, f))
    assert got.shape == (h * f, w * f)
    # coarse pixel (u, v) sits at full pixel (f·u, f·v)
    np.testing.assert_allclose(got[::f, ::f], x, rtol=1e-6)
    # a fractional point, by the explicit formula
    ty, tx = 13 / f, 10 / f
    y0, x0 = int(ty), int(tx)
    ay, ax = ty - y0, tx - x0
    ref = (
        x[y0, x0] * (1 - ay) * (1 - ax)
        + x[y0, x0 + 1] * (1 - ay) * ax
        + x[y0 + 1, x0] * ay * (1 - ax)
        + x[y0 + 1, x0 + 1] * ay * ax
    )
    np.testing.assert_allclose(got[13, 10], ref, rtol=1e-5)
    # past the last coarse pixel: edge replication
    np.testing.assert_allclose(got[-1, -1], x[-1, -1], rtol=1e-6)
