"""Weight-free matcher: accuracy against exact synthetic correspondences, weights, inertness, jit."""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as onp
import pytest

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.tracking.matcher import (
    _search,
    matcher_features,
    matcher_update,
    matcher_update_edges,
    smallest_eigenvalue,
    texture_weight,
)
from igslam_jax.tracking.matcher_features import sample_windows, uniqueness

GRID = 8


@pytest.fixture(scope="module")
def frames():
    cfg = load_config(None, ["data.synthetic.trajectory=", "data.synthetic.num_frames=40"])
    ds = SyntheticDataset(cfg)
    return ds[10], ds[13]


def _grid(h: int, w: int) -> onp.ndarray:
    return onp.stack(onp.meshgrid(onp.arange(w), onp.arange(h)), -1).astype(onp.float32)


def _gt(fi, fj):
    """Exact full-res targets (h, w, 2) of grid pixels (8u, 8v) of i in j, co-visible mask."""
    hgt, wid = fi.gt_depth.shape
    fx, fy, cx, cy = fi.intrinsics
    v, u = onp.mgrid[0:hgt:GRID, 0:wid:GRID].astype(onp.float64)
    z = fi.gt_depth[::GRID, ::GRID].astype(onp.float64)
    p = onp.stack([(u - cx) / fx * z, (v - cy) / fy * z, z, onp.ones_like(z)], -1)
    q = p @ (onp.linalg.inv(fj.gt_pose) @ fi.gt_pose).T
    x, y = fx * q[..., 0] / q[..., 2] + cx, fy * q[..., 1] / q[..., 2] + cy
    inside = (x >= 0) & (x <= wid - 1) & (y >= 0) & (y <= hgt - 1)
    zj = fj.gt_depth[onp.clip(onp.rint(y), 0, hgt - 1).astype(int),
                     onp.clip(onp.rint(x), 0, wid - 1).astype(int)]  # fmt: skip
    return onp.stack([x, y], -1), inside & (onp.abs(zj - q[..., 2]) < 0.02 * q[..., 2])


def _batch(*feats):
    return jax.tree.map(lambda *a: jnp.stack(a), *feats)


_update = jax.jit(matcher_update)
_features = jax.jit(matcher_features)


def test_synthetic_epe_from_perturbed_start(frames):
    fi, fj = frames
    gt, covis = _gt(fi, fj)
    h, w = covis.shape
    rng = onp.random.default_rng(1)
    ang = rng.uniform(0, 2 * onp.pi, (h, w))
    start = gt / GRID + onp.stack([onp.cos(ang), onp.sin(ang)], -1)  # 1 grid px off
    feat = [_features(jnp.asarray(f.image)) for f in frames]
    delta, weight = _update(
        _batch(feat[0]), _batch(feat[1]), jnp.asarray(start[None], jnp.float32), jnp.ones(1, bool)
    )
    err = onp.linalg.norm(GRID * (start + onp.asarray(delta[0])) - gt, axis=-1)
    start_err = onp.linalg.norm(GRID * start - gt, axis=-1)
    assert covis.mean() > 0.8
    assert onp.median(start_err[covis]) == pytest.approx(8.0, abs=0.01)
    assert onp.median(err[covis]) < 0.5
    wx = onp.asarray(weight[0, ..., 0])
    assert wx.min() >= 0.0 and wx.max() <= 1.0
    assert wx[covis].mean() > 0.3
    # Confidence tracks accuracy: the well-matched points weigh more than the rest.
    good = covis & (err < 1.0)
    assert wx[good].mean() > 2 * wx[~good].mean()


@pytest.fixture(scope="module")
def shifted(frames):
    """Two crops of one frame, j = i shifted left by 24 px (3 grid px): exact flow (−24, 0)."""
    img = frames[0].image
    return img[:, :136], img[:, 24:160]


