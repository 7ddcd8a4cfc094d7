"""`binning.stable_argsort` (single-operand sorts) against the argsort it replaces and numpy's."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from igslam_jax.mapping.binning import stable_argsort


@pytest.mark.parametrize("g", [1000, 50_000, 70_000])  # packed int32, packed uint32, fallback
def test_stable_argsort_matches_argsort(g):
    rng = np.random.default_rng(g)
    x = rng.uniform(-3.0, 5.0, g).astype(np.float32)
    x[rng.random(g) < 0.3] = np.inf  # culled depths
    x[: g // 10] = x[g // 10 : 2 * (g // 10)]  # exact ties
    special = [np.nan, -np.inf, 0.0, -0.0, 0.0, -0.0, np.nan, 1e-45, -1e-45]
    x[rng.choice(g, len(special), replace=False)] = special
    got = np.asarray(jax.jit(stable_argsort)(x))
    # XLA:CPU flushes the denormals +-1e-45 to zero (equal keys): exactly jnp.argsort's order
    np.testing.assert_array_equal(got, np.asarray(jax.jit(jnp.argsort)(x)))
    x[np.abs(x) < 1e-30] = 0.0
    np.testing.assert_array_equal(
        np.asarray(jax.jit(stable_argsort)(x)), np.argsort(x, kind="stable")
    )


def test_stable_argsort_float64_keeps_full_precision(x64):
    x = jnp.asarray([1.0 + 1e-12, 1.0, 1.0 + 2e-12, 1.0])  # equal once rounded to float32
    np.testing.assert_array_equal(np.asarray(stable_argsort(x)), [1, 3, 0, 2])
