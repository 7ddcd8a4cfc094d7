"""The IG-SLAM mapper: one mapping cycle per new keyframe, in the official code's order.

A cycle for keyframe slot `kf` (compiled once, reused for every keyframe):

1. Push `kf` into the FIFO window (the oldest entry drops out) and mark it mapped.
2. For each pyramid scale, coarse to fine (0.64 -> 0.8 -> 1.0):
   a. insert Gaussians from `kf` at that level (covariance mask, theta_L, 3-NN scale), reset the
      optimiser moments of the written slots and the densification statistics (MonoGS postfix);
   b. `iters_per_level` iterations on the global counter: render every valid window keyframe and
      up to `random_views` random mapped keyframes outside the window, all at the level's
      resolution with ONE compiled render per level (`lax.map` over the views: on XLA:CPU a
      vmapped render costs several times a single one even for one view), sum their losses,
      backpropagate; accumulate the densification
      statistic (per view, |dL/dmeans2d| in NDC units where visible); when counter mod
      densify_every == densify_offset densify (clone/split) + prune (opacity, world size) and
      skip the Adam step (the official code's rebuilt tensors have no gradients), otherwise one
      Adam step with the position lr of the previous counter value; when counter mod
      opacity_reset_every == 0 reset the opacity of Gaussians seen in none of the views to 0.4.
3. Occlusion prune pass (one more counter tick): render the window at full resolution; if the
   window is full, remove Gaussians created from a window keyframe (kf_id >= the oldest window
   slot) that no window keyframe touches.

Keyframes live in a fixed-capacity `KeyframeData` (KF_MAX slots with a valid mask); slots must be
filled in time order (kf_id comparisons use slot order). The first cycles run with a window that
is not yet full (its invalid entries are skipped); there is no separate bootstrap cycle.
Departures from the official code (documented choices): per-slot Adam step counts
(optimizer.py); the occlusion pass does not leak gradients into the next iteration; the random
views are rendered at the level's resolution, not at full resolution (one render shape per level).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from igslam_jax.config import Hyper, MappingConfig
from igslam_jax.mapping import gaussians as gs
from igslam_jax.mapping.init import (
    gaussians_from_depth,
    level_number,
    sampling_factor,
)
from igslam_jax.mapping.losses import mapping_loss
from igslam_jax.mapping.mask import covariance_mask
from igslam_jax.mapping.optimizer import (
    AdamState,
    adam_init,
    adam_reset,
    adam_step,
    params_of,
    with_params,
)
from igslam_jax.mapping.pyramid import level_intrinsics, level_size, resize_bilinear
from igslam_jax.mapping.render import render
from igslam_jax.mapping.schedule import group_lrs

RESET_OPACITY = 0.4


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class KeyframeData:
    """Mapping inputs per keyframe slot (full working resolution H x W)."""

    images: jax.Array  # (KF_MAX, H, W, 3) float32 RGB in [0, 1]
    depths: jax.Array  # (KF_MAX, H, W) depth (m); NaN / inf / <= 0 = missing
    variances: jax.Array  # (KF_MAX, H, W) depth variance Sigma_d
    viewmats: jax.Array  # (KF_MAX, 4, 4) world -> camera
    intrinsics: jax.Array  # (4,) fx fy cx cy at H x W
    valid: jax.Array  # (KF_MAX,) bool

    @property
    def shape(self) -> tuple[int, int]:
        return self.depths.shape[1], self.depths.shape[2]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MapperState:
    """Everything the mapper carries between cycles."""

    gaussians: gs.GaussianBuffer  # capacity G_MAX
    opt: AdamState
    step: jax.Array  # () int32 global iteration counter
    window: jax.Array  # (N_WIN,) int32 keyframe slots, oldest first
    window_valid: jax.Array  # (N_WIN,) bool
    mapped: jax.Array  # (KF_MAX,) bool keyframes that have been mapped
    grad_accum: jax.Array  # (G_MAX,) summed per-view NDC viewspace-gradient norms
    denom: jax.Array  # (G_MAX,) views in which each Gaussian was visible
    key: jax.Array  # PRNG key
    overflow_insert: jax.Array  # () int32 candidates dropped for lack of free slots (cumulative)
    overflow_densify: jax.Array  # () int32 clones/children dropped (cumulative)
    overflow_tile: jax.Array  # () int32 max tile overflow of any render so far


INSERT_MASKS = ("all", "uncovered")


def init_mapper(cfg: MappingConfig, kf_max: int, key: jax.Array) -> MapperState:
    """An empty map for `kf_max` keyframe slots, in the first capacity bucket min(g_start,
    g_max) (capacity.py grows it; `cfg` was checked by `config.validate` when it was loaded)."""
    g = gs.empty_gaussians(min(cfg.g_start, cfg.g_max))

    def zero():
        return jnp.zeros((), jnp.int32)

    return MapperState(
        gaussians=g,
        opt=adam_init(g),
        step=zero(),
        window=jnp.zeros((cfg.window_size,), jnp.int32),
        window_valid=jnp.zeros((cfg.window_size,), bool),
        mapped=jnp.zeros((kf_max,), bool),
        grad_accum=jnp.zeros((g.capacity,), jnp.float32),
        denom=jnp.zeros((g.capacity,), jnp.float32),
        key=key,
        overflow_insert=zero(),
        overflow_densify=zero(),
        overflow_tile=zero(),
    )


def _sanitize(depth: jax.Array, var: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Missing depth -> 0 (masked downstream); non-finite variance -> the largest finite one."""
    ok = jnp.isfinite(depth) & (depth > 0)
    vfin = jnp.isfinite(var)
    vmax = jnp.max(jnp.where(vfin, var, -jnp.inf))
    var = jnp.where(vfin, var, jnp.where(jnp.isfinite(vmax), vmax, 1.0))
    return jnp.where(ok, depth, 0.0), var


