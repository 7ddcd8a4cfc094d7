"""Convex and bilinear upsampling against naive numpy loops."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.test_util import check_grads

from igslam_jax.tracking.operator import upsample_keyframes
from igslam_jax.tracking.upsample import bilinear_upsample, confidence_upsample, convex_upsample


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


def _confidence_reference(x, conf, guide=None, f=8, sigma=0.6, sigma_color=0.1):
    """Pixel-by-pixel normalised convolution over the 4 x 4 coarse taps around X / f."""
    h, w = conf.shape
    out = np.zeros((f * h, f * w))
    for yy in range(f * h):
        for xx in range(f * w):
            ty, tx = yy / f, xx / f
            num = den = 0.0
            for i in range(int(np.floor(ty)) - 1, int(np.floor(ty)) + 3):
                for j in range(int(np.floor(tx)) - 1, int(np.floor(tx)) + 3):
                    if not (0 <= i < h and 0 <= j < w):
                        continue
                    wt = np.exp(-((ty - i) ** 2 + (tx - j) ** 2) / (2 * sigma**2)) * conf[i, j]
                    if guide is not None:
                        dc = guide[yy, xx] - guide[f * i, f * j]
                        wt *= np.exp(-np.dot(dc, dc) / (2 * sigma_color**2))
                    num += wt * x[i, j]
                    den += wt
            out[yy, xx] = num / den
    return out


def test_confidence_upsample_matches_brute_force():
    rng = np.random.default_rng(4)
    x = rng.uniform(0.2, 1.0, (3, 4))
    conf = rng.uniform(0.05, 1.0, (3, 4))
    guide = rng.uniform(0, 1, (24, 32, 3))
    got = np.asarray(confidence_upsample(jnp.asarray(x), jnp.asarray(conf)))
    np.testing.assert_allclose(got, _confidence_reference(x, conf), rtol=1e-5)
    got = np.asarray(confidence_upsample(jnp.asarray(x), jnp.asarray(conf), jnp.asarray(guide)))
    np.testing.assert_allclose(got, _confidence_reference(x, conf, guide), rtol=1e-5)
    # channels-last maps share the weights
    both = confidence_upsample(
        jnp.stack([jnp.asarray(x), 2 * jnp.asarray(x)], -1), jnp.asarray(conf)
    )
    np.testing.assert_allclose(both[..., 1], 2 * both[..., 0], rtol=1e-6)


def test_confidence_upsample_gradients_match_finite_differences():
    rng = np.random.default_rng(5)
    x = jnp.asarray(rng.uniform(0.2, 1.0, (2, 3)))
    conf = jnp.asarray(rng.uniform(0.2, 1.0, (2, 3)))
    guide = jnp.asarray(rng.uniform(0, 1, (16, 24, 3)))
    probe = jnp.asarray(rng.normal(size=(16, 24)))

    def loss(x, conf, guide):
        return jnp.sum(probe * confidence_upsample(x, conf, guide))

    check_grads(loss, (x, conf, guide), order=1, modes=["rev"], atol=1e-3, rtol=1e-3)


def test_an_unconstrained_grid_point_does_not_spread():
    """A grid pixel whose disparity slid to the clamp with a huge variance leaves its
    neighbours' depth alone under the confidence upsampler; bilinear spreads it."""
    disps = np.full((1, 4, 5), 0.5, np.float32)
    var = np.full((1, 4, 5), 0.01**2 / 0.5**4, np.float32)  # sigma_d = 0.01: 2 % of d
    disps[0, 2, 2], var[0, 2, 2] = 1e-3, 0.1**2 / 1e-3**4  # sigma_d = 0.1 at d = 0.001
    images = np.zeros((1, 32, 40, 3), np.uint8)
    up, var_up = upsample_keyframes(
        jnp.asarray(disps), jnp.asarray(var), jnp.asarray(images), jnp.zeros((1, 4, 5, 0))
    )
    np.testing.assert_allclose(up, 0.5, rtol=1e-3)
    np.testing.assert_allclose(var_up, var[0, 0, 0], rtol=1e-2)
    lin, _ = upsample_keyframes(
        jnp.asarray(disps), jnp.asarray(var), jnp.asarray(images), jnp.zeros((1, 4, 5, 0)),
        "bilinear",
    )  # fmt: skip
    assert float(jnp.min(lin)) < 0.01
    # the same scene scaled (depth x 3: disparity / 3, variance x 9) gets the same weights
    up3, _ = upsample_keyframes(
        jnp.asarray(disps / 3), jnp.asarray(var * 9), jnp.asarray(images), jnp.zeros((1, 4, 5, 0))
    )
    np.testing.assert_allclose(up3 * 3, up, rtol=1e-5)
    # a droid mask upsamples both maps convexly
    mask = jnp.asarray(np.random.default_rng(0).normal(size=(1, 4, 5, 576)), jnp.float32)
    cu, cv = upsample_keyframes(jnp.asarray(disps), jnp.asarray(var), jnp.asarray(images), mask)
    np.testing.assert_allclose(cu, convex_upsample(jnp.asarray(disps), mask), rtol=1e-6)
    np.testing.assert_allclose(cv, convex_upsample(jnp.asarray(var), mask), rtol=1e-6)
