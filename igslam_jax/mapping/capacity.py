"""Capacity buckets: the Gaussian buffer grows with the map instead of holding g_max slots.

Projection, the depth sort, the pair buffer (`binning.default_max_pairs`), the per-view
gradient buffers and Adam work on every slot of the buffer, so a mapping cycle costs what the
capacity holds, not what is alive. The buffer therefore starts with min(g_start, g_max) slots
(`mapper.init_mapper`) and, between cycles, the host grows it (`fit_mapper`) to the smallest
bucket g_start * 2**k (the last one is g_max) that holds what the next cycle can add. Shapes
change only there: at most log2(g_max / g_start) + 1 compilations of the cycle per run, none
inside a bucket. Buckets never shrink.

What one cycle can add: its insertions, at most the candidate batches of its pyramid levels
(sum of M_L = ceil(h_L w_L / theta_L)); and, when a densification tick (counter mod
densify_every == densify_offset) falls inside it, at most one copy or child per Gaussian. So the
next cycle needs live + M slots, or 2 (live + M) with a densification. No bucket then drops a
Gaussian that a buffer of g_max keeps, and the map equals the fixed-capacity one
(`gaussians.grow`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as onp

from igslam_jax.config import MappingConfig
from igslam_jax.mapping import gaussians as gs
from igslam_jax.mapping.init import num_candidates
from igslam_jax.mapping.mapper import MapperState, level_theta
from igslam_jax.mapping.optimizer import adam_grow
from igslam_jax.mapping.pyramid import level_size


def insert_bound(cfg: MappingConfig, height: int, width: int) -> int:
    """Most Gaussians one cycle inserts into a map of working size height x width."""
    sizes = (level_size(height, width, s) for s in cfg.pyramid_scales)
    return sum(num_candidates(h, w, level_theta(cfg, i)) for i, (h, w) in enumerate(sizes))


def slots_needed(cfg: MappingConfig, live: int, step: int, height: int, width: int) -> int:
    """Slots the next cycle may fill, from `live` Gaussians at global counter `step`."""
    need = live + insert_bound(cfg, height, width)
    ticks = range(step + 1, step + len(cfg.pyramid_scales) * cfg.iters_per_level + 2)
    if any(t % cfg.densify_every == cfg.densify_offset for t in ticks):
        need *= 2
    return need


def bucket(cfg: MappingConfig, slots: int) -> int:
    """The smallest capacity bucket holding `slots` (g_max when none does)."""
    cap = min(cfg.g_start, cfg.g_max)
    while cap < min(slots, cfg.g_max):
        cap = min(2 * cap, cfg.g_max)
    return cap


def grow_mapper(state: MapperState, capacity: int) -> MapperState:
    """`state` with its per-Gaussian arrays grown to `capacity` free, zero-moment slots."""

    def pad(x):
        return jnp.concatenate([x, jnp.zeros((capacity - x.shape[0],), x.dtype)])

    return dataclasses.replace(
        state,
        gaussians=gs.grow(state.gaussians, capacity),
        opt=adam_grow(state.opt, capacity),
        grad_accum=pad(state.grad_accum),
        denom=pad(state.denom),
    )


def fit_mapper(state: MapperState, cfg: MappingConfig, height: int, width: int) -> MapperState:
    """Host side, between cycles: `state` grown to the bucket its next cycle needs (the same
    state when it already fits). A batched state (leading `Hyper` axis) grows as one, to the
    bucket of its largest member. A buffer already at g_max is returned without reading the
    device (the call runs before every step)."""
    if state.gaussians.valid.shape[-1] >= cfg.g_max:
        return state
    valid = onp.asarray(state.gaussians.valid)
    live = int(valid.sum(-1).max())
    cap = bucket(cfg, slots_needed(cfg, live, int(onp.max(state.step)), height, width))
    if cap <= valid.shape[-1]:
        return state
    grow = functools.partial(grow_mapper, capacity=cap)
    return (jax.vmap(grow) if valid.ndim == 2 else grow)(state)
