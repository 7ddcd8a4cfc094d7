"""Gaussians from a keyframe's depth at one pyramid level (the official code's insertion).

At level L (L = 1 at full resolution, 2 at 0.8, 3 at 0.64):
- candidate pixels: finite depth with 0 < D <= max_depth, inside the covariance mask;
- a uniform random subset of floor(n_valid / theta_L) of them, theta_L = theta_base / 1.25^(L^2)
  (Open3D `random_down_sample`), drawn as the smallest of per-pixel uniform keys so the batch
  has the static size M = ceil(H W / theta_L) with a `valid` mask;
- back-projected at integer pixel coordinates with the keyframe pose;
- isotropic scale (`init_scale`):
  - "knn" (official): sigma = sqrt(p_L max(dbar^2, 1e-7)), dbar^2 = mean squared distance to
    the 3 nearest neighbours within this batch (exact, chunked brute force — simple-knn's
    distCUDA2 is an approximation of the same quantity), p_L = point_size 1.25^L (adaptive:
    min(0.05, p_L median(D)));
  - "pixel" (ours, SplaTAM-like): sigma = pixel_scale sqrt(theta_L) D / f, i.e. `pixel_scale`
    times the mean spacing of the sampled pixels back-projected at the pixel's depth (no 3-NN);
- opacity `opacity` (official 0.5, logit 0), identity quaternion, colour = the pixel truncated
  to 8 bits.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from igslam_jax.mapping.gaussians import GaussianBuffer

INIT_SCALES = ("knn", "pixel")


def level_number(scale: float) -> int:
    """L of a pyramid scale: 1 for 1.0, 2 for 0.8, 3 for 0.64 (round(log_0.8 s) + 1)."""
    return round(math.log(scale) / math.log(0.8)) + 1


def sampling_factor(theta_base: float, level: int) -> float:
    """theta_L = theta_base / 1.25^(L^2): 17.18, 52.43, 102.4 for L = 3, 2, 1 and base 128."""
    return theta_base / 1.25 ** (level**2)


def num_candidates(height: int, width: int, theta: float) -> int:
    """Static batch size M = ceil(H W / theta)."""
    return max(1, math.ceil(height * width / theta))


def knn3_sq_dist(points: jax.Array, valid: jax.Array, chunk: int = 512) -> jax.Array:
    """Mean squared distance to the 3 nearest other valid points.

    Args:
      points: (M, 3).
      valid: (M,) bool; invalid points are neither queried meaningfully nor neighbours.
      chunk: rows per brute-force block (memory M x chunk).

    Returns:
      (M,) mean of the (up to) 3 smallest squared distances; 0 where no neighbour exists.
    """
    m = points.shape[0]
    k = min(3, max(m - 1, 1))
    idx = jnp.arange(m)

    def row(args):
        p, i = args
        d2 = jnp.sum((points - p) ** 2, axis=-1)
        d2 = jnp.where(valid & (idx != i), d2, jnp.inf)
        near = -jax.lax.top_k(-d2, k)[0]
        ok = jnp.isfinite(near)
        return jnp.sum(jnp.where(ok, near, 0.0)) / jnp.maximum(jnp.sum(ok), 1)

    return jax.lax.map(row, (points, idx), batch_size=min(chunk, m))


def gaussians_from_depth(
    image: jax.Array,
    depth: jax.Array,
    keep: jax.Array,
    viewmat: jax.Array,
    intrinsics: jax.Array,
    key: jax.Array,
    kf_id: jax.Array,
    *,
    theta: float,
    point_size: float,
    adaptive_point_size: bool = False,
    max_depth: float = 100.0,
    init_scale: str = "knn",
    pixel_scale: float = 1.0,
    opacity: float = 0.5,
) -> GaussianBuffer:
    """A candidate batch of M = ceil(H W / theta) Gaussians (invalid entries hold filler).

    Args:
      image: (H, W, 3) colour in [0, 1] at this level.
      depth: (H, W) depth (NaN / inf / <= 0 are ignored).
      keep: (H, W) bool covariance mask.
      viewmat: (4, 4) world->camera.
      intrinsics: (4,) fx fy cx cy at this level.
      key: PRNG key for the subsample.
      kf_id: () int32 source keyframe slot.
      theta: sampling factor theta_L (static).
      point_size: p_L (static; "knn" only).
      init_scale: "knn" | "pixel" (static, see the module docstring).
      pixel_scale: sigma in sampled-pixel spacings ("pixel" only, static).
      opacity: initial opacity in (0, 1) (static).
    """
    if init_scale not in INIT_SCALES:
        raise ValueError(f"init_scale must be one of {INIT_SCALES}, got {init_scale!r}")
    h, w = depth.shape
    m = num_candidates(h, w, theta)
    ok = jnp.isfinite(depth) & (depth > 0) & (depth <= max_depth) & keep
    d = jnp.where(ok, depth, 0.0)
    n_valid = jnp.sum(ok.astype(jnp.int32))
    n_take = jnp.floor(n_valid.astype(jnp.float32) / theta).astype(jnp.int32)

    u = jax.random.uniform(key, (h * w,))
    u = jnp.where(ok.reshape(-1), u, 2.0)
    pix = jax.lax.top_k(-u, m)[1]  # (M,) the m smallest keys (valid pixels first)
    valid = jnp.arange(m) < n_take

    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    vv, uu = pix // w, pix % w
    z = d.reshape(-1)[pix]
    x_cam = jnp.stack([(uu - cx) / fx * z, (vv - cy) / fy * z, z], axis=-1)
    rot, trans = viewmat[:3, :3], viewmat[:3, 3]
    means = (x_cam - trans) @ rot  # R^T (x - t), row form
    means = jnp.where(valid[:, None], means, 0.0)

    if init_scale == "pixel":
        sigma = pixel_scale * math.sqrt(theta) * jnp.maximum(z, 1e-6) / jnp.sqrt(fx * fy)
        log_s = jnp.log(sigma)
    else:
        p = point_size
        if adaptive_point_size:
            med = jnp.nanmedian(jnp.where(ok, depth, jnp.nan))
            p = jnp.minimum(0.05, point_size * jnp.where(jnp.isfinite(med), med, 1.0))
        d2 = jnp.maximum(knn3_sq_dist(means, valid), 1e-7)
        log_s = 0.5 * jnp.log(p * d2)
    logit = math.log(opacity / (1.0 - opacity))

    rgb = jnp.floor(jnp.clip(image.reshape(-1, 3)[pix], 0.0, 1.0) * 255.0) / 255.0
    return GaussianBuffer(
        means=means,
        log_scales=jnp.where(valid[:, None], jnp.repeat(log_s[:, None], 3, axis=1), -10.0),
        quats=jnp.zeros((m, 4), means.dtype).at[:, 0].set(1.0),
        logit_opacities=jnp.where(valid, logit, -20.0),
        colors=jnp.where(valid[:, None], rgb, 0.0),
        valid=valid,
        kf_id=jnp.where(valid, kf_id, -1).astype(jnp.int32),
    )
