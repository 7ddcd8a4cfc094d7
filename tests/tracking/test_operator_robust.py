"""Robust reweighting of operator weights (`operator.robust_weight`) against a numpy formula."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as onp

from igslam_jax.tracking import operator


def _reference(delta: onp.ndarray, weight: onp.ndarray, k: float) -> onp.ndarray:
    out = onp.zeros(delta.shape[:3] + (1,))
    for e in range(delta.shape[0]):
        norm = onp.hypot(delta[e, ..., 0], delta[e, ..., 1])
        used = weight[e, ..., 0] > 0
        med = onp.median(norm[used]) if used.any() else operator.ROBUST_FLOOR
        c = k * max(med, operator.ROBUST_FLOOR)
        out[e, ..., 0] = 1.0 / (1.0 + (norm / c) ** 2)
    return out


def test_robust_weight_matches_numpy_and_is_scale_free():
    rng = onp.random.default_rng(0)
    delta = rng.normal(0.0, 0.05, (3, 5, 6, 2))
    delta[0, 1, 2] = [2.0, -1.0]  # an outlier
    weight = rng.uniform(0.0, 1.0, (3, 5, 6, 2))
    weight[1, :2] = 0.0  # unused pixels do not enter the median
    weight[2] = 0.0  # no used pixel: the floor
    got = onp.asarray(operator.robust_weight(jnp.asarray(delta), jnp.asarray(weight), 3.0))
    onp.testing.assert_allclose(got, _reference(delta, weight, 3.0), rtol=1e-5, atol=1e-7)
    assert got[0, 1, 2, 0] < 0.01 < onp.median(got[0])  # the outlier is singled out
    # the same pattern at 10x the size gets the same factors (median-relative scale)
    big = onp.asarray(
        operator.robust_weight(jnp.asarray(10 * delta[:2]), jnp.asarray(weight[:2]), 3.0)
    )
    onp.testing.assert_allclose(big, got[:2], rtol=1e-5)