def views_at(kfs: KeyframeData, idx: jax.Array, height: int, width: int):
    """Images, depths, variances (V, h, w[, 3]) of keyframe slots `idx` (V,) at (h, w)."""

    def one(i):
        d, v = _sanitize(kfs.depths[i], kfs.variances[i])
        return (
            resize_bilinear(kfs.images[i], height, width),
            resize_bilinear(d, height, width),
            resize_bilinear(v, height, width),
        )

    return jax.vmap(one)(idx)


def _render_kw(cfg: MappingConfig, height: int, width: int) -> dict:
    return dict(
        width=width,
        height=height,
        near=cfg.near,
        k_tile=cfg.k_tile,
        tile=cfg.tile,
        backend=cfg.backend,
    )


def views_loss(
    params: dict,
    offsets: jax.Array,
    g: gs.GaussianBuffer,
    views: tuple,
    intrinsics: jax.Array,
    hyper: Hyper,
    cfg: MappingConfig,
    height: int,
    width: int,
):
    """Summed mapping loss of V views (one render compiled, mapped over the views); invalid
    views count 0.

    Args:
      params: trainable fields (see optimizer.params_of).
      offsets: (V, G_MAX, 2) zeros, differentiated for dLoss/dmeans2d per view.
      views: (viewmats (V, 4, 4), images (V, h, w, 3), depths (V, h, w), variances (V, h, w),
        ok (V,) bool).
      intrinsics: (4,) at (height, width).

    Returns:
      (loss (), (radii (V, G_MAX) int32, 0 for invalid views; overflow () int32 max over
      valid views)).
    """
    gg = with_params(g, params)
    kw = _render_kw(cfg, height, width)
    vms, imgs, deps, vars_, ok = views

    def one(args):
        vm, img, dep, var, off = args
        out = render(gg, vm, intrinsics, means2d_offset=off, **kw)
        loss = mapping_loss(
            out.colors,
            out.depths,
            img,
            dep,
            var,
            hyper.alpha,
            depth_weight=cfg.depth_weight,
            rgb_threshold=cfg.rgb_boundary_threshold,
        )
        return loss, out.radii, out.overflow

    loss, radii, ov = lax.map(one, (vms, imgs, deps, vars_, offsets))
    total = jnp.sum(jnp.where(ok, loss, 0.0))
    radii = jnp.where(ok[:, None], radii, 0)
    return total, (radii, jnp.max(jnp.where(ok, ov, 0)))


def _densify_and_prune(state: MapperState, cfg: MappingConfig, key: jax.Array) -> MapperState:
    g = state.gaussians
    grads = jnp.where(state.denom > 0, state.grad_accum / jnp.maximum(state.denom, 1.0), 0.0)
    high = g.valid & (grads >= cfg.densify_grad)
    big = jnp.max(jnp.exp(g.log_scales), axis=-1) > cfg.percent_dense * cfg.extent
    g, written, ov = gs.densify(g, high & ~big, high & big, key)
    opacity = jax.nn.sigmoid(g.logit_opacities)
    too_big = jnp.max(jnp.exp(g.log_scales), axis=-1) > cfg.size_prune * cfg.extent
    remove = g.valid & ((opacity < cfg.opacity_prune) | too_big)
    g = gs.prune(g, remove)
    zeros = jnp.zeros_like(state.grad_accum)
    return dataclasses.replace(
        state,
        gaussians=g,
        opt=adam_reset(state.opt, written | remove),
        grad_accum=zeros,
        denom=zeros,
        overflow_densify=state.overflow_densify + ov,
    )


