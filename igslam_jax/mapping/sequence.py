"""Host driver: map a whole keyframe sequence (`igslam map` wraps this).

`map_sequence(cfg, hyper, kfs)` runs one jitted mapping cycle per keyframe slot (compiled once
per capacity bucket: the buffer grows between cycles, capacity.py) and the post-processing; `map_sequence_batched` does the same for a batch of `Hyper` (leading
axis) in ONE vmapped program, the batch axis sharded over the available devices;
`render_frames` renders views of a map (scored in `igslam_jax.evaluation`). Everything here is a
thin Python loop around the pure functions of mapper.py / postprocess.py / render.py.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as onp

from igslam_jax.config import Hyper, MappingConfig
from igslam_jax.mapping.capacity import fit_mapper
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.mapper import KeyframeData, MapperState, init_mapper, map_keyframe
from igslam_jax.mapping.postprocess import postprocess
from igslam_jax.mapping.render import render


def keyframe_data(
    images: onp.ndarray,
    depths: onp.ndarray,
    viewmats: onp.ndarray,
    intrinsics: onp.ndarray,
    variances: onp.ndarray | None = None,
    kf_max: int | None = None,
) -> KeyframeData:
    """Pack N keyframes into a KF_MAX-slot `KeyframeData` (slots 0..N-1, in time order).

    Args:
      images: (N, H, W, 3) RGB in [0, 1].
      depths: (N, H, W) metres (0 / NaN / inf = missing).
      viewmats: (N, 4, 4) world -> camera.
      intrinsics: (4,) fx fy cx cy.
      variances: (N, H, W) depth variance; None = ones (ground-truth depth: uniform weights).
      kf_max: capacity (default N).
    """
    n = images.shape[0]
    kf_max = n if kf_max is None else kf_max
    if variances is None:
        variances = onp.ones(depths.shape, onp.float32)

    def pad(x, fill=0.0):
        out = onp.full((kf_max,) + x.shape[1:], fill, onp.float32)
        out[:n] = x
        return jnp.asarray(out)

    eye = onp.broadcast_to(onp.eye(4, dtype=onp.float32), (kf_max, 4, 4)).copy()
    eye[:n] = viewmats
    return KeyframeData(
        images=pad(images),
        depths=pad(depths),
        variances=pad(variances, 1.0),
        viewmats=jnp.asarray(eye),
        intrinsics=jnp.asarray(intrinsics, jnp.float32),
        valid=jnp.arange(kf_max) < n,
    )


def ground_truth_keyframes(frames, kf_max: int | None = None) -> KeyframeData:
    """`keyframe_data` of host `Frame`s (a list, time order) with their ground-truth depths and
    camera->world poses (map-only experiments; the first frame's intrinsics)."""
    return keyframe_data(
        onp.stack([f.image for f in frames]),
        onp.stack([f.gt_depth for f in frames]),
        onp.stack([onp.linalg.inv(f.gt_pose) for f in frames]).astype(onp.float32),
        frames[0].intrinsics.astype(onp.float32),
        kf_max=kf_max,
    )


@functools.lru_cache(maxsize=8)
def _compiled(cfg: MappingConfig, batched: bool):
    cycle = functools.partial(map_keyframe, cfg=cfg)
    post = functools.partial(postprocess, cfg=cfg, iters=cfg.post_process_iters)
    if batched:
        cycle = jax.vmap(cycle, in_axes=(0, None, None, 0))
        post = jax.vmap(post, in_axes=(0, None, 0))
    return jax.jit(cycle, donate_argnums=0), jax.jit(post, donate_argnums=0)


def map_sequence(
    cfg: MappingConfig,
    hyper: Hyper,
    kfs: KeyframeData,
    key: jax.Array,
    *,
    post_processing: bool | None = None,
    on_cycle=None,
) -> tuple[MapperState, MapperState | None]:
    """Map every valid keyframe slot in order, then post-process.

    Args:
      cfg: static mapping config (`cfg.mapping`).
      hyper: traced knobs (a `Hyper` of scalars).
      kfs: keyframes (see `keyframe_data`).
      key: PRNG key.
      post_processing: override `cfg.post_processing`.
      on_cycle: optional callback(slot, metrics) after each cycle (host logging).

    Returns:
      (state after mapping, state after post-processing or None when it is off).
    """
    cycle, post = _compiled(cfg, False)
    state = init_mapper(cfg, kfs.valid.shape[0], jnp.copy(key))  # the cycle donates the state
    for slot in range(int(kfs.valid.sum())):
        state = fit_mapper(state, cfg, *kfs.shape)
        state, metrics = cycle(state, kfs, jnp.int32(slot), hyper)
        if on_cycle is not None:
            on_cycle(slot, jax.device_get(metrics))
    do_post = cfg.post_processing if post_processing is None else post_processing
    if not do_post:
        return state, None
    mapped = jax.tree_util.tree_map(jnp.copy, state)
    return mapped, post(state, kfs, hyper)


def map_sequence_batched(
    cfg: MappingConfig, hypers: Hyper, kfs: KeyframeData, key: jax.Array, *, on_cycle=None
) -> tuple[MapperState, MapperState]:
    """`map_sequence` for a batch of B `Hyper` (leading axis) in one vmapped program.

    Every batch member uses the same PRNG key (same subsamples and random views), so each
    result equals a separate `map_sequence` run with that `Hyper`. With several devices the
    batch axis is sharded over them (B must divide evenly; otherwise it stays on one device).

    `on_cycle(slot, metrics)` as in `map_sequence` (metrics batched).
    Returns (batched state after mapping, batched state after post-processing).
    """
    cycle, post = _compiled(cfg, True)
    b = hypers.lr_tau.shape[0]
    state = init_mapper(cfg, kfs.valid.shape[0], jnp.copy(key))
    state = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (b,) + x.shape), state)
    devices = jax.devices()
    if len(devices) > 1 and b % len(devices) == 0:
        mesh = jax.sharding.Mesh(onp.array(devices), ("batch",))
        spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        state, hypers = jax.device_put((state, hypers), spec)
    for slot in range(int(kfs.valid.sum())):
        state = fit_mapper(state, cfg, *kfs.shape)
        state, metrics = cycle(state, kfs, jnp.int32(slot), hypers)
        if on_cycle is not None:
            on_cycle(slot, jax.device_get(metrics))
    mapped = jax.tree_util.tree_map(jnp.copy, state)
    return mapped, post(state, kfs, hypers)


