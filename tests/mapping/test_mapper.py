"""Mapper: static shapes / one compile, FIFO window, densify+prune rules, occlusion prune,
and a vmapped batch of Hyper equal to separate runs."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.config import HyperConfig, MappingConfig, stack_hypers
from igslam_jax.evaluation import evaluate_map
from igslam_jax.mapping import gaussians as gs
from igslam_jax.mapping.mapper import (
    _densify_and_prune,
    init_mapper,
    map_keyframe,
    occlusion_prune,
)
from igslam_jax.mapping.render import render
from igslam_jax.mapping.sequence import keyframe_data, map_sequence, map_sequence_batched

H, W = 24, 32
K = np.array([28.0, 28.0, 15.5, 11.5], np.float32)
CFG = MappingConfig(
    g_max=1024,
    k_tile=64,
    window_size=2,
    random_views=1,
    iters_per_level=2,
    pyramid_scales=(0.8, 1.0),
    theta_base=8.0,
    mask_kernel=8,
    densify_every=3,
    densify_offset=1,
    post_process_iters=3,
)


def _scene(n_kf=4):
    """GT keyframes rendered from a random Gaussian slab (depth = normalised render depth)."""
    rng = np.random.default_rng(0)
    n = 400
    g = gs.empty_gaussians(n)
    pts = np.stack([rng.uniform(-2, 2, n), rng.uniform(-1.5, 1.5, n), 4 + 0.2 * rng.normal(size=n)])
    g = dataclasses.replace(
        g,
        means=jnp.asarray(pts.T, jnp.float32),
        log_scales=jnp.full((n, 3), np.log(0.15), jnp.float32),
        logit_opacities=jnp.full((n,), 4.0),
        colors=jnp.asarray(rng.uniform(0.1, 1, size=(n, 3)), jnp.float32),
        valid=jnp.ones(n, bool),
    )
    vms = np.stack([np.eye(4, dtype=np.float32)] * n_kf)
    vms[:, 0, 3] = 0.2 * np.arange(n_kf)
    outs = [render(g, jnp.asarray(v), jnp.asarray(K), width=W, height=H) for v in vms]
    imgs = np.stack([np.asarray(o.colors) for o in outs])
    deps = np.stack([np.asarray(o.depths) / np.maximum(np.asarray(o.alphas), 1e-3) for o in outs])
    deps[0, :2, :2] = np.nan  # bad depth must stay harmless
    deps[min(1, n_kf - 1), 3, :] = np.inf
    return keyframe_data(imgs, deps, vms, K, kf_max=n_kf + 2)


def test_cycles_keep_shapes_compile_once_and_fifo():
    kfs = _scene()
    traces = []

    def cycle(s, k, i, h):
        traces.append(1)
        return map_keyframe(s, k, i, h, cfg=CFG)

    f = jax.jit(cycle)
    hyper = HyperConfig().to_hyper()
    state = init_mapper(CFG, kfs.valid.shape[0], jax.random.PRNGKey(0))
    shapes = jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), state)
    counts = []
    for slot in range(4):
        state, m = f(state, kfs, jnp.int32(slot), hyper)
        counts.append(int(m["num_gaussians"]))
        assert jax.tree_util.tree_map(lambda x: (x.shape, x.dtype), state) == shapes
    assert len(traces) == 1
    assert int(state.step) == 4 * (2 * 2 + 1)
    np.testing.assert_array_equal(state.window, [2, 3])
    assert bool(state.window_valid.all())
    np.testing.assert_array_equal(state.mapped, [1, 1, 1, 1, 0, 0])
    assert counts[0] > 0 and counts[-1] > counts[0]
    g = state.gaussians
    for x in jax.tree_util.tree_leaves(state):
        if jnp.issubdtype(x.dtype, jnp.floating):
            assert bool(jnp.all(jnp.isfinite(x)))
    assert set(np.asarray(g.kf_id)[np.asarray(g.valid)]) <= {0, 1, 2, 3}
    # free slots hold the inert filler
    free = ~np.asarray(g.valid)
    np.testing.assert_array_equal(np.asarray(g.logit_opacities)[free], gs.FILLER_LOGIT)


def _state_with(means, log_scales, logits, kf_id):
    n = len(means)
    st = init_mapper(CFG, 6, jax.random.PRNGKey(0))
    cand = dataclasses.replace(
        gs.empty_gaussians(n),
        means=jnp.asarray(means, jnp.float32),
        log_scales=jnp.asarray(log_scales, jnp.float32),
        logit_opacities=jnp.asarray(logits, jnp.float32),
        colors=jnp.full((n, 3), 0.5),
        valid=jnp.ones(n, bool),
        kf_id=jnp.asarray(kf_id, jnp.int32),
    )
    g, _, _ = gs.insert(st.gaussians, cand)
    return dataclasses.replace(st, gaussians=g)


def test_densify_and_prune_rules():
    # slot: 0 clone (small, high grad), 1 split (big, high grad), 2 low grad kept,
    # 3 low opacity pruned, 4 too big pruned (and split first: its children are pruned too)
    s_small, s_big = np.log(0.01), np.log(0.2)
    ls = np.array([[s_small] * 3, [s_big] * 3, [s_small] * 3, [s_small] * 3, [np.log(1.5)] * 3])
    st = _state_with(np.zeros((5, 3)), ls, [2.0, 2.0, 2.0, -4.0, 2.0], [0] * 5)
    grad = np.zeros(CFG.g_max, np.float32)
    grad[[0, 1, 4]] = 1e-3
    st = dataclasses.replace(
        st, grad_accum=jnp.asarray(grad), denom=jnp.ones(CFG.g_max, jnp.float32)
    )
    out = _densify_and_prune(st, CFG, jax.random.PRNGKey(3))
    g = out.gaussians
    v = np.asarray(g.valid)
    scales = np.exp(np.asarray(g.log_scales))[v].max(1)
    # survivors: 0, its clone, 2, split children of 1 (2); 3 (opacity) and 4's family (size) gone
    assert v.sum() == 5
    np.testing.assert_allclose(
        np.sort(scales), np.sort([0.01, 0.01, 0.01, 0.2 / 1.6, 0.2 / 1.6]), rtol=1e-5
    )
    assert not v[3]
    assert float(out.grad_accum.sum()) == 0 and float(out.denom.sum()) == 0


def test_occlusion_prune_removes_unseen_new_gaussians_only():
    kfs = _scene()
    # in front of the cameras (seen) / behind them (unseen); kf_id 2, 3 are "new" (>= oldest
    # window slot 2), kf_id 0 is old
    means = [[0, 0, 4], [0, 0, -4], [0, 0, -4], [0.3, 0, 4]]
    ls = np.full((4, 3), np.log(0.2))
    st = _state_with(means, ls, [3.0] * 4, [2, 3, 0, 3])
    st = dataclasses.replace(st, window=jnp.array([2, 3]), window_valid=jnp.array([True, True]))
    out = jax.jit(occlusion_prune, static_argnums=2)(st, kfs, CFG)
    np.testing.assert_array_equal(np.asarray(out.gaussians.valid)[:4], [True, False, True, True])
    assert int(out.step) == int(st.step) + 1
    # window not full: nothing removed
    st2 = dataclasses.replace(st, window_valid=jnp.array([False, True]))
    out2 = occlusion_prune(st2, kfs, CFG)
    np.testing.assert_array_equal(np.asarray(out2.gaussians.valid)[:4], [True] * 4)


def test_vmapped_schedules_equal_separate_runs():
    """Same numbers per schedule (1e-4 relative) from one vmapped run and separate runs.

    Quaternions are left out of the parameter comparison: isotropic Gaussians have an exactly
    zero rotation gradient, so what reaches Adam is float round-off, which eps = 1e-15 turns into
    +-lr steps whose signs depend on the summation order (vmapped or not); they do not change
    any render of an isotropic Gaussian, which the PSNR / depth comparison checks. The same
    amplification reaches a near-zero-gradient element of the other fields now and then (one
    log-scale axis of 3072 entries off by 7e-4 relative, measured), so those match to 1e-4 on
    all but 0.1 % of the elements and to 1e-2 everywhere.
    """
    cfg = dataclasses.replace(CFG, pyramid_scales=(1.0,))  # one render shape instead of two
    kfs = _scene(n_kf=3)
    base = HyperConfig()
    cases = [(9.6e-4, 9.6e-4), (9.6e-4, 9.6e-6)]
    hs = [base.to_hyper(lr_means_init=a, lr_means_final=b, lr_tau=6.0) for a, b in cases]
    key = jax.random.PRNGKey(1)
    bm, bp = map_sequence_batched(cfg, stack_hypers(hs), kfs, key)
    imgs, deps = np.asarray(kfs.images[:3]), np.asarray(kfs.depths[:3])
    deps = np.where(np.isfinite(deps), deps, 0.0)
    vms = np.asarray(kfs.viewmats[:3])
    for i, h in enumerate(hs):
        m, p = map_sequence(cfg, h, kfs, key)
        for batched, single in ((bm, m), (bp, p)):
            sb = jax.tree_util.tree_map(lambda x, i=i: x[i], batched)
            np.testing.assert_array_equal(sb.gaussians.valid, single.gaussians.valid)
            for f in ("means", "log_scales", "logit_opacities", "colors"):
                a = np.asarray(getattr(sb.gaussians, f))
                b = np.asarray(getattr(single.gaussians, f))
                off = ~np.isclose(a, b, rtol=1e-4, atol=1e-4 * np.abs(b).max())
                assert off.mean() <= 1e-3, (f, off.sum(), np.abs(a - b).max())
                np.testing.assert_allclose(a, b, rtol=1e-2, atol=1e-2 * np.abs(b).max())
            ea = evaluate_map(sb.gaussians, imgs, deps, vms, K, cfg)
            eb = evaluate_map(single.gaussians, imgs, deps, vms, K, cfg)
            for k in ("psnr", "depth_l1_cm"):
                np.testing.assert_allclose(ea[k], eb[k], rtol=1e-4)
    # the two schedules really differ
    assert not np.allclose(bp.gaussians.means[0], bp.gaussians.means[1])
