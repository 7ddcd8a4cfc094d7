"""Umeyama alignment: exact recovery, SE(3) mode, agreement with evo, degenerate input."""

from __future__ import annotations

import numpy as np
import pytest
from evo.core.geometry import umeyama_alignment
from scipy.spatial.transform import Rotation

from igslam_jax.geometry.align import apply_alignment, umeyama


def _points(seed: int, n: int = 50) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(n, 3)) * [2.0, 1.0, 0.5]


def test_recovers_injected_sim3_exactly():
    src = _points(0)
    R = Rotation.random(random_state=1).as_matrix()
    s, t = 2.7, np.array([0.3, -4.0, 1.5])
    dst = s * src @ R.T + t
    s_hat, R_hat, t_hat = umeyama(src, dst, with_scale=True)
    # 1e-12: noise-free, float64.
    assert abs(s_hat - s) < 1e-12
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)
    np.testing.assert_allclose(apply_alignment(src, s_hat, R_hat, t_hat), dst, atol=1e-12)


def test_se3_mode_fixes_scale_to_one():
    src = _points(2)
    R = Rotation.random(random_state=3).as_matrix()
    t = np.array([1.0, 2.0, 3.0])
    s_hat, R_hat, t_hat = umeyama(src, src @ R.T + t, with_scale=False)
    assert s_hat == 1.0
    np.testing.assert_allclose(R_hat, R, atol=1e-12)
    np.testing.assert_allclose(t_hat, t, atol=1e-12)
    # With a scaled target, SE(3) mode still returns s = 1 and a proper rotation.
    s_hat, R_hat, _ = umeyama(src, 3.0 * src @ R.T + t, with_scale=False)
    assert s_hat == 1.0 and abs(np.linalg.det(R_hat) - 1.0) < 1e-12


@pytest.mark.parametrize("with_scale", [True, False])
def test_agrees_with_evo_on_noisy_data(with_scale):
    src = _points(4, 200)
    R = Rotation.random(random_state=5).as_matrix()
    dst = 0.6 * src @ R.T + [0.1, 0.2, -0.3]
    dst += np.random.default_rng(6).normal(scale=0.05, size=dst.shape)
    s, R_hat, t = umeyama(src, dst, with_scale)
    R_evo, t_evo, s_evo = umeyama_alignment(src.T, dst.T, with_scale)
    # 1e-10: two float64 implementations of the same closed form.
    assert abs(s - s_evo) < 1e-10
    np.testing.assert_allclose(R_hat, R_evo, atol=1e-10)
    np.testing.assert_allclose(t, t_evo, atol=1e-10)


def test_planar_points_and_reflection_case():
    """Coplanar points are fine; a mirrored target still gets a proper rotation (det +1)."""
    src = _points(7)
    src[:, 2] = 0.0
    s, R, t = umeyama(src, src * [1, 1, -1], with_scale=True)
    assert abs(np.linalg.det(R) - 1.0) < 1e-12
    R_evo, t_evo, s_evo = umeyama_alignment(src.T, (src * [1, 1, -1]).T, True)
    np.testing.assert_allclose(R, R_evo, atol=1e-10)
    dst = src @ Rotation.random(random_state=8).as_matrix().T
    _, R, t = umeyama(src, dst, with_scale=False)
    np.testing.assert_allclose(apply_alignment(src, 1.0, R, t), dst, atol=1e-12)


@pytest.mark.parametrize(
    "src, match",
    [
        (np.zeros((2, 3)), "at least 3"),
        (np.outer(np.arange(5.0), [1.0, 2.0, 3.0]) + 1.0, "collinear"),
        (np.ones((4, 3)), "collinear"),
        (np.full((4, 3), np.nan), "NaN"),
        (np.zeros((4, 2)), r"\(N, 3\)"),
    ],
)
def test_degenerate_input_raises(src, match):
    with pytest.raises(ValueError, match=match):
        umeyama(src, src.copy(), with_scale=True)


def test_shape_mismatch_raises():
    with pytest.raises(ValueError, match="differ"):
        umeyama(_points(9, 5), _points(9, 6), with_scale=False)
