"""Rendering metrics as IG-SLAM's and MonoGS's evaluation code computes them.

- PSNR over the elements where the ground truth is positive (per channel), data range 1.
- SSIM in the 3DGS/MonoGS variant: 11 x 11 Gaussian window (sigma 1.5), C1 = 0.01^2,
  C2 = 0.03^2, per-channel convolution with zero padding 5 ("same" size), mean over the whole map,
  no mask. It reads slightly higher than scikit-image / dm-pix, which drop the border.

Shapes:
    img, gt: (H, W, 3) float in [0, 1]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

_WINDOW = 11
_SIGMA = 1.5
_C1 = 0.01**2
_C2 = 0.03**2


@jax.jit
def psnr(img: jax.Array, gt: jax.Array) -> jax.Array:
    """Masked PSNR in dB: MSE over the elements with gt > 0, 20 log10(1 / sqrt(MSE)).

    Args:
        img: (H, W, C) rendered image in [0, 1].
        gt: (H, W, C) ground-truth image in [0, 1].

    Returns:
        () PSNR (NaN if no element of gt is positive).
    """
    mask = (gt > 0).astype(img.dtype)
    mse = jnp.sum(mask * (img - gt) ** 2) / jnp.sum(mask)
    return 20.0 * jnp.log10(1.0 / jnp.sqrt(mse))


def _gaussian_1d(dtype: jnp.dtype) -> jax.Array:
    """(11,) normalised Gaussian taps, sigma 1.5."""
    x = jnp.arange(_WINDOW, dtype=dtype) - _WINDOW // 2
    g = jnp.exp(-(x**2) / (2 * _SIGMA**2))
    return g / jnp.sum(g)


def _blur(x: jax.Array) -> jax.Array:
    """Zero-padded "same" 11 x 11 Gaussian filter of every (H, W) plane of x: (B, H, W)."""
    g = _gaussian_1d(x.dtype)
    lhs = x[:, None]  # (B, 1, H, W)
    pad = _WINDOW // 2
    dn = ("NCHW", "OIHW", "NCHW")
    hi = jax.lax.Precision.HIGHEST
    y = jax.lax.conv_general_dilated(
        lhs,
        g.reshape(1, 1, _WINDOW, 1),
        (1, 1),
        ((pad, pad), (0, 0)),
        dimension_numbers=dn,
        precision=hi,
    )
    y = jax.lax.conv_general_dilated(
        y,
        g.reshape(1, 1, 1, _WINDOW),
        (1, 1),
        ((0, 0), (pad, pad)),
        dimension_numbers=dn,
        precision=hi,
    )
    return y[:, 0]


@jax.jit
def ssim_map(img: jax.Array, gt: jax.Array) -> jax.Array:
    """Per-pixel, per-channel 3DGS-style SSIM (zero-padded Gaussian window).

    Args:
        img: (H, W, C) rendered image in [0, 1].
        gt: (H, W, C) ground-truth image in [0, 1].

    Returns:
        (H, W, C) SSIM map.
    """
    a = jnp.moveaxis(img, -1, 0)  # (C, H, W)
    b = jnp.moveaxis(gt, -1, 0)
    mu_a, mu_b, aa, bb, ab = jnp.split(_blur(jnp.concatenate([a, b, a * a, b * b, a * b])), 5)
    var_a = aa - mu_a**2
    var_b = bb - mu_b**2
    cov = ab - mu_a * mu_b
    num = (2 * mu_a * mu_b + _C1) * (2 * cov + _C2)
    den = (mu_a**2 + mu_b**2 + _C1) * (var_a + var_b + _C2)
    return jnp.moveaxis(num / den, 0, -1)


@jax.jit
def ssim(img: jax.Array, gt: jax.Array) -> jax.Array:
    """3DGS-style SSIM: the mean of `ssim_map` over all pixels and channels.

    Args:
        img: (H, W, C) rendered image in [0, 1].
        gt: (H, W, C) ground-truth image in [0, 1].

    Returns:
        () SSIM.
    """
    return jnp.mean(ssim_map(img, gt))
