"""The weight-free update operator `matcher`.

Same interface as DROID's update operator: for every grid pixel of each edge (i → j) it returns a
flow revision Δ (target = coords1 + Δ, 1/8-grid px) and a 2-channel confidence weight in [0, 1].
It adds no depth damping η of its own (BA's Levenberg–Marquardt term damps the depths, see
`ba.solve_step`). No learned parameters.

Default: pyramidal Lucas–Kanade. Translational inverse-compositional LK of a Gaussian-weighted
(2r+1)² window around each grid pixel (8u, 8v) of i, zero-mean (robust to brightness offsets),
coarse to fine over the grayscale pyramid (`matcher_features.pyramid_levels`: down to about
12 px on the short side, so a start several grid pixels off still converges), starting from
`coords1`. Only an edge's first update (`fresh`: a start from zero motion or from a pose guess)
runs the coarse levels; later updates start within about a grid pixel of the answer and refine
over the finest `REFINE_LEVELS` levels, where the windows are small enough not to mix the
motions of neighbouring surfaces.

Option `search=True` (features with `search_levels > 0`): also a coarse-to-fine correlation
search on DROID-shaped correlation volumes (`corr.corr_pyramid` / `corr_lookup`) of normalised
blurred-patch descriptors (an NCC volume per level; at level l the 7×7 radius-3 window around the
estimate, soft-argmax over the 3×3 neighbourhood of its peak), then LK from that estimate too,
keeping per pixel the result with the higher NCC. On the synthetic scene it does not beat plain
pyramidal LK (experiments/matcher_options.py), so it is off by default.

Confidence = in-view mask · texture (smallest eigenvalue of the level-0 LK normal matrix) ·
uniqueness (`matcher_features.uniqueness`: no weight for a window that has a copy of itself
within LK's fine capture range) · photometric agreement (zero-mean NCC of the final window),
optionally · forward–backward
consistency (`forward_backward=True`: LK from the target back into i must land on the grid
pixel). Both channels get the same weight.

Static knobs (keyword arguments with defaults) are listed in `matcher_update`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from igslam_jax.geometry.camera import pixel_grid
from igslam_jax.tracking.corr import corr_lookup, corr_pyramid
from igslam_jax.tracking.matcher_features import (
    GRID,
    LK_RADIUS,
    MatcherFeatures,
    center,
    from_level,
    matcher_features,
    sample_windows,
    to_level,
    window_weights,
)

__all__ = [
    "MatcherFeatures",
    "texture_weight",
    "matcher_features",
    "matcher_update",
    "matcher_update_edges",
]

SEARCH_TEMPERATURE = 0.05  # softmax temperature of the NCC soft-argmax
SEARCH_MARGIN = 0.02  # NCC gain needed to prefer the search-seeded LK over LK from coords1
TEXTURE_SCALE = 2e-4  # λ_min of half confidence (gray² / px², window weights sum to 1) ...
TEXTURE_DIAGONAL = 200.0  # ... at a working image of this diagonal (px); see `texture_scale`
NCC_FLOOR = 0.5  # zero-mean NCC at or below which the photometric confidence is 0
FB_SCALE = 1.0  # forward–backward error (full-res px) of confidence 1/e
_EPS = 1e-12  # guards divisions by sums of squared intensities (grayscale in [0, 1])
DET_REG = 1e-6  # LK normal matrix determinant floor, relative to its squared trace
REFINE_LEVELS = 2  # pyramid levels of LK from a start within ~a grid pixel (not `fresh`)
EDGE_CHUNK = 8  # edges matched together by `matcher_update_edges`; all-invalid chunks are skipped


def _search(feat_i: MatcherFeatures, feat_j: MatcherFeatures, coords: jax.Array) -> jax.Array:
    """Coarse-to-fine correlation search of the grid pixels of i in j.

    Level l correlates the level-l descriptors of i's grid pixels with those of j's level-l cells
    (the shape of DROID's pooled pyramid level l), looks up the 7×7 radius-3 window around the
    current estimate and moves it to the soft-argmax of the 3×3 neighbourhood of the peak.

    Args:
        feat_i, feat_j: features with a leading edge axis (desc (E, h, w, C), desc_cells level l
            (E, ⌈h/2^l⌉, ⌈w/2^l⌉, C)).
        coords: (E, h, w, 2) starting estimate (grid px).

    Returns:
        (E, h, w, 2) grid px.
    """
    offs = jnp.arange(-3, 4, dtype=coords.dtype)
    ox, oy = jnp.meshgrid(offs, offs, indexing="ij")  # channel (ox+3)·7 + (oy+3)
    ox, oy = ox.reshape(-1), oy.reshape(-1)
    for lvl in reversed(range(len(feat_i.desc))):
        vol = corr_pyramid(feat_i.desc[lvl], feat_j.desc_cells[lvl], levels=1, scale=1.0)
        corr = corr_lookup(vol, to_level(coords, lvl), radius=3)  # (E, h, w, 49)
        k = jnp.argmax(corr, axis=-1)
        kx, ky = ox[k][..., None], oy[k][..., None]
        near = (jnp.abs(ox - kx) <= 1) & (jnp.abs(oy - ky) <= 1)
        prob = jax.nn.softmax(jnp.where(near, corr / SEARCH_TEMPERATURE, -jnp.inf), axis=-1)
        step = jnp.stack([jnp.sum(prob * ox, -1), jnp.sum(prob * oy, -1)], -1)
        coords = coords + 2**lvl * step
    return coords


def texture_scale(height: int, width: int) -> float:
    """The λ_min of half texture confidence for an H × W working image.

    The same scene seen at k times the resolution has k times smaller intensity gradients per
    pixel, so λ_min (a squared gradient) scales as 1 / k²: the scale follows the image diagonal
    so that a surface gets the same confidence at 160×120 and at 640×480.
    """
    return TEXTURE_SCALE * (TEXTURE_DIAGONAL**2 / (height**2 + width**2))


def _template(img: jax.Array, src: jax.Array, radius: int):
    """Zero-mean template windows of `img` around `src` (n, 2) and their LK normal matrices.

    Returns:
        window weights (P²,), template (n, P²), gradients gx, gy (n, P²) and the normal-matrix
        entries hxx, hxy, hyy (n,), P = 2r+1.
    """
    wts = window_weights(radius, src.dtype)
    p = 2 * radius + 1
    t_ext = sample_windows(img, src, radius + 1)
    tmpl = t_ext[:, 1:-1, 1:-1].reshape(-1, p * p)
    gx = 0.5 * (t_ext[:, 1:-1, 2:] - t_ext[:, 1:-1, :-2]).reshape(-1, p * p)
    gy = 0.5 * (t_ext[:, 2:, 1:-1] - t_ext[:, :-2, 1:-1]).reshape(-1, p * p)
    tmpl, gx, gy = (center(a, wts) for a in (tmpl, gx, gy))
    hxx, hxy, hyy = (jnp.sum(wts * a * b, -1) for a, b in ((gx, gx), (gx, gy), (gy, gy)))
    return wts, tmpl, gx, gy, (hxx, hxy, hyy)


def smallest_eigenvalue(hess) -> jax.Array:
    """λ_min ≥ 0 of the 2×2 normal matrices (hxx, hxy, hyy), as det / λ_max.

    The closed form (tr − √disc) / 2 cancels catastrophically for small gradients (a 640-px
    image has λ ~ 1e-5), and a guard inside its square root biases it below zero; det / λ_max
    has no cancellation and is exact to float32 rounding at any image size or contrast.
    """
    hxx, hxy, hyy = hess
    lam_max = 0.5 * (hxx + hyy + jnp.sqrt((hxx - hyy) ** 2 + 4 * hxy**2 + _EPS**2))
    return jnp.maximum(hxx * hyy - hxy**2, 0.0) / (lam_max + _EPS)


def _texture_confidence(hess, height: int, width: int) -> jax.Array:
    """λ / (λ + scale) of the smallest eigenvalue λ of the normal matrices (hxx, hxy, hyy)."""
    lam = smallest_eigenvalue(hess)
    return lam / (lam + texture_scale(height, width))


def texture_weight(feat: MatcherFeatures, radius: int = LK_RADIUS) -> jax.Array:
    """Confidence a perfect match of each grid pixel of this frame would get (h, w, 2).

    The texture and uniqueness factors of `matcher_update`'s weight alone (its photometric
    factor is 1 for an exact match and it is inside the image): what the frame's own texture
    allows.

    Args:
        feat: one frame's `MatcherFeatures` (no leading axis).
    """
    gray = feat.gray[0]
    hgt, wid = gray.shape
    h, w = hgt // GRID, wid // GRID
    src = GRID * pixel_grid(h, w, gray.dtype).reshape(-1, 2)
    *_, hess = _template(gray, src, radius)
    conf = _texture_confidence(hess, hgt, wid).reshape(h, w, 1) * feat.unique[..., None]
    return jnp.repeat(conf, 2, -1)


def _lk_level(
    img_i: jax.Array, img_j: jax.Array, src: jax.Array, dst: jax.Array, radius: int, iters: int
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Translational inverse-compositional LK on one pyramid level of one edge.

    Args:
        img_i, img_j: (H_l, W_l) source and target images.
        src: (n, 2) template centres in i; dst: (n, 2) initial positions in j (level px).
        radius: window half-size r (static); iters: Gauss–Newton iterations (static).

    Returns:
        dst (n, 2), normal matrix entries (n, 3) as (Hxx, Hxy, Hyy), zero-mean NCC (n,).
    """
    p = 2 * radius + 1
    wts, tmpl, gx, gy, (hxx, hxy, hyy) = _template(img_i, src, radius)
    # floor relative to the trace: contrast-invariant, only binds on edge-like windows
    det = jnp.maximum(hxx * hyy - hxy**2, 0.0) + DET_REG * (hxx + hyy) ** 2 + _EPS**2

    def warped(d):
        return center(sample_windows(img_j, d, radius).reshape(-1, p * p), wts)

    def gauss_newton(_, d):
        res = warped(d) - tmpl
        bx, by = jnp.sum(wts * gx * res, -1), jnp.sum(wts * gy * res, -1)
        step = jnp.stack([hyy * bx - hxy * by, hxx * by - hxy * bx], -1) / det[:, None]
        return d - jnp.clip(step, -radius / 2, radius / 2)

    dst = jax.lax.fori_loop(0, iters, gauss_newton, dst)
    img = warped(dst)
    num = jnp.sum(wts * img * tmpl, -1)
    ncc = num / jnp.sqrt(jnp.sum(wts * img**2, -1) * jnp.sum(wts * tmpl**2, -1) + _EPS)
    return dst, jnp.stack([hxx, hxy, hyy], -1), ncc


