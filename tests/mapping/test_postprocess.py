"""Post-processing: lowers the mapping loss, draws only valid keyframes, replays the schedule."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
from test_mapper import CFG, H, K, W, _scene

from igslam_jax.config import HyperConfig
from igslam_jax.mapping import gaussians as gs
from igslam_jax.mapping.losses import mapping_loss
from igslam_jax.mapping.mapper import init_mapper
from igslam_jax.mapping.optimizer import adam_init
from igslam_jax.mapping.postprocess import postprocess
from igslam_jax.mapping.render import render
from igslam_jax.mapping.sequence import keyframe_data


def _total_loss(g, kfs, n):
    out = 0.0
    for i in range(n):
        r = render(g, kfs.viewmats[i], kfs.intrinsics, width=W, height=H, k_tile=CFG.k_tile)
        out += float(
            mapping_loss(r.colors, r.depths, kfs.images[i], kfs.depths[i], kfs.variances[i], 0.5)
        )
    return out


def _gaussians(x: np.ndarray, y: np.ndarray, scale: float) -> gs.GaussianBuffer:
    """A CFG.g_max buffer holding n = len(x) grey isotropic Gaussians at (x, y, 4) ((n,) each)."""
    n = len(x)
    g = dataclasses.replace(
        gs.empty_gaussians(CFG.g_max),
        means=jnp.zeros((CFG.g_max, 3))
        .at[:n]
        .set(jnp.asarray(np.stack([x, y, np.full(n, 4.0)], 1), jnp.float32)),
        log_scales=jnp.full((CFG.g_max, 3), np.log(scale)),
        logit_opacities=jnp.zeros(CFG.g_max),
        colors=jnp.full((CFG.g_max, 3), 0.5),
        valid=jnp.arange(CFG.g_max) < n,
    )
    return gs.prune(g, ~g.valid)


def test_postprocess_lowers_loss_and_ignores_invalid_slots():
    kfs = _scene(n_kf=2)
    # garbage in the invalid slots must never be drawn
    kfs = dataclasses.replace(kfs, images=kfs.images.at[2:].set(jnp.nan))
    rng = np.random.default_rng(0)
    n = 300
    g = _gaussians(rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), scale=0.15)
    st = dataclasses.replace(
        init_mapper(CFG, 4, jax.random.PRNGKey(0)), gaussians=g, opt=adam_init(g)
    )
    hyper = HyperConfig().to_hyper()
    before = _total_loss(g, kfs, 2)
    out = jax.jit(lambda s: postprocess(s, kfs, hyper, cfg=CFG, iters=30))(st)
    after = _total_loss(out.gaussians, kfs, 2)
    assert after < 0.8 * before
    for x in jax.tree_util.tree_leaves(out.gaussians):
        if jnp.issubdtype(x.dtype, jnp.floating):
            assert bool(jnp.all(jnp.isfinite(x)))
    assert int(out.opt.count[0]) == 30 and int(out.opt.count[n]) == 0

    # in pieces (what `slam.finish` does for its progress bar): 0..12 then 12..30, traced bounds
    piece = jax.jit(lambda s, a, b: postprocess(s, kfs, hyper, cfg=CFG, iters=b, first=a))
    split = piece(piece(st, jnp.int32(0), jnp.int32(12)), jnp.int32(12), jnp.int32(30))
    np.testing.assert_allclose(split.gaussians.means, out.gaussians.means, rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(split.key, out.key)


def test_position_lr_replays_the_last_span_of_the_schedule():
    """With colour/opacity/scale/quat lrs at 0 a first Adam step moves each mean by ~lr."""
    kfs = _scene(n_kf=1)
    kfs = keyframe_data(
        np.asarray(kfs.images[:1]), np.asarray(kfs.depths[:1]), np.asarray(kfs.viewmats[:1]), K
    )
    n = 50
    rng = np.random.default_rng(1)
    g = _gaussians(rng.uniform(-1, 1, n), rng.uniform(-1, 1, n), scale=0.3)
    st = dataclasses.replace(
        init_mapper(CFG, 1, jax.random.PRNGKey(0)), gaussians=g, opt=adam_init(g)
    )
    tau, span = 30.0, 20
    hyper = HyperConfig().to_hyper(
        lr_means_init=1e-2,
        lr_means_final=1e-4,
        lr_tau=tau,
        lr_colors=0.0,
        lr_opacities=0.0,
        lr_scales=0.0,
        lr_quats=0.0,
    )
    out = postprocess(st, kfs, hyper, cfg=CFG, iters=1, span=span)
    step = np.abs(np.asarray(out.gaussians.means - g.means))[:n]
    t = (tau - span) / tau
    lr = np.exp((1 - t) * np.log(1e-2) + t * np.log(1e-4))
    moved = step[step > 0]
    # Adam's first step is lr * sign(g) per coordinate (|m_hat / sqrt(v_hat)| = 1)
    np.testing.assert_allclose(moved, lr, rtol=1e-3)
