"""Post-processing ("colour refinement"): the paper's beta final iterations over all keyframes.

beta iterations; each draws one valid keyframe uniformly at random, renders it at full
resolution with the mapping loss (colour + weighted depth), and takes one Adam step. No
densification, pruning, opacity reset or extra views. The position lr of step k (1-based) is
lr(tau - span + k - 1) with span = 2000 (the official code replays the last 2000 steps of the
schedule whatever beta is; with tau = 3000 it jumps back to 2.07e-4 and decays to the floor);
the other groups stay constant. The Adam moments continue from mapping.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from igslam_jax.config import Hyper, MappingConfig
from igslam_jax.mapping.mapper import KeyframeData, MapperState, views_at, views_loss
from igslam_jax.mapping.optimizer import adam_step, params_of
from igslam_jax.mapping.schedule import group_lrs

SCHEDULE_SPAN = 2000


def postprocess(
    state: MapperState,
    kfs: KeyframeData,
    hyper: Hyper,
    *,
    cfg: MappingConfig,
    iters: int | jax.Array,
    span: int = SCHEDULE_SPAN,
    first: int | jax.Array = 0,
) -> MapperState:
    """Run refinement iterations `first` .. `iters` - 1 (0-based; static or traced () int32)
    on random single keyframes of `kfs`. Running 0..a then a..b gives the result of 0..b (the
    PRNG key and the step count travel in the state): callers split a long refinement into
    pieces to show progress."""
    h, w = kfs.shape
    g_max = state.gaussians.capacity
    start = hyper.lr_tau - span  # traced: the schedule position of step k is start + k - 1

    def body(k, s):
        key, sub = jax.random.split(s.key)
        logits = jnp.where(kfs.valid, 0.0, -jnp.inf)
        i = jax.random.categorical(sub, logits)
        img, dep, var = views_at(kfs, i[None], h, w)
        views = (kfs.viewmats[i][None], img, dep, var, jnp.ones((1,), bool))
        g = s.gaussians
        grads = jax.grad(
            lambda p: views_loss(
                p, jnp.zeros((1, g_max, 2), jnp.float32), g, views, kfs.intrinsics, hyper, cfg, h, w
            )[0]
        )(params_of(g))
        new_g, opt = adam_step(g, grads, s.opt, group_lrs(start + k, hyper))
        return dataclasses.replace(s, gaussians=new_g, opt=opt, key=key)

    return lax.fori_loop(first, iters, body, state)
