"""The differentiation demo (experiments/grad_through_pipeline.py) on its tiny setting in
float64: gradients of a final rendering loss w.r.t. the decay hyperparameters (through unrolled
mapping iterations) and w.r.t. the flow targets (through dense BA) match central finite
differences."""

from __future__ import annotations

import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as onp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))
import grad_through_pipeline as demo  # noqa: E402


def test_decay_gradient_matches_finite_differences(x64):
    g, fd = demo.check_decay(jnp.float64, iters=2, rel_step=1e-5)
    assert onp.all(onp.abs(g) > 0)
    onp.testing.assert_allclose(g, fd, rtol=1e-4, atol=1e-4 * onp.max(onp.abs(fd)))


def test_ba_target_gradient_matches_finite_differences(x64):
    ad, fd, norm = demo.check_ba(jnp.float64, rel_step=1e-6)
    assert norm > 0
    onp.testing.assert_allclose(ad, fd, rtol=1e-5, atol=1e-6 * onp.max(onp.abs(fd)))
