"""Masked Adam vs optax.adam on valid slots; masking; moment reset on slot reuse."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from igslam_jax.mapping.gaussians import TRAINABLE, empty_gaussians
from igslam_jax.mapping.optimizer import adam_init, adam_reset, adam_step, params_of

LRS = {"means": 1e-2, "log_scales": 3e-2, "quats": 1e-3, "logit_opacities": 5e-2, "colors": 7e-3}


def _buf(g, valid, seed=0):
    rng = np.random.default_rng(seed)
    e = empty_gaussians(g)
    return dataclasses.replace(
        e,
        means=jnp.asarray(rng.normal(size=(g, 3)), jnp.float32),
        colors=jnp.asarray(rng.uniform(size=(g, 3)), jnp.float32),
        logit_opacities=jnp.asarray(rng.normal(size=g), jnp.float32),
        valid=jnp.asarray(valid),
    )


def _grads(g, seed):
    rng = np.random.default_rng(seed)
    b = empty_gaussians(g)
    return {k: jnp.asarray(rng.normal(size=getattr(b, k).shape), jnp.float32) for k in TRAINABLE}


def _optax_run(params, grads_seq):
    tx = optax.multi_transform(
        {k: optax.adam(LRS[k], b1=0.9, b2=0.999, eps=1e-15) for k in TRAINABLE},
        {k: k for k in TRAINABLE},
    )
    st = tx.init(params)
    for gr in grads_seq:
        up, st = tx.update(gr, st, params)
        params = optax.apply_updates(params, up)
    return params


def test_matches_optax_on_valid_and_freezes_invalid():
    g = 16
    valid = np.arange(g) % 3 != 0
    buf = _buf(g, valid)
    grads_seq = [_grads(g, s) for s in range(5)]
    state = adam_init(buf)
    lrs = {k: jnp.asarray(v) for k, v in LRS.items()}
    step = jax.jit(adam_step)
    b = buf
    for gr in grads_seq:
        b, state = step(b, gr, state, lrs)
    ref = _optax_run(params_of(buf), grads_seq)
    for k in TRAINABLE:
        got, exp, orig = (np.asarray(x[k]) for x in (params_of(b), ref, params_of(buf)))
        np.testing.assert_allclose(got[valid], exp[valid], rtol=1e-5, atol=1e-7)
        np.testing.assert_array_equal(got[~valid], orig[~valid])
        np.testing.assert_array_equal(np.asarray(state.mu[k])[~valid], 0.0)


def test_reset_slot_restarts_like_fresh_adam():
    g = 6
    buf = _buf(g, np.ones(g, bool))
    lrs = {k: jnp.asarray(v) for k, v in LRS.items()}
    state = adam_init(buf)
    b = buf
    for s in range(4):
        b, state = adam_step(b, _grads(g, s), state, lrs)
    reuse = jnp.zeros(g, bool).at[2].set(True)
    state = adam_reset(state, reuse)
    start = params_of(b)
    later = [_grads(g, 10 + s) for s in range(3)]
    for gr in later:
        b, state = adam_step(b, gr, state, lrs)
    fresh = _optax_run(start, later)
    for k in TRAINABLE:
        np.testing.assert_allclose(
            np.asarray(params_of(b)[k])[2], np.asarray(fresh[k])[2], rtol=1e-5, atol=1e-7
        )
        # a slot that was not reset differs from a fresh restart
        assert not np.allclose(np.asarray(params_of(b)[k])[1], np.asarray(fresh[k])[1])
