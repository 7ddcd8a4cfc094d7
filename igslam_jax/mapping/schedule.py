"""Position learning-rate decay (the paper's log-linear decay; docs/design.md, "Where we depart").

lr(n) = exp((1 - t) ln lr_i + t ln lr_f), t = clip(n / tau, 0, 1). A pure function of traced
`Hyper` leaves with no Python branching on their values, so `jax.vmap` over a batch of `Hyper`
runs several schedules (a constant one is lr_i = lr_f) in one compiled program.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from igslam_jax.config import Hyper


def lr_at(step: jax.Array, hyper: Hyper) -> jax.Array:
    """Position learning rate at global iteration `step` (() int or float, traced ok)."""
    t = jnp.clip(jnp.asarray(step, jnp.float32) / hyper.lr_tau, 0.0, 1.0)
    return jnp.exp((1.0 - t) * jnp.log(hyper.lr_means_init) + t * jnp.log(hyper.lr_means_final))


def group_lrs(step: jax.Array, hyper: Hyper) -> dict[str, jax.Array]:
    """Per-group learning rates at `step`: the means decay, the other groups are constant."""
    return {
        "means": lr_at(step, hyper),
        "log_scales": hyper.lr_scales,
        "quats": hyper.lr_quats,
        "logit_opacities": hyper.lr_opacities,
        "colors": hyper.lr_colors,
    }
