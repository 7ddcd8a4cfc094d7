"""Reference rasterizer vs the brute-force oracle, Inria thresholds, gradients, masks, vmap."""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from bruteforce import block_counts, listed
from bruteforce import render as bruteforce_render
from jax.test_util import check_grads

from igslam_jax.mapping import reference
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.render import render

W, H = 64, 48
G = 384  # one capacity for most tests: one compilation
K = 384  # >= every scene's Gaussian count: no overflow
INTR = np.array([60.0, 60.0, 32.0, 24.0], np.float32)
FIELDS = ("means", "log_scales", "quats", "logit_opacities", "colors")


def _scene(n, seed=0, z=(1.5, 5.0), sigma=(0.02, 0.15), logit=(-2.0, 4.0)):
    """n random Gaussians in front of the identity camera, as numpy fields."""
    rng = np.random.default_rng(seed)
    zs = rng.uniform(*z, n)
    return dict(
        means=np.c_[rng.uniform(-0.7, 0.7, n) * zs, rng.uniform(-0.55, 0.55, n) * zs, zs],
        log_scales=np.log(rng.uniform(*sigma, (n, 3))),
        quats=rng.normal(size=(n, 4)),
        logit_opacities=rng.uniform(*logit, n),
        colors=rng.uniform(0, 1, (n, 3)),
        valid=np.ones(n, bool),
    )


def _buffer(fields, capacity=G, dtype=jnp.float32, slots=None):
    """Scatter numpy fields into an otherwise free buffer (at `slots`, default the first ones)."""
    n = len(fields["means"])
    slots = np.arange(n) if slots is None else slots
    filler = dict(
        means=np.zeros((capacity, 3)),
        log_scales=np.full((capacity, 3), -10.0),
        quats=np.tile([1.0, 0, 0, 0], (capacity, 1)),
        logit_opacities=np.full(capacity, -20.0),
        colors=np.zeros((capacity, 3)),
        valid=np.zeros(capacity, bool),
    )
    for k, v in filler.items():
        v[slots] = fields[k]
    return GaussianBuffer(
        **{k: jnp.asarray(v, bool if k == "valid" else dtype) for k, v in filler.items()},
        kf_id=jnp.zeros(capacity, jnp.int32),
    )


def _render(buf, viewmat=None, **kw):
    kw = {"width": W, "height": H, "k_tile": K, **kw}
    vm = jnp.eye(4, dtype=buf.means.dtype) if viewmat is None else viewmat
    return render(buf, vm, jnp.asarray(INTR, buf.means.dtype), **kw)


def _oracle(fields, **kw):
    return bruteforce_render(fields, np.eye(4), INTR, kw.pop("width", W), kw.pop("height", H), **kw)


def test_matches_bruteforce():
    fields = _scene(300)
    out = _render(_buffer(fields))
    color, depth, alpha, touched, proj = _oracle(fields)
    assert alpha.max() > 0.99 and alpha.min() < 0.5  # the scene exercises the thresholds
    np.testing.assert_allclose(out.colors, color, atol=1e-5)
    np.testing.assert_allclose(out.depths, depth, atol=1e-5 * depth.max())
    np.testing.assert_allclose(out.alphas, alpha, atol=1e-5)
    np.testing.assert_array_equal(out.radii[:300], proj["radius"])
    np.testing.assert_array_equal(out.touched[:300], touched)
    vis = proj["radius"] > 0
    np.testing.assert_allclose(np.asarray(out.means2d[:300])[vis], proj["uv"][vis], atol=1e-4)
    assert int(out.overflow) == 0


def _one_pixel_scene(opacities, depths, colors):
    """Gaussians projecting exactly onto the centre of pixel (32, 24) (power = 0 there)."""
    n = len(opacities)
    o = np.asarray(opacities, np.float64)
    z = np.asarray(depths, np.float64)
    return dict(
        means=np.c_[0 * z, 0 * z, z],  # u = 60 x / z + 32 = 32
        log_scales=np.log(np.full((n, 3), 0.01)),
        quats=np.tile([1.0, 0, 0, 0], (n, 1)),
        logit_opacities=np.log(o / (1 - o)),
        colors=np.asarray(colors, np.float64),
        valid=np.ones(n, bool),
    )