def _iteration(
    state: MapperState,
    kfs: KeyframeData,
    hyper: Hyper,
    cfg: MappingConfig,
    height: int,
    width: int,
) -> MapperState:
    """One mapping iteration at level size (height, width): window + random views, one render."""
    step = state.step + 1
    key, k_rand, k_split = jax.random.split(state.key, 3)
    g = state.gaussians

    # random views: up to R distinct mapped keyframes outside the window
    in_win = jnp.zeros_like(state.mapped).at[state.window].max(state.window_valid)
    pool = state.mapped & ~in_win & kfs.valid
    r = cfg.random_views
    score = jnp.where(pool, jax.random.uniform(k_rand, pool.shape), -1.0)
    ridx = lax.top_k(score, r)[1] if r > 0 else jnp.zeros((0,), jnp.int32)
    idx = jnp.concatenate([state.window, ridx.astype(jnp.int32)])
    ok = jnp.concatenate([state.window_valid, pool[ridx]])
    img, dep, var = views_at(kfs, idx, height, width)
    views = (kfs.viewmats[idx], img, dep, var, ok)

    params = params_of(g)
    off = jnp.zeros((idx.shape[0], g.capacity, 2), jnp.float32)
    (_, (radii, ov)), (gp, g2d) = jax.value_and_grad(views_loss, argnums=(0, 1), has_aux=True)(
        params,
        off,
        g,
        views,
        level_intrinsics(kfs.intrinsics, kfs.shape, (height, width)),
        hyper,
        cfg,
        height,
        width,
    )

    # densification statistic: per-view norm of the NDC-scaled viewspace gradient
    ndc = g2d * jnp.array([width / 2.0, height / 2.0])
    vis = radii > 0
    aw = jnp.sum(jnp.where(vis, jnp.linalg.norm(ndc, axis=-1), 0.0), 0)
    dw = jnp.sum(vis, 0)
    seen = jnp.any(vis, 0)
    state = dataclasses.replace(
        state,
        step=step,
        key=key,
        grad_accum=state.grad_accum + aw,
        denom=state.denom + dw,
        overflow_tile=jnp.maximum(state.overflow_tile, ov),
    )

    def do_densify(s):
        return _densify_and_prune(s, cfg, k_split)

    def do_step(s):
        new_g, opt = adam_step(s.gaussians, gp, s.opt, group_lrs(step - 1, hyper))
        reset = (step % cfg.opacity_reset_every) == 0
        logit = jnp.where(
            reset & ~seen & new_g.valid,
            jnp.log(RESET_OPACITY / (1 - RESET_OPACITY)),
            jnp.where(reset, s.gaussians.logit_opacities, new_g.logit_opacities),
        )
        opt_mu = dict(opt.mu, logit_opacities=jnp.where(reset, 0.0, opt.mu["logit_opacities"]))
        opt_nu = dict(opt.nu, logit_opacities=jnp.where(reset, 0.0, opt.nu["logit_opacities"]))
        return dataclasses.replace(
            s,
            gaussians=dataclasses.replace(new_g, logit_opacities=logit),
            opt=AdamState(mu=opt_mu, nu=opt_nu, count=opt.count),
        )

    is_densify = (step % cfg.densify_every) == cfg.densify_offset
    return lax.cond(is_densify, do_densify, do_step, state)


def level_theta(cfg: MappingConfig, level: int) -> float:
    """theta of pyramid level `level` (index into cfg.pyramid_scales)."""
    if cfg.thetas:
        return cfg.thetas[level]
    return sampling_factor(cfg.theta_base, level_number(cfg.pyramid_scales[level]))


def uncovered(
    g: gs.GaussianBuffer,
    viewmat: jax.Array,
    intrinsics: jax.Array,
    depth: jax.Array,
    cfg: MappingConfig,
    height: int,
    width: int,
) -> jax.Array:
    """(h, w) bool: pixels the map leaves uncovered (alpha < uncovered_alpha) or where its
    normalised depth sum(w z) / alpha misses the target `depth` (h, w) by more than
    uncovered_depth x depth (SplaTAM-style insertion mask)."""
    out = render(g, viewmat, intrinsics, **_render_kw(cfg, height, width))
    miss = out.alphas < cfg.uncovered_alpha
    if cfg.uncovered_depth > 0:
        z = out.depths / jnp.maximum(out.alphas, 1e-6)
        miss = miss | (jnp.abs(z - depth) > cfg.uncovered_depth * depth)
    return miss


