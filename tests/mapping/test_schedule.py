"""Position lr decay vs the numpy formula, and under vmap over Hyper."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.config import HyperConfig, stack_hypers
from igslam_jax.mapping.schedule import group_lrs, lr_at


def _np_lr(n, i, f, tau):
    t = np.clip(n / tau, 0, 1)
    return np.exp((1 - t) * np.log(i) + t * np.log(f))


def test_lr_matches_numpy():
    h = HyperConfig().to_hyper()
    steps = np.array([0, 1, 10, 750, 2999, 3000, 5000])
    got = jax.jit(jax.vmap(lambda s: lr_at(s, h)))(jnp.asarray(steps))
    np.testing.assert_allclose(got, _np_lr(steps, 9.6e-4, 9.6e-6, 3000.0), rtol=1e-5)
    np.testing.assert_allclose(
        float(lr_at(750, HyperConfig().to_hyper(lr_means_init=1.6e-4, lr_means_final=1.6e-6))),
        5.06e-5,
        rtol=1e-3,
    )


def test_lr_vmapped_over_hyper():
    base = HyperConfig()
    cases = [(1.6e-6, 1.6e-6), (5e-5, 5e-5), (1.6e-4, 1.6e-4), (1.6e-4, 1.6e-6)]
    hs = stack_hypers([base.to_hyper(lr_means_init=a, lr_means_final=b) for a, b in cases])
    steps = jnp.array([0, 100, 1500, 4000])
    got = jax.jit(jax.vmap(lambda h: jax.vmap(lambda s: lr_at(s, h))(steps)))(hs)
    ref = np.stack([_np_lr(np.asarray(steps), a, b, 3000.0) for a, b in cases])
    np.testing.assert_allclose(got, ref, rtol=1e-5)
    lrs = jax.vmap(lambda h: group_lrs(5, h))(hs)
    np.testing.assert_allclose(lrs["log_scales"], np.full(4, base.lr_scales), rtol=1e-6)
    assert dataclasses.is_dataclass(hs)
