"""Masked Adam over the Gaussian buffer with per-group learning rates (the official groups).

A hand-rolled Adam (optax's update rule: b1 0.9, b2 0.999, eps 1e-15 as the official code) so
that (a) learning rates come per group from traced `Hyper` leaves (vmappable, no Python branching
on values), (b) updates are masked by `valid` (free slots never move and keep zero moments), and
(c) moments of (re)allocated slots are reset. Each slot keeps its own step count, so a reset slot
restarts Adam exactly like a fresh optimiser (torch keeps one count per tensor; with rebuilt
rows that only changes the bias correction of the first few steps of new Gaussians).
Like torch, every valid slot is stepped every iteration (zero-gradient ones still move by
momentum).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from igslam_jax.mapping.gaussians import TRAINABLE, GaussianBuffer

B1, B2, EPS = 0.9, 0.999, 1e-15


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AdamState:
    """First/second moments per trainable field (shapes as the GaussianBuffer fields)."""

    mu: dict  # field name -> (G_MAX, ...) first moment
    nu: dict  # field name -> (G_MAX, ...) second moment
    count: jax.Array  # (G_MAX,) int32 steps taken by each slot since its last reset


def params_of(g: GaussianBuffer) -> dict[str, jax.Array]:
    """The trainable fields of a buffer as a dict (the optimiser's parameter tree)."""
    return {k: getattr(g, k) for k in TRAINABLE}


def with_params(g: GaussianBuffer, params: dict[str, jax.Array]) -> GaussianBuffer:
    return dataclasses.replace(g, **params)


def adam_init(g: GaussianBuffer) -> AdamState:
    def zeros():
        return {k: jnp.zeros_like(v) for k, v in params_of(g).items()}

    return AdamState(mu=zeros(), nu=zeros(), count=jnp.zeros((g.capacity,), jnp.int32))


def adam_grow(state: AdamState, capacity: int) -> AdamState:
    """Zero moments and counts appended for the slots `gaussians.grow` adds (static capacity)."""

    def pad(x):
        return jnp.concatenate([x, jnp.zeros((capacity - x.shape[0],) + x.shape[1:], x.dtype)])

    return jax.tree_util.tree_map(pad, state)


def _bcast(mask: jax.Array, x: jax.Array) -> jax.Array:
    return mask.reshape(mask.shape + (1,) * (x.ndim - 1))


def adam_reset(state: AdamState, slots: jax.Array) -> AdamState:
    """Zero moments and step counts of `slots` (G_MAX,) bool (freshly (re)allocated)."""

    def z(x):
        return jnp.where(_bcast(slots, x), 0.0, x)

    return AdamState(
        mu={k: z(v) for k, v in state.mu.items()},
        nu={k: z(v) for k, v in state.nu.items()},
        count=jnp.where(slots, 0, state.count),
    )


def adam_step(
    g: GaussianBuffer, grads: dict[str, jax.Array], state: AdamState, lrs: dict[str, jax.Array]
) -> tuple[GaussianBuffer, AdamState]:
    """One masked Adam step.

    Args:
      g: buffer; only `g.valid` slots are updated.
      grads: field name -> gradient, shaped as the field.
      state: moments.
      lrs: field name -> () learning rate (traced).
    """
    valid = g.valid
    count = jnp.where(valid, state.count + 1, state.count)
    c = jnp.maximum(count, 1).astype(jnp.float32)
    bc1, bc2 = 1.0 - B1**c, 1.0 - B2**c
    params, mu, nu = {}, {}, {}
    for k in TRAINABLE:
        p, gr, v = getattr(g, k), grads[k], _bcast(valid, getattr(g, k))
        gr = jnp.where(v, gr, 0.0)
        m1 = jnp.where(v, B1 * state.mu[k] + (1 - B1) * gr, state.mu[k])
        m2 = jnp.where(v, B2 * state.nu[k] + (1 - B2) * gr * gr, state.nu[k])
        step = (m1 / _bcast(bc1, p)) / (jnp.sqrt(m2 / _bcast(bc2, p)) + EPS)
        params[k] = jnp.where(v, p - lrs[k] * step, p)
        mu[k], nu[k] = m1, m2
    return with_params(g, params), AdamState(mu=mu, nu=nu, count=count)