def _insert_level(
    state: MapperState, kfs: KeyframeData, kf: jax.Array, level: int, cfg: MappingConfig
) -> MapperState:
    scale = cfg.pyramid_scales[level]
    h, w = level_size(*kfs.shape, scale)
    big_l = level_number(scale)
    key, sub = jax.random.split(state.key)
    img, dep, var = (x[0] for x in views_at(kfs, kf[None], h, w))
    relative = cfg.mask_uncertainty == "relative"
    keep = covariance_mask(
        var,
        dep,
        threshold=cfg.mask_relative_threshold if relative else cfg.mask_threshold,
        kernel=cfg.mask_kernel,
        enabled=cfg.covariance_mask,
        uncertainty=cfg.mask_uncertainty,
    )
    intr = level_intrinsics(kfs.intrinsics, kfs.shape, (h, w))
    if cfg.insert_mask == "uncovered":
        keep = keep & uncovered(state.gaussians, kfs.viewmats[kf], intr, dep, cfg, h, w)
    cand = gaussians_from_depth(
        img,
        dep,
        keep,
        kfs.viewmats[kf],
        intr,
        sub,
        kf,
        theta=level_theta(cfg, level),
        point_size=cfg.point_size * 1.25**big_l,
        adaptive_point_size=cfg.adaptive_point_size,
        max_depth=cfg.max_depth,
        init_scale=cfg.init_scale,
        pixel_scale=cfg.pixel_scale,
        opacity=cfg.init_opacity,
    )
    g, written, ov = gs.insert(state.gaussians, cand)
    zeros = jnp.zeros_like(state.grad_accum)
    return dataclasses.replace(
        state,
        gaussians=g,
        opt=adam_reset(state.opt, written),
        key=key,
        grad_accum=zeros,
        denom=zeros,
        overflow_insert=state.overflow_insert + ov,
    )


def occlusion_prune(state: MapperState, kfs: KeyframeData, cfg: MappingConfig) -> MapperState:
    """The cycle-end occlusion prune pass (as the official code): counts as one global iteration."""
    h, w = kfs.shape
    kw = _render_kw(cfg, h, w)
    g = state.gaussians

    def touched(vm):
        return render(g, vm, kfs.intrinsics, **kw).touched > 0

    seen = lax.map(touched, kfs.viewmats[state.window]) & state.window_valid[:, None]
    n_obs = jnp.sum(seen, 0)
    full = jnp.all(state.window_valid)
    remove = full & g.valid & (g.kf_id >= state.window[0]) & (n_obs == 0)
    return dataclasses.replace(
        state,
        gaussians=gs.prune(g, remove),
        opt=adam_reset(state.opt, remove),
        step=state.step + 1,
    )


def map_keyframe(
    state: MapperState, kfs: KeyframeData, kf: jax.Array, hyper: Hyper, *, cfg: MappingConfig
) -> tuple[MapperState, dict]:
    """One mapping cycle for keyframe slot `kf` (() int32). Jit with `cfg` static.

    Returns (new state, metrics: num_gaussians, step and the cumulative overflow counters).
    """
    window = jnp.concatenate([state.window[1:], kf[None].astype(jnp.int32)])
    window_valid = jnp.concatenate([state.window_valid[1:], jnp.ones((1,), bool)])
    state = dataclasses.replace(
        state, window=window, window_valid=window_valid, mapped=state.mapped.at[kf].set(True)
    )
    for level, scale in enumerate(cfg.pyramid_scales):
        h, w = level_size(*kfs.shape, scale)
        state = _insert_level(state, kfs, kf, level, cfg)
        state = lax.fori_loop(
            0,
            cfg.iters_per_level,
            lambda _, s, h=h, w=w: _iteration(s, kfs, hyper, cfg, h, w),
            state,
        )
    state = occlusion_prune(state, kfs, cfg)
    return state, metrics_of(state)


def metrics_of(state: MapperState) -> dict:
    """Scalar counters for logging / metrics.json."""
    return {
        "num_gaussians": jnp.sum(state.gaussians.valid.astype(jnp.int32)),
        "step": state.step,
        "overflow_insert": state.overflow_insert,
        "overflow_densify": state.overflow_densify,
        "overflow_tile": state.overflow_tile,
    }