def _lk(
    gray_i: tuple[jax.Array, ...],
    gray_j: tuple[jax.Array, ...],
    src: jax.Array,
    dst: jax.Array,
    radius: int,
    iters: int,
    levels: range,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Coarse-to-fine LK of one edge over the pyramid levels `levels` (static, coarse to fine);
    positions in full-res px.

    Args:
        gray_i, gray_j: pyramids, level l (H / 2^l, W / 2^l).
        src, dst: (n, 2) full-res template centres in i and initial positions in j.

    Returns:
        dst (n, 2) full-res px, normal matrix (n, 3) and NCC (n,) of the last level run.
    """
    hess = ncc = None
    for lvl in levels:
        d, hess, ncc = _lk_level(
            gray_i[lvl], gray_j[lvl], to_level(src, lvl), to_level(dst, lvl), radius, iters
        )
        dst = from_level(d, lvl)
    return dst, hess, ncc


def _coarse_to_fine(
    gray_i: tuple[jax.Array, ...],
    gray_j: tuple[jax.Array, ...],
    src: jax.Array,
    dst: jax.Array,
    fresh: jax.Array,
    radius: int,
    iters: int,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """LK of E edges: from the coarsest level for `fresh` edges, else over the finest
    `REFINE_LEVELS` levels only.

    The coarse levels' windows cover a large part of the image, so they move every pixel by the
    mean misalignment of its surroundings: needed to capture a start several grid pixels off,
    harmful for a start already within about a grid pixel (near a depth edge or on a slanted
    floor they pull correct matches to a neighbour's motion, and on repeated texture the fine
    levels then lock onto a wrong copy). They are computed only when some edge is fresh.

    Args:
        gray_i, gray_j: pyramids with a leading edge axis, level l (E, H / 2^l, W / 2^l).
        src, dst: (E, n, 2) full-res template centres in i and initial positions in j.
        fresh: (E,) bool.

    Returns:
        dst (E, n, 2) full-res px, level-0 normal matrix (E, n, 3) and NCC (E, n).
    """
    n_levels = len(gray_i)
    fine = min(REFINE_LEVELS, n_levels)
    coarse_levels = range(n_levels - 1, fine - 1, -1)

    def coarse(d):
        run = jax.vmap(lambda gi, gj, s, x: _lk(gi, gj, s, x, radius, iters, coarse_levels)[0])
        return jnp.where(fresh[:, None, None], run(gray_i, gray_j, src, d), d)

    if len(coarse_levels):
        dst = jax.lax.cond(jnp.any(fresh), coarse, lambda d: d, dst)
    refine = jax.vmap(
        lambda gi, gj, s, x: _lk(gi, gj, s, x, radius, iters, range(fine - 1, -1, -1))
    )
    return refine(gray_i, gray_j, src, dst)


def matcher_update(
    feat_i: MatcherFeatures,
    feat_j: MatcherFeatures,
    coords1: jax.Array,
    valid: jax.Array,
    fresh: jax.Array | None = None,
    *,
    search: bool = False,
    radius: int = LK_RADIUS,
    iters: int = 4,
    forward_backward: bool = False,
) -> tuple[jax.Array, jax.Array]:
    """Flow revision and confidence of every grid pixel of each edge (i → j).

    Args:
        feat_i, feat_j: `MatcherFeatures` of the source and target frames with a leading edge
            axis E (gray level l (E, H/2^l, W/2^l), desc (E, h, w, 49)).
        coords1: (E, h, w, 2) current reprojection of the grid pixels of i into j (grid px).
        valid: (E,) bool; invalid edges get Δ = 0 and weight 0 and do not affect the others.
        fresh: (E,) bool, default all: `coords1` may be several grid pixels off (an edge's
            first update, or a start from zero motion), so LK starts at the coarsest pyramid
            level; otherwise it refines over the finest `REFINE_LEVELS` levels only.
        search: static; also run LK from a coarse-to-fine correlation search (over the
            features' search levels) and keep, per pixel, whichever result has the higher NCC
            (doubles the LK cost).
        radius: static; LK window half-size r (window (2r+1)² at every pyramid level).
        iters: static; LK Gauss–Newton iterations per pyramid level.
        forward_backward: static; also track each target back into i and down-weight pixels
            whose round trip misses the grid pixel (doubles the LK cost).

    Returns:
        delta (E, h, w, 2) grid px (target = coords1 + delta) and weight (E, h, w, 2) in [0, 1]
        (0 outside image j, on untextured or photometrically inconsistent windows).
    """
    if search and not feat_i.desc:
        raise ValueError("matcher_update(search=True) needs matcher_features(search_levels > 0)")
    e, h, w, _ = coords1.shape
    hgt, wid = feat_j.gray[0].shape[-2:]
    ok = valid[:, None, None, None] & jnp.isfinite(coords1)
    safe = jnp.where(ok, coords1, 0.0)
    lim = 2.0 * max(h, w)
    start = jnp.clip(safe, -lim, 2 * lim)

    src = GRID * pixel_grid(h, w, coords1.dtype).reshape(-1, 2)  # (n, 2) full-res
    src = jnp.broadcast_to(src, (e, *src.shape))
    fresh = jnp.ones((e,), bool) if fresh is None else fresh
    every = range(len(feat_i.gray) - 1, -1, -1)
    track = jax.vmap(lambda gi, gj, s, d: _lk(gi, gj, s, d, radius, iters, every))
    dst, hess, ncc = _coarse_to_fine(
        feat_i.gray, feat_j.gray, src, GRID * start.reshape(e, -1, 2), fresh, radius, iters
    )
    if search:
        # LK from the correlation-search estimate too; keep the photometrically better result.
        found = _search(feat_i, feat_j, start)
        dst_s, hess_s, ncc_s = track(feat_i.gray, feat_j.gray, src, GRID * found.reshape(e, -1, 2))
        better = ncc_s > ncc + SEARCH_MARGIN
        dst = jnp.where(better[..., None], dst_s, dst)
        hess = jnp.where(better[..., None], hess_s, hess)
        ncc = jnp.where(better, ncc_s, ncc)

    conf = _texture_confidence((hess[..., 0], hess[..., 1], hess[..., 2]), hgt, wid)
    conf = conf * feat_i.unique.reshape(e, -1)
    conf = conf * jnp.clip((ncc - NCC_FLOOR) / (1 - NCC_FLOOR), 0.0, 1.0)
    inside = (
        (dst[..., 0] >= radius)
        & (dst[..., 0] <= wid - 1 - radius)
        & (dst[..., 1] >= radius)
        & (dst[..., 1] <= hgt - 1 - radius)
    )
    conf = jnp.where(inside, conf, 0.0)
    if forward_backward:
        back, _, _ = track(feat_j.gray, feat_i.gray, dst, src)
        err2 = jnp.sum((back - src) ** 2, -1)
        conf = conf * jnp.exp(-err2 / FB_SCALE**2)

    target = dst.reshape(e, h, w, 2) / GRID
    keep = ok.all(-1, keepdims=True)
    delta = jnp.where(keep, target - safe, 0.0)
    weight = jnp.where(keep, jnp.repeat(conf.reshape(e, h, w, 1), 2, -1), 0.0)
    return delta, weight


def matcher_update_edges(
    feats: MatcherFeatures,
    ii: jax.Array,
    jj: jax.Array,
    coords1: jax.Array,
    valid: jax.Array,
    fresh: jax.Array | None = None,
    *,
    chunk: int = EDGE_CHUNK,
    **kwargs,
) -> tuple[jax.Array, jax.Array]:
    """`matcher_update` of the edges (ii → jj) of a fixed-capacity list, skipping empty slots.

    The valid edges are moved to the front (stable order, fresh ones first) and matched in
    chunks of `chunk`; a chunk with no valid edge is not computed (`lax.cond`), nor are the
    coarse pyramid levels of a chunk with no fresh edge. Global BA's graph fills a fraction of
    its slots (62 of 288 at the end of the synthetic run), so it costs what its valid edges cost.
    Each edge gets what one `matcher_update` over the whole list gives it (edges are
    independent).

    Args:
        feats: `MatcherFeatures` of N frame slots (leading axis N).
        ii, jj: (E,) int32 source / target slots in [0, N).
        coords1: (E, h, w, 2) current reprojection of the grid of ii into jj (grid px).
        valid: (E,) bool.
        fresh: (E,) bool, default all: as `matcher_update`.
        chunk: static edges per chunk.
        kwargs: static options of `matcher_update`.

    Returns:
        delta, weight (E, h, w, 2) as `matcher_update`.
    """
    e = ii.shape[0]
    c = max(1, min(chunk, e))
    pad = -e % c
    fresh = jnp.ones((e,), bool) if fresh is None else fresh
    rank = jnp.where(valid, jnp.where(fresh, 0, 1), 2)
    order = jnp.argsort(rank, stable=True)  # valid fresh edges, then the other valid ones
    args = (ii, jj, coords1, valid, fresh)
    args = tuple(jnp.pad(x[order], [(0, pad)] + [(0, 0)] * (x.ndim - 1)) for x in args)

    def one(args):
        i, j, xy, v, f = args
        take = lambda k: jax.tree_util.tree_map(lambda x: x[k], feats)  # noqa: E731
        zeros = jnp.zeros_like(xy)
        return jax.lax.cond(
            jnp.any(v),
            lambda: matcher_update(take(i), take(j), xy, v, f & v, **kwargs),
            lambda: (zeros, zeros),
        )

    split = lambda x: x.reshape(-1, c, *x.shape[1:])  # noqa: E731
    delta, weight = jax.lax.map(one, tuple(split(x) for x in args))
    inverse = jnp.argsort(order)
    return tuple(x.reshape(-1, *x.shape[2:])[:e][inverse] for x in (delta, weight))
