"""Training-free per-frame features of the weight-free matcher, and its image sampling.

Coordinates: full-resolution pixel centres are integers; grid pixel (u, v) sits at full-resolution
(8u, 8v) (DROID convention). Level l of the image pyramid is a 2×2 box pool of level l−1 (an odd
last row or column is padded by repeating it), so its pixel x_l sits at full-resolution
X = 2^l·x_l + (2^l − 1)/2 (`to_level` / `from_level`).

The pyramid is as deep as the image allows (`pyramid_levels`): its coarsest level is about
`COARSEST_SIZE` pixels on the short side whatever the working size, so LK's capture range is the
same fraction of the image (and the same number of grid pixels per official-size grid pixel) at
160×120 and at 640×480.

The correlation descriptor of search level l at full-resolution position X is the 7×7 lattice of
a Gaussian-blurred (sigma 2·2^l px) copy of the gray image at offsets 4·2^l·(a, b), a, b ∈ {−3..3}
(a 24·2^l px footprint), zero-mean and L2-normalised, so dot products are normalised
cross-correlations. Grid pixels carry every level's descriptor (source side); level l's target
side holds it at the centres of 2^l × 2^l cells of grid pixels, where the level-l correlation
pyramid level of DROID puts its pooled targets.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

GRID = 8  # full-resolution pixels per grid pixel
DESC_RADIUS = 3  # descriptor lattice half-size (7×7 taps)
DESC_STRIDE = 4  # full-resolution pixels between descriptor taps
DESC_BLUR = 2.0  # Gaussian sigma (full-resolution px) of the descriptor image
WINDOW_MARGIN = 16  # px outside the image where `sample_windows` is exact
COARSEST_SIZE = 12  # smallest short side (px) of the coarsest pyramid level
MIN_LEVELS = 4  # at least down to 1/8 (the grid's own scale)
_NCC_EPS = 1e-30  # under an NCC's root (gray⁴): only keeps 0/0 of flat windows finite
_DESC_FLOOR = 0.02  # contrast floor of the normalisation (flat patches correlate weakly)
LK_RADIUS = 5  # LK window half-size r: windows of (2r+1)² px at every pyramid level
UNIQUE_RADII = (6.0, 8.0, 10.0, 12.0, 14.0, 16.0)  # px: offsets (8 directions) of the self-test
UNIQUE_NCC = (0.9, 0.98)  # self-NCC from which a window loses weight, and at which it has none
_LUMA = (0.299, 0.587, 0.114)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MatcherFeatures:
    """Per-frame precomputation (fixed shapes; a leading KF or edge axis may be added).

    Shapes (image H × W, grid h = H/8, w = W/8, L pyramid levels):
        gray: tuple of L arrays, level l of shape (⌈H / 2^l⌉, ⌈W / 2^l⌉) (rounded up at each
            halving): grayscale pyramid.
        desc: tuple of S arrays (h, w, 49): unit-norm descriptors of the grid pixels for search
            level l (the source side of a correlation).
        desc_cells: tuple of S arrays (⌈h / 2^l⌉, ⌈w / 2^l⌉, 49): the same descriptors at the
            centres of the level-l cells of 2^l × 2^l grid pixels (the target side).
        unique: (h, w) in [0, 1]: how unambiguous each grid pixel's level-0 LK window is
            (`uniqueness`).
    """

    gray: tuple[jax.Array, ...]
    desc: tuple[jax.Array, ...]
    desc_cells: tuple[jax.Array, ...]
    unique: jax.Array


def to_level(x: jax.Array, level: int) -> jax.Array:
    """Full-resolution coordinates → pyramid level `level` coordinates (same shape)."""
    return (x - (2**level - 1) / 2) / 2**level


def from_level(x: jax.Array, level: int) -> jax.Array:
    """Pyramid level `level` coordinates → full-resolution coordinates (same shape)."""
    return x * 2**level + (2**level - 1) / 2


def sample_windows(img: jax.Array, centers: jax.Array, radius: int) -> jax.Array:
    """Bilinear samples of the (2r+1)² integer-offset window around each centre.

    All taps of a window share the centre's fractional part, so each window is one
    (2r+2)² slice of the edge-padded image and four fixed weights. Samples equal bilinear
    interpolation with edge clamping; centres further than `WINDOW_MARGIN` px outside the image
    are clamped to that band (their windows are out of view anyway).

    Args:
        img: (H, W) image.
        centers: (n, 2) window centres (x, y) in pixels.
        radius: static half-size r.

    Returns:
        (n, 2r+1, 2r+1) samples, [k, dy + r, dx + r] at centre k + (dx, dy); differentiable in
        `img` and `centers`.
    """
    hgt, wid = img.shape
    p = 2 * radius + 1
    pad = radius + WINDOW_MARGIN + 1
    padded = jnp.pad(img, pad, mode="edge")
    cx = jnp.clip(centers[:, 0], -WINDOW_MARGIN, wid - 1.0 + WINDOW_MARGIN)
    cy = jnp.clip(centers[:, 1], -WINDOW_MARGIN, hgt - 1.0 + WINDOW_MARGIN)
    x0, y0 = jnp.floor(cx), jnp.floor(cy)
    fx, fy = (cx - x0)[:, None, None], (cy - y0)[:, None, None]
    start = jnp.stack([y0, x0], -1).astype(jnp.int32) + (pad - radius)
    block = jax.vmap(lambda s: jax.lax.dynamic_slice(padded, s, (p + 1, p + 1)))(start)
    return (1 - fy) * ((1 - fx) * block[:, :-1, :-1] + fx * block[:, :-1, 1:]) + fy * (
        (1 - fx) * block[:, 1:, :-1] + fx * block[:, 1:, 1:]
    )


def window_weights(radius: int, dtype) -> jax.Array:
    """Normalised Gaussian weights (P²,) of the P × P window, P = 2r+1, row-major (y, x)."""
    o = jnp.arange(-radius, radius + 1, dtype=dtype)
    sigma = 0.6 * radius + 0.5
    g = jnp.exp(-0.5 * (o / sigma) ** 2)
    wts = (g[:, None] * g[None, :]).reshape(-1)
    return wts / wts.sum()


def center(a: jax.Array, wts: jax.Array) -> jax.Array:
    """Windows (n, P²) minus their weighted means."""
    return a - jnp.sum(a * wts, -1, keepdims=True)


def uniqueness(gray: jax.Array, radius: int = LK_RADIUS) -> jax.Array:
    """How unambiguous each grid pixel's LK window is (h, w) in [0, 1].

    A window that looks like a copy of itself a few pixels away (repeated texture: tiles,
    stripes, a fence) can be matched to the wrong copy with full photometric agreement, and
    nothing in the match itself tells. So the window is compared, in its own image, with the
    windows at `UNIQUE_RADII` px in 8 directions; the largest zero-mean NCC s gives
    1 − (s − a) / (b − a) clipped to [0, 1], (a, b) = `UNIQUE_NCC`. The offsets start past the
    shifts where any smooth window still correlates with itself, and reach the capture range of
    LK's finest levels. A straight edge is self-similar along itself too: the texture factor
    already gives it no weight.

    Args:
        gray: (H, W) level-0 grayscale image; the grid pixel (u, v) sits at (8u, 8v).
    """
    h, w = gray.shape[0] // GRID, gray.shape[1] // GRID
    ys, xs = jnp.meshgrid(jnp.arange(h), jnp.arange(w), indexing="ij")
    src = GRID * jnp.stack([xs, ys], -1).reshape(-1, 2).astype(gray.dtype)  # (n, 2)
    angle = jnp.arange(8, dtype=gray.dtype) * (jnp.pi / 4)
    ring = jnp.stack([jnp.cos(angle), jnp.sin(angle)], -1)  # (8, 2)
    offsets = (jnp.asarray(UNIQUE_RADII, gray.dtype)[:, None, None] * ring).reshape(-1, 2)
    wts = window_weights(radius, gray.dtype)
    p = 2 * radius + 1
    centers = jnp.concatenate([src, (src[None] + offsets[:, None]).reshape(-1, 2)])
    windows = center(sample_windows(gray, centers, radius).reshape(-1, p * p), wts)
    tmpl, other = windows[: len(src)], windows[len(src) :].reshape(len(offsets), len(src), -1)
    # Contractions, not sums of broadcast products: XLA:CPU (jaxlib 0.10.2) compiled that form,
    # inside a jitted program, to NCCs that left 25-55 % of a frame's grid pixels unique
    # instead of 90-96 % (`tests/tracking/test_matcher.py`).
    num = jnp.einsum("k,nk,onk->on", wts, tmpl, other, precision="highest")  # (offsets, n)
    var_t = jnp.einsum("k,nk,nk->n", wts, tmpl, tmpl, precision="highest")
    var_o = jnp.einsum("k,onk,onk->on", wts, other, other, precision="highest")
    best = jnp.max(jnp.clip(num / jnp.sqrt(var_t * var_o + _NCC_EPS), -1.0, 1.0), axis=0)
    lo, hi = UNIQUE_NCC
    return jnp.clip((hi - best) / (hi - lo), 0.0, 1.0).reshape(h, w)


def _gaussian_blur(img: jax.Array, sigma: float) -> jax.Array:
    """Separable Gaussian blur with edge padding; img (H, W) → (H, W)."""
    r = int(3 * sigma + 0.5)
    k = jnp.exp(-0.5 * (jnp.arange(-r, r + 1) / sigma) ** 2)
    k = (k / k.sum()).astype(img.dtype)
    pad = jnp.pad(img, r, mode="edge")
    rows = jax.vmap(lambda row: jnp.convolve(row, k, mode="valid"))(pad)
    return jax.vmap(lambda col: jnp.convolve(col, k, mode="valid"), in_axes=1, out_axes=1)(rows)


def pyramid_levels(height: int, width: int) -> int:
    """Number of pyramid levels of an H × W image: halve while the short side stays at least
    `COARSEST_SIZE` px, and never fewer than `MIN_LEVELS` (e.g. 160×120 → 4, 320×240 → 5,
    512×384 and 640×480 → 6)."""
    short, levels = min(height, width), 1
    while short / 2**levels >= COARSEST_SIZE:
        levels += 1
    return max(levels, MIN_LEVELS)


def _pool(g: jax.Array) -> jax.Array:
    """2×2 box pool of (H, W), an odd last row / column repeated first."""
    g = jnp.pad(g, ((0, g.shape[0] % 2), (0, g.shape[1] % 2)), mode="edge")
    return g.reshape(g.shape[0] // 2, 2, g.shape[1] // 2, 2).mean(axis=(1, 3))


def matcher_features(
    image: jax.Array, levels: int | None = None, search_levels: int = 0
) -> MatcherFeatures:
    """Grayscale pyramid and correlation descriptors of one frame.

    Args:
        image: (H, W, 3) float32 RGB in [0, 1]; H and W multiples of 8.
        levels: static number of grayscale pyramid levels (level 0 = full resolution); None =
            `pyramid_levels(H, W)`.
        search_levels: static number of correlation search levels (0: no descriptors; the
            optional search of `matcher_update(search=True)` needs them).

    Returns:
        `MatcherFeatures` (shapes in its docstring).
    """
    gray = image @ jnp.asarray(_LUMA, image.dtype)  # (H, W)
    if levels is None:
        levels = pyramid_levels(*gray.shape)
    pyr = [gray]
    for _ in range(levels - 1):
        pyr.append(_pool(pyr[-1]))

    h, w = gray.shape[0] // GRID, gray.shape[1] // GRID
    src, tgt = [], []
    for lvl in range(search_levels):
        blurred = _gaussian_blur(gray, DESC_BLUR * 2**lvl)
        src.append(_descriptors(blurred, GRID * jnp.arange(h), GRID * jnp.arange(w), lvl))
        ys = GRID * from_level(jnp.arange(-(-h // 2**lvl)), lvl)  # level-l cell centres
        xs = GRID * from_level(jnp.arange(-(-w // 2**lvl)), lvl)
        tgt.append(_descriptors(blurred, ys, xs, lvl))
    return MatcherFeatures(
        gray=tuple(pyr), desc=tuple(src), desc_cells=tuple(tgt), unique=uniqueness(gray)
    )


def _descriptors(blurred: jax.Array, ys: jax.Array, xs: jax.Array, level: int) -> jax.Array:
    """Unit-norm 7×7 lattice descriptors of search level `level` at integer positions.

    Args:
        blurred: (H, W) image blurred for this level.
        ys: (m,) and xs: (n,) integer-valued full-res row / column positions.

    Returns:
        (m, n, 49) descriptors (lattice stride DESC_STRIDE·2^level, edge-clamped).
    """
    taps = jnp.arange(-DESC_RADIUS, DESC_RADIUS + 1) * DESC_STRIDE * 2**level
    yy = jnp.clip(ys.astype(jnp.int32)[:, None] + taps, 0, blurred.shape[0] - 1)
    xx = jnp.clip(xs.astype(jnp.int32)[:, None] + taps, 0, blurred.shape[1] - 1)
    patch = blurred[yy[:, None, :, None], xx[None, :, None, :]]  # (m, n, 7, 7)
    patch = patch.reshape(*patch.shape[:2], -1)
    patch = patch - patch.mean(-1, keepdims=True)
    c = patch.shape[-1]
    norm = jnp.sqrt(jnp.sum(patch**2, -1, keepdims=True) + c * _DESC_FLOOR**2)
    return patch / norm
