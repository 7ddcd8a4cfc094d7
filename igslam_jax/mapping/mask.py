"""Covariance mask: which pixels may seed Gaussians (IG-SLAM's low-uncertainty selection).

The paper seeds Gaussians only where the normalised depth variance is low: high-variance pixels
(depth edges, textureless or far regions) would start Gaussians at wrong depths.

The construction is the official code's (utils/mask_utils.py):

1. sigma~ = (Sigma - min) / (max - min) over the image (a constant map gives all zeros).
2. High = maxfilter_k(sigma~) > threshold: a k x k maximum filter with scipy's 'mirror' boundary
   and origin 0 (for even k the window of pixel i is [i - k/2, i + k/2 - 1]).
3. Maj(x) = [box sum of x over (2r+1)^2 pixels > k^2 / 2], r = (k - 1) // 2 (31 x 31 and 512 for
   k = 32), the box truncated at the border (zero outside).
4. Valid = Maj(1 - Maj(High)); the outermost border therefore ends up invalid.

The official code builds this mask but never applies it (its selection keeps every pixel); with
`cfg.mapping.covariance_mask` False we reproduce that effective keep-all, with True (paper,
default) the mask really removes pixels.

Step 1 is the paper's `uncertainty="minmax"`. The depth variance grows as z⁴ for a constant
disparity variance, so the min-max normalisation marks every far surface as uncertain (the far
41 % of the built-in scene's images), however well the matches constrain it. `"relative"`
replaces step 1 with the relative depth std r = σ_z / z (= σ_d / d, the disparity's own relative
uncertainty) divided by its image median, so the threshold counts in "times the typical
uncertainty": unchanged by a global scale of the scene and by the covariance's absolute level
(the BA weights are not calibrated inverse variances), and the same near and far.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax


def _max_filter(x: jax.Array, k: int) -> jax.Array:
    """k x k maximum filter, scipy mode='mirror', origin 0.  x: (H, W)."""
    lo, hi = k // 2, k - 1 - k // 2
    xp = jnp.pad(x, ((lo, hi), (lo, hi)), mode="reflect")
    return lax.reduce_window(xp, -jnp.inf, lax.max, (k, k), (1, 1), "VALID")


def _majority(x: jax.Array, k: int) -> jax.Array:
    """[truncated box sum over (2r+1)^2 > k^2/2], r = (k-1)//2.  x: (H, W) {0,1} float."""
    r = (k - 1) // 2
    s = lax.reduce_window(x, 0.0, lax.add, (2 * r + 1, 2 * r + 1), (1, 1), ((r, r), (r, r)))
    return (s > k * k / 2).astype(x.dtype)


UNCERTAINTIES = ("minmax", "relative")


def covariance_mask(
    variance: jax.Array,
    depth: jax.Array | None = None,
    *,
    threshold: float = 0.2,
    kernel: int = 32,
    enabled: bool = True,
    uncertainty: str = "minmax",
) -> jax.Array:
    """Pixels whose depth may seed Gaussians.

    Args:
      variance: (H, W) depth variance Sigma_d at the level's resolution (finite).
      depth: (H, W) depth at the same pixels (needed by "relative").
      threshold: on the max-filtered uncertainty: the normalised variance for "minmax"
        (`cfg.mapping.mask_threshold`), multiples of the median relative std for "relative"
        (`cfg.mapping.mask_relative_threshold`).
      kernel: filter size k (`cfg.mapping.mask_kernel`).
      enabled: False returns all-True (the official code's effective behaviour).
      uncertainty: static, "minmax" (paper) or "relative" (see the module docstring).

    Returns:
      (H, W) bool, True = keep.
    """
    if not enabled:
        return jnp.ones(variance.shape, bool)
    v = variance.astype(jnp.float32)
    if uncertainty == "relative":
        r = jnp.sqrt(jnp.maximum(v, 0.0)) / jnp.maximum(depth.astype(jnp.float32), 1e-12)
        norm = r / jnp.maximum(jnp.median(r), 1e-30)
    else:
        lo, hi = jnp.min(v), jnp.max(v)
        span = hi - lo
        norm = jnp.where(span > 0, (v - lo) / jnp.where(span > 0, span, 1.0), 0.0)
    high = (_max_filter(norm, kernel) > threshold).astype(jnp.float32)
    return _majority(1.0 - _majority(high, kernel), kernel) > 0.5