@functools.lru_cache(maxsize=8)
def eval_renderer(cfg: MappingConfig, height: int, width: int):
    """The jitted render (gaussians, viewmat (4, 4), intrinsics (4,)) of `render_frames`."""
    kw = dict(near=cfg.near, k_tile=cfg.k_tile, tile=cfg.tile, backend=cfg.backend)

    def eval_render(g, vm, k):
        return render(g, vm, k, width=width, height=height, **kw)

    return jax.jit(eval_render)


def render_frames(
    gaussians: GaussianBuffer,
    viewmats: onp.ndarray,
    intrinsics: onp.ndarray,
    cfg: MappingConfig,
    height: int,
    width: int,
) -> tuple[onp.ndarray, onp.ndarray]:
    """Render (N, 4, 4) world->camera views of the map: colours (N, H, W, 3) clipped to [0, 1]
    and depths (N, H, W); `intrinsics` (4,) fx fy cx cy. One compiled render per (cfg, size),
    reused across calls."""
    f = eval_renderer(cfg, height, width)
    k = jnp.asarray(intrinsics, jnp.float32)
    cols, deps = [], []
    for vm in viewmats:
        out = f(gaussians, jnp.asarray(vm, jnp.float32), k)
        cols.append(onp.clip(onp.asarray(out.colors), 0.0, 1.0))
        deps.append(onp.asarray(out.depths))
    return onp.stack(cols), onp.stack(deps)