def test_alpha_cap_and_min_alpha_skip():
    # 0.995 is capped to 0.99; 1.001/255 is composited; 0.999/255 is skipped (T unchanged).
    for o, expect in ((0.995, 0.99), (1.001 / 255, 1.001 / 255), (0.999 / 255, 0.0)):
        fields = _one_pixel_scene([o], [2.0], [[1.0, 0.5, 0.25]])
        out = _render(_buffer(fields))
        np.testing.assert_allclose(out.alphas[24, 32], expect, rtol=1e-5, atol=1e-9)
        np.testing.assert_allclose(
            out.colors[24, 32], expect * np.array([1.0, 0.5, 0.25]), rtol=1e-5, atol=1e-9
        )
        np.testing.assert_allclose(out.depths[24, 32], 2.0 * expect, rtol=1e-5, atol=1e-9)
        assert (out.touched[0] > 0) == (expect > 0)
        np.testing.assert_allclose(out.colors, _oracle(fields)[0], atol=1e-6)


def test_transmittance_stop():
    # alpha 0.95 each: T = 0.05, 2.5e-3, 1.25e-4, then 6.25e-6 < 1e-4 -> the 4th is not composited.
    cols = np.eye(4)[:, :3] + [[0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 1, 1]]
    fields = _one_pixel_scene([0.95] * 4, [2.0, 2.5, 3.0, 3.5], cols)
    out = _render(_buffer(fields))
    w = 0.95 * 0.05 ** np.arange(3)
    np.testing.assert_allclose(out.colors[24, 32], w @ cols[:3], rtol=1e-5)
    np.testing.assert_allclose(out.alphas[24, 32], 1 - 0.05**3, rtol=1e-6)
    np.testing.assert_allclose(out.depths[24, 32], w @ [2.0, 2.5, 3.0], rtol=1e-5)
    color, _, _, touched, _ = _oracle(fields)
    np.testing.assert_allclose(out.colors, color, atol=1e-6)
    np.testing.assert_array_equal(out.touched[:4], touched[:4])  # the 4th is dropped at (32, 24)


def test_invalid_gaussians_change_no_bit():
    fields = _scene(300, seed=1)
    ref = _render(_buffer(fields))
    rng = np.random.default_rng(7)
    slots = np.sort(rng.choice(G, 300, replace=False))  # interleave with 84 junk invalid slots
    junk = _scene(G, seed=2)
    for k in FIELDS:
        junk[k][slots] = fields[k]
    junk["valid"] = np.zeros(G, bool)
    junk["valid"][slots] = True
    out = _render(_buffer(junk, slots=np.arange(G)))
    for name in ("colors", "depths", "alphas", "overflow"):
        np.testing.assert_array_equal(getattr(out, name), getattr(ref, name), err_msg=name)
    np.testing.assert_array_equal(out.touched[slots], ref.touched[:300])
    np.testing.assert_array_equal(out.radii[slots], ref.radii[:300])
    free = np.setdiff1d(np.arange(G), slots)
    assert not np.any(out.radii[free]) and not np.any(out.touched[free])


def test_near_plane_culls():
    fields = _scene(40, seed=3)
    behind = _scene(10, seed=4, z=(0.002, 0.009))  # between camera and near plane (0.01)
    behind["means"][:5, 2] *= -1  # and behind the camera
    both = {k: np.concatenate([fields[k], behind[k]]) for k in fields}
    ref = _render(_buffer(fields))
    out = _render(_buffer(both))
    np.testing.assert_array_equal(out.colors, ref.colors)
    assert not np.any(out.radii[40:50]) and np.all(out.radii[:40] == ref.radii[:40])


