"""PSNR / SSIM against float64 numpy/scipy formulas, scikit-image and reference values computed
once with scikit-image on the same noisy images."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import ndimage
from skimage import data
from skimage.metrics import structural_similarity

from igslam_jax.eval.image_metrics import psnr, ssim, ssim_map


def _ref_psnr(img: np.ndarray, gt: np.ndarray) -> float:
    m = gt > 0
    mse = np.mean((img[m] - gt[m]) ** 2)
    return float(10 * np.log10(1 / mse))


def _ref_ssim_map(img: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Zero-padded 11 x 11 Gaussian SSIM with a full 2-D window (scipy, float64)."""
    x = np.arange(11) - 5.0
    g = np.exp(-(x**2) / (2 * 1.5**2))
    w = np.outer(g, g) / np.sum(g) ** 2
    out = np.empty_like(img)
    for c in range(img.shape[-1]):
        a, b = img[..., c], gt[..., c]

        def f(z):
            return ndimage.correlate(z, w, mode="constant", cval=0.0)

        ma, mb = f(a), f(b)
        va, vb, cab = f(a * a) - ma**2, f(b * b) - mb**2, f(a * b) - ma * mb
        out[..., c] = ((2 * ma * mb + 1e-4) * (2 * cab + 9e-4)) / (
            (ma**2 + mb**2 + 1e-4) * (va + vb + 9e-4)
        )
    return out


def _pair(shape=(37, 45, 3), seed=0):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(0, 1, shape)
    gt[rng.uniform(size=shape) < 0.2] = 0.0  # holes in the ground truth
    img = np.clip(gt + rng.normal(0, 0.1, shape), 0, 1)
    return img, gt


def test_psnr_matches_masked_numpy_formula():
    img, gt = _pair()
    got = float(psnr(jnp.asarray(img, jnp.float32), jnp.asarray(gt, jnp.float32)))
    assert got == pytest.approx(_ref_psnr(img, gt), abs=1e-4)
    # The mask matters: the unmasked PSNR differs.
    unmasked = 10 * np.log10(1 / np.mean((img - gt) ** 2))
    assert abs(got - unmasked) > 0.1


def test_ssim_matches_zero_padded_reference(x64):
    img, gt = _pair()
    got = np.asarray(ssim_map(jnp.asarray(img), jnp.asarray(gt)))
    np.testing.assert_allclose(got, _ref_ssim_map(img, gt), atol=1e-12)
    assert float(ssim(jnp.asarray(img), jnp.asarray(gt))) == pytest.approx(
        np.mean(_ref_ssim_map(img, gt)), abs=1e-12
    )


def test_ssim_float32_close_to_float64_reference():
    img, gt = _pair()
    got = float(ssim(jnp.asarray(img, jnp.float32), jnp.asarray(gt, jnp.float32)))
    assert got == pytest.approx(np.mean(_ref_ssim_map(img, gt)), abs=2e-5)


def test_ssim_interior_equals_scikit_image():
    img, gt = _pair((40, 48, 3), seed=1)
    _, s_map = structural_similarity(
        img,
        gt,
        gaussian_weights=True,
        sigma=1.5,
        use_sample_covariance=False,
        data_range=1.0,
        channel_axis=-1,
        full=True,
    )
    ours = np.asarray(ssim_map(jnp.asarray(img, jnp.float32), jnp.asarray(gt, jnp.float32)))
    np.testing.assert_allclose(ours[5:-5, 5:-5], s_map[5:-5, 5:-5], atol=2e-5)
    # The zero-padded border is what makes the two means differ.
    assert np.max(np.abs(ours[:5] - s_map[:5])) > 1e-3


def test_identical_images():
    _, gt = _pair()
    g = jnp.asarray(gt, jnp.float32)
    assert float(ssim(g, g)) == pytest.approx(1.0, abs=1e-6)
    assert np.isinf(float(psnr(g, g)))


def test_astronaut_noise_values_from_ecosystem_spec():
    """Astronaut + N(0, sigma), one default_rng(0) drawn for sigma in turn."""
    img = data.astronaut().astype(np.float64) / 255.0
    rng = np.random.default_rng(0)
    ours, skim = [], []
    for sigma in (0.02, 0.05, 0.10):
        noisy = np.clip(img + rng.normal(0.0, sigma, img.shape), 0.0, 1.0)
        ours.append(float(ssim(jnp.asarray(noisy, jnp.float32), jnp.asarray(img, jnp.float32))))
        skim.append(
            structural_similarity(
                noisy,
                img,
                gaussian_weights=True,
                sigma=1.5,
                use_sample_covariance=False,
                data_range=1.0,
                channel_axis=-1,
            )
        )
    np.testing.assert_allclose(ours, [0.83795, 0.55630, 0.33788], atol=2e-5)
    np.testing.assert_allclose(skim, [0.83588, 0.55026, 0.32952], atol=2e-5)
