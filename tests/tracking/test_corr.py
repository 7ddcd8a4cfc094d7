"""Correlation pyramid and lookup against direct dot products."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.tracking.corr import corr_lookup, corr_lookup_onthefly, corr_pyramid


def _pool(f: np.ndarray, lvl: int) -> np.ndarray:
    """(h, w, C) -> 2^lvl average pooling with floor (pooling commutes with the dot product)."""
    for _ in range(lvl):
        h, w = f.shape[0] // 2, f.shape[1] // 2
        f = f[: 2 * h, : 2 * w].reshape(h, 2, w, 2, -1).mean(axis=(1, 3))
    return f


def _bilinear_zero(f: np.ndarray, x: float, y: float) -> np.ndarray:
    """Bilinear sample of (h, w, C) features at (x, y), zero outside."""
    h, w, c = f.shape
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    out = np.zeros(c)
    for yy, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
        for xx, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
            if 0 <= yy < h and 0 <= xx < w:
                out += wy * wx * f[yy, xx]
    return out


def _reference(f1, f2, coords, levels=4, r=3):
    """Direct loop: (E, h, w, levels·(2r+1)²) with x offset slow, y offset fast."""
    e, h, w, _ = f1.shape
    out = np.zeros((e, h, w, levels * (2 * r + 1) ** 2))
    for n in range(e):
        pooled = [_pool(f2[n], lvl) for lvl in range(levels)]
        for y in range(h):
            for x in range(w):
                ch = 0
                for lvl in range(levels):
                    cx, cy = coords[n, y, x] / 2**lvl
                    for ox in range(-r, r + 1):
                        for oy in range(-r, r + 1):
                            t = _bilinear_zero(pooled[lvl], cx + ox, cy + oy)
                            out[n, y, x, ch] = f1[n, y, x] @ t / 16.0
                            ch += 1
    return out


def test_pyramid_levels_floor_odd_sizes():
    rng = np.random.default_rng(0)
    f = rng.normal(size=(1, 11, 13, 4)).astype(np.float32)
    pyr = corr_pyramid(f, f)
    assert [v.shape for v in pyr] == [
        (1, 11, 13, h, w) for h, w in ((11, 13), (5, 6), (2, 3), (1, 1))
    ]
    # DROID's definition: pool the full volume over the target dims, level by level
    vol = np.einsum("yxc,uvc->yxuv", f[0], f[0]) / 16
    for lvl in range(1, 4):
        hl, wl = vol.shape[2] // 2, vol.shape[3] // 2
        vol = vol[:, :, : 2 * hl, : 2 * wl].reshape(11, 13, hl, 2, wl, 2).mean(axis=(3, 5))
        np.testing.assert_allclose(pyr[lvl][0], vol, rtol=1e-5, atol=1e-6)


def test_lookup_matches_direct_dot_products_and_channel_order():
    rng = np.random.default_rng(1)
    e, h, w, c = 2, 9, 11, 6
    f1 = rng.normal(size=(e, h, w, c)).astype(np.float32)
    f2 = rng.normal(size=(e, h, w, c)).astype(np.float32)
    gy, gx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    coords = np.stack([gx, gy], -1) + rng.uniform(-5, 5, size=(e, h, w, 2))
    coords[0, 0, 0] = (-40.0, 3.3)  # far outside: all zeros
    coords[1, 2, 3] = (4.0, 5.0)  # integer centre
    coords = coords.astype(np.float32)
    got = np.asarray(jax.jit(corr_lookup)(corr_pyramid(f1, f2), coords))
    ref = _reference(f1, f2, coords)
    np.testing.assert_allclose(got, ref, rtol=1e-4, atol=1e-5)
    np.testing.assert_array_equal(got[0, 0, 0], 0.0)
    # channel (ox+3)·7 + (oy+3) of level 0 at an integer centre is V(x+ox, y+oy): x slow
    v = np.einsum("c,uvc->uv", f1[1, 2, 3], f2[1]) / 16  # (y', x')
    np.testing.assert_allclose(got[1, 2, 3, (1 + 3) * 7 + (-2 + 3)], v[5 - 2, 4 + 1], rtol=1e-5)


def test_lookup_gradient_in_coords(x64):
    rng = np.random.default_rng(2)
    f1 = jnp.asarray(rng.normal(size=(1, 5, 6, 3)))
    f2 = jnp.asarray(rng.normal(size=(1, 5, 6, 3)))
    pyr = corr_pyramid(f1, f2, levels=2)
    coords = jnp.asarray(rng.uniform(0.2, 4.8, size=(1, 5, 6, 2)))
    wts = jnp.asarray(rng.normal(size=(1, 5, 6, 2 * 49)))

    @jax.jit
    def loss(c):
        return jnp.sum(wts * corr_lookup(pyr, c))

    g = jax.jit(jax.grad(loss))(coords)
    v = jnp.asarray(rng.normal(size=coords.shape))
    eps = 1e-6
    fd = (loss(coords + eps * v) - loss(coords - eps * v)) / (2 * eps)
    np.testing.assert_allclose(float(jnp.vdot(g, v)), float(fd), rtol=1e-6)


def test_onthefly_lookup_equals_pyramid_lookup():
    rng = np.random.default_rng(3)
    e, h, w, c = 3, 10, 13, 5
    f1 = rng.normal(size=(e, h, w, c)).astype(np.float32)
    f2 = rng.normal(size=(e, h, w, c)).astype(np.float32)
    gy, gx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    coords = (np.stack([gx, gy], -1) + rng.uniform(-6, 6, size=(e, h, w, 2))).astype(np.float32)
    ref = jax.jit(lambda a, b, x: corr_lookup(corr_pyramid(a, b), x))(f1, f2, coords)
    got = jax.jit(corr_lookup_onthefly)(f1, f2, coords)
    np.testing.assert_allclose(np.asarray(got), np.asarray(ref), rtol=1e-5, atol=1e-6)
