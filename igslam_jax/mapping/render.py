"""Public rasterizer API: `render(gaussians, viewmat, intrinsics, ...) -> RenderOutput`.

Inria / MonoGS semantics (the rasterizer IG-SLAM trains with): black background, unnormalised depth sum(w z),
accumulated alpha, 16 x 16 tiles (Inria's 3-sigma tile rectangle decides which pixels a Gaussian
may touch). Compositing runs on BLOCK x BLOCK pixel blocks, each over the `k_tile` nearest (by
camera z) Gaussians that reach alpha >= 1/255 somewhere in it (exactly Inria's image whenever
`overflow` is 0; see binning.py).

Differentiability: colors, depths and alphas are differentiable w.r.t. every float field of the
buffer (and the pose / intrinsics). `touched`, `radii` and `overflow` are integer-valued
statistics. For the densification statistic pass `means2d_offset = zeros((G, 2))` and
differentiate w.r.t. it: the gradient is dLoss/dmeans2d in pixel units (MonoGS' "viewspace"
gradient is this times (W/2, H/2)). Under `jax.vmap(render, in_axes=(None, 0, 0))` a
`means2d_offset` keyword argument is mapped over its leading axis, so give it shape (V, G, 2).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from igslam_jax.kernels import rasterize as pallas
from igslam_jax.mapping import reference
from igslam_jax.mapping.binning import bin_gaussians, default_max_pairs, sort_pairs, tile_grid
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.project import project_gaussians

BACKENDS = ("reference", "reference_autodiff", "pallas", "auto")
BLOCK = 8  # compositing block side (pixels); divides `tile`


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RenderOutput:
    """One rendered view. G_MAX is the buffer capacity."""

    colors: jax.Array  # (H, W, 3) composited RGB (black background)
    depths: jax.Array  # (H, W) unnormalised depth sum_i w_i z_i (MonoGS)
    alphas: jax.Array  # (H, W) accumulated alpha 1 - T_final
    touched: jax.Array  # (G_MAX,) float32 pixels each Gaussian was composited at
    radii: jax.Array  # (G_MAX,) int32 screen radius (0 = culled / invalid)
    means2d: jax.Array  # (G_MAX, 2) projected centres (u, v) in pixels (+ means2d_offset)
    overflow: jax.Array  # () int32 blocks rendered with fewer candidates than reach them


def _blocks(width: int, height: int, block: int, dtype):
    """Block corners (n_blocks, 2), local pixel centres (block², 2), in-image mask (n_blocks, block²)."""
    gx, gy = tile_grid(width, height, block)
    by, bx = jnp.divmod(jnp.arange(gx * gy), gx)
    ly, lx = jnp.divmod(jnp.arange(block * block), block)
    origins = (jnp.stack([bx, by], -1) * block).astype(dtype)
    local = jnp.stack([lx, ly], -1).astype(dtype)
    inside = (bx[:, None] * block + lx[None] < width) & (by[:, None] * block + ly[None] < height)
    return origins, local, inside


def _untile(a: jax.Array, width: int, height: int, tile: int) -> jax.Array:
    """(n_tiles, tile², ...) per-tile pixels -> (H, W, ...) image."""
    gx, gy = tile_grid(width, height, tile)
    rest = a.shape[2:]
    a = a.reshape(gy, gx, tile, tile, *rest)
    a = jnp.swapaxes(a, 1, 2).reshape(gy * tile, gx * tile, *rest)
    return a[:height, :width]


@functools.partial(
    jax.jit,
    static_argnames=("width", "height", "near", "k_tile", "tile", "backend", "max_pairs"),
)
def render(
    gaussians: GaussianBuffer,
    viewmat: jax.Array,
    intrinsics: jax.Array,
    *,
    width: int,
    height: int,
    near: float = 0.01,
    k_tile: int = 256,
    tile: int = 16,
    backend: str = "reference",
    means2d_offset: jax.Array | None = None,
    max_pairs: int | None = None,
) -> RenderOutput:
    """Rasterize the buffer into one view.

    Args:
        gaussians: the map (capacity G_MAX); invalid slots change no output bit.
        viewmat: (4, 4) world -> camera.
        intrinsics: (4,) fx, fy, cx, cy at this width / height.
        width, height: image size (static).
        near: near plane; Gaussians with camera z <= near are culled (static).
        k_tile: candidates per BLOCK x BLOCK block (static); blocks with more report in
            `overflow` and keep the k_tile nearest.
        tile: tile side in pixels (static).
        backend: "reference" (pure jnp, custom backward scan) or "reference_autodiff" (same
            forward, plain autodiff: forward-mode capable, slower reverse mode) or "pallas"
            (igslam_jax.kernels.rasterize: 16 x 16 tiles over every pair, no k_tile cut,
            `overflow` = tiles that lost pairs to max_pairs; interpret mode on CPU) or "auto"
            ("pallas" on GPU, "reference" on CPU, chosen per platform when the program is
            lowered: `jax.lax.platform_dependent`); static.
        means2d_offset: optional (G_MAX, 2) zeros to differentiate for dLoss/dmeans2d.
        max_pairs: static size of the tile-Gaussian pair buffer
            (default `binning.default_max_pairs`).

    Returns:
        `RenderOutput`.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown render backend {backend!r}; expected one of {BACKENDS}")
    if tile % BLOCK:
        raise ValueError(f"tile {tile} must be a multiple of the compositing block {BLOCK}")
    g = gaussians.capacity
    bx, by = tile_grid(width, height, BLOCK)
    if max_pairs is None:
        max_pairs = default_max_pairs(g, bx * by, k_tile)

    proj = project_gaussians(gaussians, viewmat, intrinsics, width=width, height=height, near=near)
    bins = bin_gaussians(
        proj.means2d,
        proj.radii,
        proj.depths,
        proj.extents,
        width=width,
        height=height,
        tile=tile,
        block=BLOCK,
        k_tile=k_tile,
        max_pairs=max_pairs,
    )
    means2d = proj.means2d if means2d_offset is None else proj.means2d + means2d_offset
    visible = bins.radii > 0
    feats = jnp.concatenate(
        [
            means2d,
            proj.conics,
            (proj.opacities * visible)[:, None],
            gaussians.colors,
            proj.depths[:, None],
        ],
        -1,
    )  # (G, F)

    def pallas_path(feats, proj, bins):
        pairs = sort_pairs(
            proj.means2d,
            proj.radii,
            proj.depths,
            width=width,
            height=height,
            tile=tile,
            max_pairs=max_pairs,
        )
        color, depth, alpha, touched = pallas.rasterize_tiles(
            feats, pairs, width=width, height=height, tile=tile
        )
        images = (_untile(a, width, height, tile) for a in (color, depth, alpha))
        return (*images, touched, pairs.radii, pallas.tile_overflow(pairs))

    def reference_path(feats, proj, bins):
        cand = jnp.where(bins.mask[..., None], feats[bins.ids], 0.0)  # (n_tiles, K, F)
        origins, local, inside = _blocks(width, height, BLOCK, feats.dtype)
        color, depth, alpha, touched = reference.composite_tiles(
            cand, bins.mask, origins, local, inside, autodiff=backend == "reference_autodiff"
        )
        touched = (
            jnp.zeros((g,), jnp.float32)
            .at[bins.ids]
            .add(jnp.where(bins.mask, touched, 0).astype(jnp.float32))
        )
        images = (_untile(a, width, height, BLOCK) for a in (color, depth, alpha))
        return (*images, touched, bins.radii, bins.overflow)

    if backend == "auto":  # decided when lowering: a CPU or a GPU program from one trace
        composited = jax.lax.platform_dependent(
            feats, proj, bins, cpu=reference_path, default=pallas_path
        )
    else:
        composited = (pallas_path if backend == "pallas" else reference_path)(feats, proj, bins)
    colors, depths, alphas, touched, radii, overflow = composited
    return RenderOutput(
        colors=colors,
        depths=depths,
        alphas=alphas,
        touched=touched,
        radii=radii,
        means2d=means2d,
        overflow=overflow,
    )
