"""Pallas tile rasterizer: forward and backward kernels behind a custom_vjp (specs/mapping.md 4.4)."""

from igslam_jax.kernels.rasterize.api import default_interpret, rasterize_tiles, tile_overflow

__all__ = ["default_interpret", "rasterize_tiles", "tile_overflow"]
