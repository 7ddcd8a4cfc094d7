"""Mapping loss: masked L1 colour plus variance-weighted L1 depth (paper and official code).

Per view: L = alpha * mean_{3HW}(|m_c (C_hat - C)|) + (1 - alpha) * mean_{HW}(|w m_d (D_hat - D)|)
with m_c = [C_r + C_g + C_b > rgb_threshold], m_d = [D > 0.01, finite], masked pixels
contributing zero to the means (the official code's reduction), and the depth weight

| depth_weight | w | source |
|---|---|---|
| inv_std | 1 / sqrt(max(Sigma, floor)) | official code (no floor there; ours guards against inf) |
| inv_var | 1 / max(Sigma, floor) | the paper's inverse covariance |
| none | 1 | unweighted ablation |

Non-finite target depth or variance is masked out (m_d = 0) and replaced by finite filler
before any product, so NaN/inf input never reaches the loss or its gradient.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

DEPTH_MIN = 0.01
VAR_FLOOR = 1e-12
DEPTH_WEIGHTS = ("inv_std", "inv_var", "none")


def depth_weights(variance: jax.Array, mode: str, floor: float = VAR_FLOOR) -> jax.Array:
    """(H, W) per-pixel depth weights from the depth variance (finite where it matters)."""
    if mode not in DEPTH_WEIGHTS:
        raise ValueError(f"depth_weight must be one of {DEPTH_WEIGHTS}, got {mode!r}")
    v = jnp.where(jnp.isfinite(variance), jnp.maximum(variance, floor), 1.0)
    if mode == "inv_std":
        return jax.lax.rsqrt(v)
    if mode == "inv_var":
        return 1.0 / v
    return jnp.ones_like(v)


def mapping_loss(
    colors: jax.Array,
    depths: jax.Array,
    gt_colors: jax.Array,
    gt_depths: jax.Array,
    variances: jax.Array,
    alpha: jax.Array,
    *,
    depth_weight: str = "inv_std",
    rgb_threshold: float = 0.01,
) -> jax.Array:
    """Scalar loss of one view.

    Args:
      colors: (H, W, 3) rendered colour.
      depths: (H, W) rendered (unnormalised) depth.
      gt_colors: (H, W, 3) target image in [0, 1].
      gt_depths: (H, W) target depth (metres; NaN/inf/<= 0.01 = no depth).
      variances: (H, W) depth variance of the target.
      alpha: () colour weight (`Hyper.alpha`).
    """
    m_c = (jnp.sum(gt_colors, axis=-1) > rgb_threshold)[..., None]
    l_c = jnp.mean(jnp.abs(jnp.where(m_c, colors - gt_colors, 0.0)))
    finite = jnp.isfinite(gt_depths) & jnp.isfinite(variances)
    m_d = finite & (gt_depths > DEPTH_MIN)
    d = jnp.where(m_d, gt_depths, 0.0)
    w = depth_weights(jnp.where(m_d, variances, 1.0), depth_weight)
    l_d = jnp.mean(jnp.where(m_d, w * jnp.abs(depths - d), 0.0))
    return alpha * l_c + (1.0 - alpha) * l_d
