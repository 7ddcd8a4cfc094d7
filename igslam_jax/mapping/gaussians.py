"""The Gaussian buffer: fixed capacity G_MAX, a `valid` mask and the source keyframe id.

Invalid slots hold finite filler (zero mean, log-scale -10, identity quaternion, opacity logit
-20, black colour) so that they are numerically inert everywhere.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GaussianBuffer:
    """3D Gaussians with colour optimised directly (no spherical harmonics). Capacity G_MAX."""

    means: jax.Array  # (G_MAX, 3) world positions
    log_scales: jax.Array  # (G_MAX, 3) log of per-axis standard deviations
    quats: jax.Array  # (G_MAX, 4) unit quaternions (w, x, y, z), local->world rotation
    logit_opacities: jax.Array  # (G_MAX,) pre-sigmoid opacity
    colors: jax.Array  # (G_MAX, 3) RGB in [0, 1] (optimised directly)
    valid: jax.Array  # (G_MAX,) bool; False slots are free and inert
    kf_id: jax.Array  # (G_MAX,) int32 source keyframe slot (-1 when free)

    @property
    def capacity(self) -> int:
        return self.means.shape[0]


def empty_gaussians(g_max: int, dtype=jnp.float32) -> GaussianBuffer:
    """An all-free buffer of capacity `g_max` with inert filler."""
    return GaussianBuffer(
        means=jnp.zeros((g_max, 3), dtype),
        log_scales=jnp.full((g_max, 3), -10.0, dtype),
        quats=jnp.zeros((g_max, 4), dtype).at[:, 0].set(1.0),
        logit_opacities=jnp.full((g_max,), -20.0, dtype),
        colors=jnp.zeros((g_max, 3), dtype),
        valid=jnp.zeros((g_max,), bool),
        kf_id=jnp.full((g_max,), -1, jnp.int32),
    )
