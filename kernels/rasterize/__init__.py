"""Pallas tile rasterizer: forward and backward kernels behind a custom_vjp (GPU backend)."""

from igslam_jax.kernels.rasterize.api import per_platform, rasterize_tiles, tile_overflow

__all__ = ["per_platform", "rasterize_tiles", "tile_overflow"]