def test_large_translation_from_zero_flow_and_out_of_view(shifted):
    im_i, im_j = shifted
    h, w = im_i.shape[0] // GRID, im_i.shape[1] // GRID
    grid = _grid(h, w)
    feat = [_features(jnp.asarray(im)) for im in shifted]
    delta, weight = _update(
        _batch(feat[0]), _batch(feat[1]), jnp.asarray(grid[None]), jnp.ones(1, bool)
    )
    target = GRID * (grid + onp.asarray(delta[0]))
    truth = GRID * grid - onp.array([24.0, 0.0])
    seen = truth[..., 0] >= 0  # columns 0..2 map left of image j
    err = onp.linalg.norm(target - truth, axis=-1)
    assert onp.median(err[seen]) < 0.25
    wx = onp.asarray(weight[0, ..., 0])
    assert wx[~seen].max() < 0.05
    assert wx[seen].mean() > 0.3


def _two_layers(shift_bg: int, shift_fg: int):
    """A textured foreground band (columns 48..87) over a textured background, moved by
    `shift_fg` and `shift_bg` px from i to j: images (96, 128, 3), exact targets (12, 16, 2)
    (grid px) and the grid pixels of i visible in j."""
    rng = onp.random.default_rng(0)

    def texture(w):
        small = rng.uniform(size=(26, w // 4 + 2, 3)).astype(onp.float32)
        return cv2.resize(small, (small.shape[1] * 4, 104), interpolation=cv2.INTER_CUBIC)[:96]

    bg, fg = texture(192), texture(192)
    x0, x1 = 48, 88

    def compose(sb, sf):
        img = bg[:, 32 - sb : 160 - sb].copy()
        img[:, x0 + sf : x1 + sf] = fg[:, 32 + x0 : 32 + x1]
        return onp.clip(img, 0.0, 1.0)

    grid = _grid(12, 16)
    u = GRID * grid[..., 0]
    in_fg = (u >= x0) & (u < x1)
    flow = onp.where(in_fg, shift_fg, shift_bg) / GRID
    hidden = ~in_fg & (u + shift_bg >= x0 + shift_fg) & (u + shift_bg < x1 + shift_fg)
    target = grid + onp.stack([flow, onp.zeros_like(flow)], -1)
    return compose(0, 0), compose(shift_bg, shift_fg), target, ~hidden


def test_refinement_from_a_close_start_keeps_it_across_a_depth_edge():
    """Started at the exact targets, a non-fresh update refines over the fine levels only: every
    visible pixel stays within half a grid pixel, also beside the band whose motion differs by
    2.25 grid px (the coarse levels' windows average both motions and move such pixels by up to
    2 grid px)."""
    im_i, im_j, target, visible = _two_layers(2, 20)
    fi, fj = (_batch(_features(jnp.asarray(im))) for im in (im_i, im_j))
    delta, weight = _update(
        fi, fj, jnp.asarray(target[None]), jnp.ones(1, bool), jnp.zeros(1, bool)
    )
    err = onp.linalg.norm(onp.asarray(delta[0]), axis=-1)[visible]
    wx = onp.asarray(weight[0, ..., 0])[visible]
    assert err.max() < 0.5
    assert (wx * err).sum() / wx.sum() < 0.005
    assert wx.mean() > 0.3


def test_repeated_texture_gets_no_weight_where_a_wrong_copy_matches():
    """Left half: a smooth random texture; right half: a 10-px tile repeated. Frame j moves
    everything 13 px left. LK from zero motion can land on a copy 10 px from the truth there
    with a perfect photometric match; such pixels must carry no weight, and the unique half
    keeps its weight and accuracy."""
    rng = onp.random.default_rng(4)
    big = cv2.resize(rng.uniform(size=(26, 40)).astype(onp.float32), (160, 104), cv2.INTER_CUBIC)
    tile = cv2.resize(onp.tile(rng.uniform(size=(4, 4)).astype(onp.float32), (3, 3)), (30, 30))
    canvas = big.copy()
    canvas[:, 80:] = onp.tile(tile[10:20, 10:20], (11, 8))[:104, :80]
    rgb = onp.repeat(canvas[..., None], 3, -1)
    im_i, im_j = rgb[4:100, :128], rgb[4:100, 13:141]  # 96 x 128, shift 13 px
    fi, fj = (_batch(_features(jnp.asarray(im))) for im in (im_i, im_j))
    grid = _grid(12, 16)
    delta, weight = _update(fi, fj, jnp.asarray(grid[None]), jnp.ones(1, bool))
    err = onp.linalg.norm(GRID * onp.asarray(delta[0]) - onp.array([-13.0, 0.0]), axis=-1)
    wx = onp.asarray(weight[0, ..., 0])
    u = GRID * grid[..., 0]
    tiled = (u >= 88) & (u <= 112)  # window wholly on the tiles in both frames
    unique = (u >= 16) & (u <= 56)
    assert wx[tiled].max() < 0.05
    assert wx[unique].mean() > 0.3
    assert onp.median(err[unique]) < 0.25


def test_uniqueness_is_the_same_inside_jit():
    """The uniqueness of every grid pixel of a 320×240 frame of the synthetic room is the same
    compiled as run op by op, and keeps most of the textured frame. Written as a fused sum of
    broadcast products, XLA:CPU (jaxlib 0.10.2) compiled it to NCCs up to 1e15 under jit: 50 %
    of this frame counted as unique, 98 % eagerly."""
    cfg = load_config(None, ["camera.W_out=320", "camera.H_out=240", "data.synthetic.num_frames=2"])
    gray = jnp.asarray(SyntheticDataset(cfg)[0].image @ onp.asarray([0.299, 0.587, 0.114]))
    eager = onp.asarray(uniqueness(gray.astype(jnp.float32)))
    compiled = onp.asarray(jax.jit(uniqueness)(gray.astype(jnp.float32)))
    onp.testing.assert_allclose(compiled, eager, atol=1e-4)
    assert (compiled > 0.5).mean() > 0.8


def test_out_of_view_start_gets_zero_weight(frames):
    feat = _features(jnp.asarray(frames[0].image))
    h, w = (s // GRID for s in feat.gray[0].shape)
    far = jnp.asarray(_grid(h, w)[None] + onp.array([3.0 * w, -2.0 * h], onp.float32))
    delta, weight = _update(_batch(feat), _batch(feat), far, jnp.ones(1, bool))
    assert onp.all(onp.isfinite(delta)) and float(jnp.max(weight)) == 0.0


def test_invalid_edges_inert_and_jit_once(frames):
    traces = []

    def fn(fi, fj, coords, valid):
        traces.append(1)
        return matcher_update(fi, fj, coords, valid)

    jfn = jax.jit(fn)
    feat = [_features(jnp.asarray(f.image)) for f in frames]
    h, w = (s // GRID for s in feat[0].gray[0].shape)
    grid = jnp.asarray(_grid(h, w))
    one = _update(_batch(feat[0]), _batch(feat[1]), grid[None], jnp.ones(1, bool))
    coords = jnp.stack([jnp.full((h, w, 2), jnp.nan), grid])
    pair = jfn(_batch(feat[1], feat[0]), _batch(feat[0], feat[1]), coords, jnp.array([False, True]))
    for got, want in zip(pair, one, strict=True):
        onp.testing.assert_allclose(got[1], want[0], rtol=1e-5, atol=1e-5)
        assert float(jnp.max(jnp.abs(got[0]))) == 0.0
    # New values (swapped frames, other coords and validity) reuse the compiled program.
    jfn(
        _batch(feat[0], feat[1]),
        _batch(feat[1], feat[0]),
        coords[::-1] + 0.3,
        jnp.array([1, 0]) > 0,
    )
    assert len(traces) == 1


def test_finite_gradients(frames):
    crop = [jnp.asarray(f.image[32:80, 48:112]) for f in frames]  # 48 x 64, grid 6 x 8
    grid = jnp.asarray(_grid(6, 8))
    target_feat = _batch(matcher_features(crop[1]))

    def loss(coords, image):
        f = _batch(matcher_features(image))
        delta, weight = matcher_update(f, target_feat, coords, jnp.ones(1, bool))
        return jnp.sum(weight * (coords + delta) ** 2)

    g_coords, g_image = jax.jit(jax.grad(loss, argnums=(0, 1)))(grid[None] + 0.25, crop[0])
    assert bool(jnp.all(jnp.isfinite(g_coords))) and bool(jnp.all(jnp.isfinite(g_image)))
    assert float(jnp.max(jnp.abs(g_image))) > 0.0


def test_sample_windows_matches_opencv_remap():
    rng = onp.random.default_rng(0)
    img = rng.uniform(size=(30, 40)).astype(onp.float32)
    centers = onp.array([[5.3, 7.8], [0.2, 0.4], [38.6, 28.9], [-3.5, 12.25]], onp.float32)
    r = 2
    got = onp.asarray(sample_windows(jnp.asarray(img), jnp.asarray(centers), r))
    o = onp.arange(-r, r + 1, dtype=onp.float32)
    for k, (cx, cy) in enumerate(centers):
        mx = onp.clip(cx + o[None, :] + 0 * o[:, None], 0, 39).astype(onp.float32)
        my = onp.clip(cy + o[:, None] + 0 * o[None, :], 0, 29).astype(onp.float32)
        want = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        onp.testing.assert_allclose(got[k], want, atol=2e-3)


def test_runs_at_512x384(frames):
    big = cv2.resize(frames[0].image, (512 + 32, 384), interpolation=cv2.INTER_CUBIC)
    im_i, im_j = big[:, :512], big[:, 16:528]  # shift 16 px = 2 grid px
    feat = [_features(jnp.asarray(im)) for im in (im_i, im_j)]
    grid = _grid(48, 64)
    delta, weight = _update(
        _batch(feat[0]), _batch(feat[1]), jnp.asarray(grid[None]), jnp.ones(1, bool)
    )
    assert delta.shape == weight.shape == (1, 48, 64, 2)
    err = onp.linalg.norm(GRID * onp.asarray(delta[0]) - onp.array([-16.0, 0.0]), axis=-1)
    assert onp.median(err[:, 2:]) < 0.25


def test_smallest_eigenvalue_matches_float64_at_every_gradient_scale():
    rng = onp.random.default_rng(3)
    a = rng.normal(size=(500, 2, 6))
    m = a @ a.transpose(0, 2, 1)  # PSD, with near-singular ones among them
    m[:100] = onp.einsum("ni,nj->nij", a[:100, :, 0], a[:100, :, 0])  # rank 1: λ_min = 0
    want = onp.linalg.eigvalsh(m)[:, 0]
    for scale in (1.0, 1e-3, 1e-5, 1e-7):  # λ ~ scale: 640-px gradients are ~1e-5
        mm = (m * scale).astype(onp.float32)
        got = onp.asarray(smallest_eigenvalue((mm[:, 0, 0], mm[:, 0, 1], mm[:, 1, 1])))
        assert got.min() >= 0.0
        lam_max = onp.linalg.eigvalsh(m)[:, 1] * scale
        onp.testing.assert_allclose(got, want * scale, rtol=1e-3, atol=1e-5 * lam_max.max())


def test_texture_and_flow_do_not_depend_on_image_contrast(frames):
    """LK, its NCC and λ_min / λ_min-scale are contrast invariant: a 1/20 contrast image (the
    gradients of a 20x finer image) gets the same flow and, with the scale ÷ 400, the same
    texture weight. The old eps-guarded closed form gave negative weights here."""
    img = jnp.asarray(frames[0].image)
    grid = jnp.asarray(_grid(15, 20)[None]) + 0.3
    outs = []
    for c in (1.0, 0.05):
        fi = matcher_features(0.5 + c * (img - 0.5))
        fj = matcher_features(0.5 + c * (jnp.asarray(frames[1].image) - 0.5))
        delta, weight = _update(_batch(fi), _batch(fj), grid, jnp.ones(1, bool))
        unique = onp.asarray(fi.unique)[..., None]
        texture = onp.asarray(texture_weight(fi)) / onp.maximum(unique, 1e-9)
        outs.append((onp.asarray(delta), onp.asarray(weight), texture, unique))
    (d1, w1, t1, u1), (d2, w2, t2, u2) = outs
    assert t2.min() >= 0.0 and w2.min() >= 0.0
    onp.testing.assert_allclose(d2, d1, atol=0.02)  # grid px
    onp.testing.assert_allclose(u2, u1, atol=1e-3)  # the self-similarity is an NCC too
    t1, t2 = (onp.where(u1 > 0.01, t, 0.0) for t in (t1, t2))
    # λ / (λ + s) with λ 400x smaller: equal to the full-contrast one at s / 400
    lam1 = t1 / (1 - t1 + 1e-12)  # λ / s
    lam2 = t2 / (1 - t2 + 1e-12)
    ok = (t1 > 0.05) & (t1 < 0.95)
    onp.testing.assert_allclose(lam2[ok] * 400, lam1[ok], rtol=0.02)


def test_correlation_search_option(shifted):
    """The optional search seeds LK from the NCC correlation pyramid; same accuracy here."""
    im_i, im_j = shifted
    h, w = im_i.shape[0] // GRID, im_i.shape[1] // GRID
    grid = _grid(h, w)
    fn = jax.jit(lambda im: matcher_features(im, search_levels=3))
    fi, fj = (_batch(fn(jnp.asarray(im))) for im in shifted)
    found = onp.asarray(_search(fi, fj, jnp.asarray(grid[None])))[0]
    coarse = onp.linalg.norm(GRID * (found - grid) - onp.array([-24.0, 0.0]), axis=-1)
    seen = grid[..., 0] >= 3
    assert onp.median(coarse[seen]) < 4.0  # within half a grid pixel
    delta, _ = jax.jit(lambda *a: matcher_update(*a, search=True))(
        fi, fj, jnp.asarray(grid[None]), jnp.ones(1, bool)
    )
    err = onp.linalg.norm(GRID * onp.asarray(delta[0]) - onp.array([-24.0, 0.0]), axis=-1)
    assert onp.median(err[seen]) < 0.25
    with pytest.raises(ValueError, match="search_levels"):
        no_desc = _batch(_features(jnp.asarray(im_i)))
        matcher_update(no_desc, no_desc, jnp.asarray(grid[None]), jnp.ones(1, bool), search=True)


def test_edge_list_chunks_skip_empty_slots(frames, monkeypatch):
    """The chunked edge list (valid edges moved first, empty chunks skipped) gives each edge what
    one `matcher_update` over the whole list gives it, in the list's order."""
    feat = _batch(*[_features(jnp.asarray(f.image)) for f in frames])  # N = 2 frame slots
    h, w = (s // GRID for s in feat.gray[0].shape[1:])
    grid = jnp.asarray(_grid(h, w))
    rng = onp.random.default_rng(0)
    e = 11  # not a multiple of the chunk: padded
    ii = jnp.asarray(rng.integers(0, 2, e), jnp.int32)
    jj = 1 - ii
    coords = grid[None] + jnp.asarray(rng.normal(0, 0.5, (e, h, w, 2)), jnp.float32)
    valid = jnp.asarray([0, 1, 0, 0, 1, 1, 0, 0, 0, 1, 0], bool)  # scattered
    fresh = jnp.asarray([1, 0, 1, 0, 1, 0, 0, 1, 0, 1, 1], bool)  # fresh ones are matched first
    take = lambda k: jax.tree.map(lambda x: x[k], feat)  # noqa: E731
    want = _update(take(ii), take(jj), coords, valid, fresh)
    calls = []
    real = matcher_update

    def counted(*a, **k):
        calls.append(a[3].shape[0])
        return real(*a, **k)

    monkeypatch.setattr("igslam_jax.tracking.matcher.matcher_update", counted)
    got = jax.jit(lambda *a: matcher_update_edges(*a, chunk=3))(feat, ii, jj, coords, valid, fresh)
    assert calls == [3]  # traced once, on chunks of 3 edges
    for g, wnt in zip(got, want, strict=True):
        onp.testing.assert_allclose(g, wnt, rtol=1e-5, atol=1e-5)
    assert float(jnp.max(jnp.abs(got[1][~valid]))) == 0.0
    assert float(jnp.min(jnp.max(got[1][valid], axis=(1, 2, 3)))) > 0.0