def test_overflow_counts_and_keeps_nearest():
    fields = _scene(300, seed=5)
    out = _render(_buffer(fields), k_tile=8)
    color, depth, alpha, _, proj = _oracle(fields, k_tile=8)
    counts = block_counts(proj, W, H)
    assert int(out.overflow) == int((counts > 8).sum()) > 0
    np.testing.assert_allclose(out.colors, color, atol=1e-5)
    np.testing.assert_allclose(out.alphas, alpha, atol=1e-5)


def test_vmap_over_views_equals_single_views():
    fields = _scene(100, seed=6)
    buf = _buffer(fields)
    angles = [0.0, 0.05, -0.08]
    vms = []
    for a in angles:
        vm = np.eye(4, dtype=np.float32)
        vm[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
        vm[:3, 3] = [0.1 * a, -0.05 * a, 0.2 * a]
        vms.append(vm)
    vms = jnp.asarray(np.stack(vms))
    intr = jnp.asarray(np.tile(INTR, (3, 1)))
    batched = jax.vmap(functools.partial(render, width=W, height=H, k_tile=K), in_axes=(None, 0, 0))
    outs = batched(buf, vms, intr)
    for i in range(3):
        single = render(buf, vms[i], intr[i], width=W, height=H, k_tile=K)
        for name in ("colors", "depths", "alphas", "touched", "radii", "means2d"):
            np.testing.assert_allclose(getattr(outs, name)[i], getattr(single, name), atol=1e-5)


def test_groups_of_blocks_match_bruteforce(monkeypatch):
    """48 blocks in groups of at most 7 (7 groups of 7, one padded block): the oracle's image and
    touch counts, and the single-group gradient (the default groups hold every block here)."""
    fields = _scene(300, seed=11)
    buf = _buffer(fields)

    def grad(b):  # a new function per call: traced afresh (the groups are static)
        def loss(b):
            out = render.__wrapped__(b, jnp.eye(4), jnp.asarray(INTR), width=W, height=H, k_tile=K)
            return jnp.sum(out.colors**2) + 0.1 * jnp.sum(out.depths) + jnp.sum(out.alphas), out

        return jax.jit(jax.grad(loss, has_aux=True, allow_int=True))(b)

    g_one, _ = grad(buf)
    monkeypatch.setattr(reference, "GROUP_PIXELS", 7 * 64)
    g_many, out = grad(buf)
    color, depth, alpha, touched, _ = _oracle(fields)
    np.testing.assert_allclose(out.colors, color, atol=1e-5)
    np.testing.assert_allclose(out.depths, depth, atol=1e-5 * depth.max())
    np.testing.assert_allclose(out.alphas, alpha, atol=1e-5)
    np.testing.assert_array_equal(out.touched[:300], touched)
    for k in FIELDS:
        a, b = getattr(g_many, k), getattr(g_one, k)
        np.testing.assert_allclose(a, b, atol=1e-5 * float(jnp.abs(b).max()), err_msg=k)


def _smooth_scene():
    """Large Gaussians covering the whole 32 x 32 image: no threshold is near any pixel."""
    rng = np.random.default_rng(8)
    n = 6
    z = 2.0 + 0.4 * np.arange(n)
    return dict(
        means=np.c_[rng.uniform(-0.2, 0.2, (n, 2)) * z[:, None], z],
        log_scales=np.log(rng.uniform(0.5, 0.8, (n, 3)) * z[:, None]),  # 15-24 px
        quats=rng.normal(size=(n, 4)),
        logit_opacities=rng.uniform(-1.0, 0.5, n),
        colors=rng.uniform(0.1, 0.9, (n, 3)),
        valid=np.ones(n, bool),
    )


@pytest.mark.parametrize("backend", ["reference", "reference_autodiff"])
def test_check_grads(x64, backend):
    """Finite differences (float64, eps 1e-6): rev mode of the custom VJP; fwd+rev of autodiff."""
    fields = _smooth_scene()
    buf = _buffer(fields, capacity=8, dtype=jnp.float64)
    intr = jnp.asarray([30.0, 30.0, 16.0, 16.0])
    vm = jnp.eye(4)

    def f(means, log_scales, quats, logit_opacities, colors, offset):
        b = GaussianBuffer(means, log_scales, quats, logit_opacities, colors, buf.valid, buf.kf_id)
        out = render(
            b, vm, intr, width=32, height=32, k_tile=8, backend=backend, means2d_offset=offset
        )
        return out.colors, out.depths, out.alphas

    args = tuple(getattr(buf, k) for k in FIELDS) + (jnp.zeros((8, 2)),)
    out = f(*args)
    assert 0.3 < float(out[2].min()) and float(out[2].max()) < 0.99  # away from thresholds
    modes = ("rev",) if backend == "reference" else ("fwd", "rev")
    check_grads(f, args, order=1, modes=modes, eps=1e-6, atol=1e-6, rtol=1e-5)


def test_custom_vjp_equals_autodiff():
    buf = _buffer(_scene(60, seed=9), capacity=64)

    def loss(b, backend):
        out = _render(b, backend=backend, k_tile=64)
        return jnp.sum(out.colors**2) + 0.1 * jnp.sum(out.depths) + jnp.sum(out.alphas)

    g1 = jax.grad(loss, allow_int=True)(buf, "reference")
    g2 = jax.grad(loss, allow_int=True)(buf, "reference_autodiff")
    for k in FIELDS:
        a, b = getattr(g1, k), getattr(g2, k)
        np.testing.assert_allclose(a, b, atol=1e-5 * float(jnp.abs(b).max()), err_msg=k)
        assert np.all(np.asarray(a)[60:] == 0)  # free slots get exactly zero gradient


def test_pair_buffer_overflow_is_counted():
    # Pairs are emitted nearest Gaussian first (row-major over its blocks) and cut at max_pairs.
    fields = _scene(300, seed=10)
    max_pairs = 700
    out = _render(_buffer(fields), max_pairs=max_pairs)
    _, _, _, _, proj = _oracle(fields)
    bx, by = math.ceil(W / 8), math.ceil(H / 8)
    counts = np.zeros(by * bx, np.int64)
    kept = np.zeros(by * bx, np.int64)
    emitted = 0
    vis = np.nonzero(proj["radius"] > 0)[0]
    for i in vis[np.argsort(proj["z"][vis], kind="stable")]:
        hit = np.zeros((by * 8, bx * 8), bool)
        hit[:H, :W] = listed(proj, i, W, H)
        blocks = np.flatnonzero(hit.reshape(by, 8, bx, 8).any((1, 3)))
        counts[blocks] += 1
        kept[blocks[: max(0, max_pairs - emitted)]] += 1
        emitted += len(blocks)
    assert emitted > max_pairs
    assert int(out.overflow) == int((np.minimum(kept, K) < counts).sum()) > 0


@pytest.mark.parametrize("backend", ["reference", "pallas"])
def test_gaussian_peaks_at_its_opencv_pixel(backend):
    """OpenCV pixel convention: a small Gaussian on the ray of pixel (u, v) (pixel centres at
    integer coordinates, u = fx x / z + cx) is brightest at pixel (u, v), with symmetric
    neighbours; with centres at u + 0.5 the peak would split over two pixels."""
    for u, v in [(10, 7), (33, 30), (50, 12)]:
        z = 2.0
        x, y = (u - INTR[2]) / INTR[0] * z, (v - INTR[3]) / INTR[1] * z
        fields = dict(
            means=np.array([[x, y, z]]),
            log_scales=np.log(np.full((1, 3), 0.012)),
            quats=np.array([[1.0, 0, 0, 0]]),
            logit_opacities=np.array([2.0]),
            colors=np.ones((1, 3)),
            valid=np.ones(1, bool),
        )
        img = np.asarray(_render(_buffer(fields), backend=backend).alphas)
        assert np.unravel_index(np.argmax(img), img.shape) == (v, u)
        np.testing.assert_allclose(img[v, u - 1], img[v, u + 1], rtol=1e-4)
        np.testing.assert_allclose(img[v - 1, u], img[v + 1, u], rtol=1e-4)
