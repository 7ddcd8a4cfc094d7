"""IG-SLAM end to end: `init_state` -> `slam_step` per frame -> `finish` -> `evaluate`.

`slam_step(state, frame)` is pure and jittable as a whole (`make_step` jits it with the state
donated; it compiles once per capacity bucket of the Gaussian buffer, which `fit_capacity` grows
between steps): it tracks the frame (`tracking.track.track_step`) and then,
when a keyframe is ready, runs one mapping cycle (`mapping.mapper.map_keyframe`) under
`lax.cond`. The keyframe handed to the mapper is the oldest unmapped one among slots
0..count-2: the official code maps the second-newest keyframe, because the newest one can still
be removed by the frontend's redundancy test; keyframe slots below
count - 2 never move. At most one cycle runs per frame, so the warmup keyframes (mapped together
by the official bootstrap) are mapped one per frame right after initialisation, each with the
normal schedule.

The mapper reads its inputs from the tracking buffer at every cycle (`mapper_inputs`): images,
depth 1 / upsampled disparity, the upsampled depth variance and the current (BA-refined) poses
of every keyframe. (The official code refreshes depth and variance only for window keyframes;
here every keyframe is refreshed, the simpler and fresher choice.) Gaussians are not moved when
BA changes poses, as in the official code.

`finish(state, dataset)` runs the final global BA, maps the keyframes still unmapped (both with
the run's compiled step, fed inputs without a frame: `FrameInput.mode`), fills the trajectory of
the non-keyframes (it reads their images again from `dataset`) and post-processes the map on all
keyframes. `evaluate(result, dataset)` scores it (`igslam_jax.evaluation`: ATE, PSNR/SSIM/
LPIPS/depth L1 on every `eval.every`-th non-keyframe frame).

Gradients: every output of `slam_step` is a differentiable function of `state.hyper` and of the
flow targets / weights inside the tracker; `experiments/grad_through_pipeline.py` shows both.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as onp
from tqdm import tqdm

from igslam_jax.config import Hyper, SlamConfig, program_config
from igslam_jax.errors import UserError
from igslam_jax.geometry import lie
from igslam_jax.mapping.capacity import fit_mapper, grow_mapper
from igslam_jax.mapping.mapper import KeyframeData, MapperState, init_mapper, map_keyframe
from igslam_jax.mapping.mapper import metrics_of as mapper_metrics
from igslam_jax.mapping.postprocess import postprocess
from igslam_jax.mapping.sequence import eval_renderer
from igslam_jax.tracking import filler, track
from igslam_jax.tracking.state import KeyframeBuffer, TrackerState

TRACK, FINAL_BA, MAP_ONLY = 0, 1, 2  # `FrameInput.mode`


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FrameInput:
    """One input frame inside jit.

    Shapes:
        image: (H, W, 3) float32 RGB in [0, 1] at the working resolution.
        tstamp: () float32 seconds since the first frame.
        mode: () int32 TRACK (a frame to track, the default); FINAL_BA or MAP_ONLY: no frame
            (`finish` runs its final global BA and its last mapping cycles through the same
            compiled step: no program of its own to compile).
    """

    image: jax.Array
    tstamp: jax.Array
    mode: jax.Array = dataclasses.field(default_factory=lambda: jnp.int32(TRACK))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SlamState:
    """The whole system state (one pytree; `cfg` is static).

    Fields:
        tracker: `TrackerState` (keyframe buffer, edges, counters).
        mapper: `MapperState` (Gaussians, Adam moments, window, PRNG key).
        next_map: () int32 keyframe slot the mapper takes next (all slots below are mapped).
        hyper: `Hyper` of () float32 knobs (traced; differentiable).
        params: droid update-operator parameters (None for the matcher).
        cfg: static `config.program_config` of the run's config (no data, run or hyper
            values; the camera's working size only), so one compiled step serves every run that
            shares the working size and the tracking, mapping and evaluation settings.
    """

    tracker: TrackerState
    mapper: MapperState
    next_map: jax.Array
    hyper: Hyper
    params: Any
    cfg: SlamConfig = dataclasses.field(metadata=dict(static=True))


def frame_input(frame, t0: float = 0.0) -> FrameInput:
    """A host `Frame` as a `FrameInput` (timestamp relative to `t0`)."""
    return FrameInput(
        image=jnp.asarray(onp.asarray(frame.image, onp.float32)),
        tstamp=jnp.float32(frame.timestamp - t0),
    )


def init_state(
    cfg: SlamConfig, hyper: Hyper, first_frame=None, *, params: Any = None, key=None
) -> SlamState:
    """An empty system for `cfg`.

    Args:
        cfg: static config (camera working size, capacities, mapping settings).
        hyper: traced knobs (`cfg.hyper.to_hyper()`).
        first_frame: optional host `Frame`; only its image size is checked against the config
            (it is not tracked here: pass it to `slam_step` like every other frame).
        params: droid parameters when `tracking.update_operator == "droid"`.
        key: PRNG key of the mapper (default `PRNGKey(cfg.run.seed)`).
    """
    H, W = cfg.camera.H_out, cfg.camera.W_out
    if first_frame is not None and onp.shape(first_frame.image) != (H, W, 3):
        raise UserError(
            f"{first_frame.name or 'first frame'}: image is {onp.shape(first_frame.image)}, "
            f"expected ({H}, {W}, 3) (camera.H_out x camera.W_out)"
        )
    key = jax.random.PRNGKey(cfg.run.seed) if key is None else key
    # private copies: `slam_step` donates the state, the caller keeps its hyper / params / key
    hyper, params, key = jax.tree_util.tree_map(jnp.array, (hyper, params, key))
    return SlamState(
        tracker=track.init_tracker(cfg, params),
        mapper=init_mapper(cfg.mapping, cfg.tracking.kf_max, key),
        next_map=jnp.zeros((), jnp.int32),
        hyper=hyper,
        params=params,
        cfg=program_config(cfg),
    )


def mapper_inputs(kf: KeyframeBuffer, upto: jax.Array) -> KeyframeData:
    """The mapper's view of the keyframe buffer.

    Args:
        kf: tracking keyframe buffer (KF_MAX slots).
        upto: () int32; slots < upto are valid for the mapper (random views, post-processing).

    Returns:
        `KeyframeData` with images (KF_MAX, H, W, 3) in [0, 1], depths 1 / (disps_up + 1e-7),
        variances `depth_cov_up`, world->camera viewmats (KF_MAX, 4, 4) and full-resolution
        intrinsics.
    """
    slots = jnp.arange(kf.valid.shape[0])
    return KeyframeData(
        images=kf.images.astype(jnp.float32) / 255.0,
        depths=1.0 / (kf.disps_up + 1e-7),
        variances=kf.depth_cov_up,
        viewmats=lie.as_matrix(kf.poses),
        intrinsics=kf.intrinsics * 8.0,
        valid=kf.valid & (slots < upto),
    )


def _map_one(mapper: MapperState, kf: KeyframeBuffer, slot: jax.Array, hyper: Hyper, cfg):
    new, _ = map_keyframe(mapper, mapper_inputs(kf, slot + 1), slot, hyper, cfg=cfg.mapping)
    return new


def slam_step(state: SlamState, frame: FrameInput) -> tuple[SlamState, dict[str, jax.Array]]:
    """Track one frame, then map the next ready keyframe (at most one cycle per frame).

    Returns:
        new state and per-frame outputs: `pose` (7,) world->camera of the newest keyframe,
        `is_keyframe`, `mapped` (a mapping cycle ran), `skipped`, `lost` (() bool),
        `num_keyframes`, `num_gaussians` (() int32).
    """
    cfg = state.cfg
    # One compiled step serves three operations (`FrameInput.mode`): track a frame; no frame,
    # run the final global BA; no frame, map the keyframes still unmapped.
    has_frame = frame.mode == TRACK
    final_ba = frame.mode == FINAL_BA
    map_only = frame.mode == MAP_ONLY
    tracker, tout = track.track_step(
        state.tracker, frame.image, frame.tstamp, state.params, state.hyper, cfg=cfg,
        no_frame=~has_frame, final_ba=final_ba,
    )  # fmt: skip
    # the newest keyframe is settled only once no frame follows (MAP_ONLY, at the end)
    newest = tracker.kf.count - jnp.where(map_only, 1, 2)
    ready = tracker.initialized & (state.next_map <= newest) & ~final_ba
    mapper = jax.lax.cond(
        ready,
        lambda m: _map_one(m, tracker.kf, state.next_map, state.hyper, cfg),
        lambda m: m,
        state.mapper,
    )
    state = dataclasses.replace(
        state,
        tracker=tracker,
        mapper=mapper,
        next_map=state.next_map + ready.astype(jnp.int32),
    )
    out = dict(
        pose=tout["pose"],
        is_keyframe=tout["is_keyframe"],
        mapped=ready,
        skipped=tout["skipped"],
        lost=tout["lost"],
        num_keyframes=tout["num_keyframes"],
        num_gaussians=jnp.sum(mapper.gaussians.valid.astype(jnp.int32)),
    )
    return state, out


def make_step():
    """`jax.jit(slam_step)` with the state donated (one compilation per config and capacity
    bucket: call `fit_capacity` before each step)."""
    return jax.jit(slam_step, donate_argnums=0)


def fit_capacity(state: SlamState) -> SlamState:
    """Host side, before a step: the state with its Gaussian buffer grown to the capacity
    bucket the step's mapping cycle may need (`mapping.capacity`; the same state, and no new
    compilation, inside a bucket)."""
    height, width = state.tracker.kf.images.shape[1:3]
    mapper = fit_mapper(state.mapper, state.cfg.mapping, height, width)
    return state if mapper is state.mapper else dataclasses.replace(state, mapper=mapper)


def with_capacity(state: SlamState, capacity: int) -> SlamState:
    """The state with its Gaussian buffer grown to `capacity` slots (a checkpoint's template)."""
    return dataclasses.replace(state, mapper=grow_mapper(state.mapper, capacity))


POST_CHUNK = 100  # post-processing iterations per call (the progress bar's step)


@functools.lru_cache(maxsize=4)
def _postprocess_program(cfg: SlamConfig):
    """Post-processing iterations first..stop-1 ((), int32 traced: one program for every
    chunk)."""

    def post_processing(m, kf, h, first, stop):
        kfs = mapper_inputs(kf, kf.count)
        return postprocess(m, kfs, h, cfg=cfg.mapping, iters=stop, first=first)

    return jax.jit(post_processing, donate_argnums=0)


def _no_frame(cfg: SlamConfig, mode: int) -> FrameInput:
    """A FINAL_BA / MAP_ONLY input with the shapes and dtypes of `frame_input`'s."""
    image = jnp.zeros((cfg.camera.H_out, cfg.camera.W_out, 3), jnp.float32)
    return FrameInput(image=image, tstamp=jnp.float32(0.0), mode=jnp.int32(mode))


def finish_specs(state: SlamState) -> tuple:
    """What `finish` and `evaluate` compile for: the state's config and (tracker, mapper, hyper,
    params) as `jax.ShapeDtypeStruct` trees (safe to keep after the state is donated)."""

    def spec(tree):
        return jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=x.aval.weak_type), tree
        )

    return (state.cfg, *spec((state.tracker, state.mapper, state.hyper, state.params)))


def precompile_finish(specs: tuple, stop: threading.Event | None = None) -> None:
    """Compile, without running anything, the programs `finish` and `evaluate` run besides the
    step: post-processing, the trajectory filler's chunk and the evaluation render.

    `igslam run` calls it in a thread while the first step compiles: XLA compiles outside the GIL
    and the step's compilation leaves part of the second core idle, so both finish sooner than
    one after the other. Later calls with these shapes reuse the executables.

    Args:
        specs: `finish_specs(state)` of the state before the first step.
        stop: once set, no further program is compiled (the one compiling runs to its end).
    """
    cfg, tracker, mapper, hyper, params = specs
    h, w = cfg.camera.H_out, cfg.camera.W_out
    images = jax.ShapeDtypeStruct((filler.CHUNK, h, w, 3), jnp.float32)
    frames = jax.ShapeDtypeStruct((filler.CHUNK,), jnp.int32)
    f32 = functools.partial(jax.ShapeDtypeStruct, dtype=jnp.float32)
    programs = [
        lambda: filler.fill_chunk.lower(tracker.kf, images, frames, params, hyper, cfg=cfg),
        lambda: eval_renderer(cfg.mapping, h, w).lower(mapper.gaussians, f32((4, 4)), f32((4,))),
    ]
    if cfg.mapping.post_processing:
        i32 = jax.ShapeDtypeStruct((), jnp.int32)
        post = _postprocess_program(cfg)
        programs.insert(0, lambda: post.lower(mapper, tracker.kf, hyper, i32, i32))
    for lowered in programs:
        if stop is not None and stop.is_set():
            return
        lowered().compile()


@dataclasses.dataclass
class SlamResult:
    """Outcome of `finish` (host side).

    Shapes (N frames, K keyframes):
        timestamps: (N,) float64 seconds; c2w: (N, 4, 4) float64 camera->world of every frame.
        kf_frames: (K,) int frame index of each keyframe.
        mapper: final `MapperState` (after post-processing when it is on).
        mapper_no_post: the map before post-processing (None when post-processing is off).
        state: final `SlamState` (tracker after the final global BA).
        metrics: counters (tracking, mapping overflow) as Python numbers, and `finish_seconds`
            {global_ba, map_remaining, filler, post_processing} (each including its compilation).
    """

    timestamps: onp.ndarray
    c2w: onp.ndarray
    kf_frames: onp.ndarray
    mapper: MapperState
    mapper_no_post: MapperState | None
    state: SlamState
    metrics: dict[str, Any]


def finish(
    state: SlamState,
    dataset,
    *,
    post_processing: bool | None = None,
    progress: bool = False,
) -> SlamResult:
    """Final global BA -> map the remaining keyframes -> trajectory filler -> post-processing.

    A run whose tracking never initialised has no map and nothing to fill from: every frame
    takes its keyframe's pose (`filler.hold_trajectory`) and post-processing is skipped.

    Args:
        state: the state after the last `slam_step`.
        dataset: the same frames (random access; the filler re-reads non-keyframe images).
        post_processing: override `cfg.mapping.post_processing`.
        progress: a tqdm bar per phase.
    """
    cfg = state.cfg
    step = make_step()  # the run's compiled step (same function and shapes: no new program)
    seconds, clock = {}, [time.perf_counter()]

    def lap(name: str, value: Any) -> Any:
        jax.block_until_ready(value)
        now = time.perf_counter()
        seconds[name] = now - clock[0]
        clock[0] = now
        return value

    def bar(desc: str, total: int, unit: str) -> tqdm:
        return tqdm(total=total, desc=desc, unit=unit, disable=not progress or total == 0)

    state = jax.tree_util.tree_map(jnp.copy, state)  # the step donates; the caller keeps its own
    initialized = bool(state.tracker.initialized)
    with bar("global BA", 1, "run") as b:
        state, _ = step(state, _no_frame(cfg, FINAL_BA))
        lap("global_ba", state.tracker)
        b.update(1)
    count = int(state.tracker.kf.count)
    remaining = count - int(state.next_map) if initialized else 0
    with bar("map remaining", remaining, "kf") as b:
        for _ in range(remaining):  # one cycle per step, the newest keyframe included
            state, _ = step(fit_capacity(state), _no_frame(cfg, MAP_ONLY))
            jax.block_until_ready(state.next_map)
            b.update(1)
    tracker, mapper = state.tracker, lap("map_remaining", state.mapper)
    if initialized:
        poses, held = filler.fill_trajectory(
            tracker, dataset, state.params, state.hyper, cfg=cfg, progress=progress
        )
    else:
        poses, held = filler.hold_trajectory(tracker, len(dataset))
    lap("filler", poses)
    do_post = cfg.mapping.post_processing if post_processing is None else post_processing
    no_post = None
    if do_post and int(state.next_map) > 0:  # not when tracking never initialised: no map
        no_post = jax.tree_util.tree_map(jnp.copy, mapper)
        post = _postprocess_program(cfg)
        iters = cfg.mapping.post_process_iters
        with bar("post-processing", iters, "it") as b:
            for first in range(0, iters, POST_CHUNK):
                stop = min(first + POST_CHUNK, iters)
                mapper = post(mapper, tracker.kf, state.hyper, jnp.int32(first), jnp.int32(stop))
                jax.block_until_ready(mapper.step)
                b.update(stop - first)
        lap("post_processing", mapper)
    state = dataclasses.replace(state, mapper=mapper)
    kf_frames = onp.asarray(jax.device_get(tracker.kf.frame[:count]))
    c2w = onp.asarray(lie.c2w_matrix_from_pose(jnp.asarray(poses)), onp.float64)
    metrics = {k: v.item() for k, v in jax.device_get(tracker.metrics).items()}
    metrics.update({k: int(v) for k, v in jax.device_get(mapper_metrics(mapper)).items()})
    metrics["filler_held"] = int(held.sum())
    metrics["finish_seconds"] = seconds
    return SlamResult(
        timestamps=onp.asarray(dataset.timestamps, onp.float64),
        c2w=c2w,
        kf_frames=kf_frames,
        mapper=mapper,
        mapper_no_post=no_post,
        state=state,
        metrics=metrics,
    )


def evaluate(
    result: SlamResult, dataset, *, render_dir=None, skip=(), progress: bool = False
) -> dict[str, Any]:
    """ATE, and image/depth metrics of the protocol's frames, of a finished run (no frame is
    rendered from an empty map: its image metrics are None).

    Args:
        result: from `finish`.
        dataset: the frames (ground-truth images, depths, poses).
        render_dir: folder for render | GT PNGs of the evaluation frames (None = none).
        skip: frame indices to leave out (e.g. unreadable frames).
        progress: a tqdm bar per evaluated map.

    Returns:
        {trajectory: `evaluation.trajectory_metrics`, images: `render_metrics` summary (after
        post-processing), no_post: the same before post-processing (None when it is off),
        keyframe_depth: `evaluation.keyframe_depth_metrics` ({} without ground-truth depth or
        an ATE scale), per_frame: per-frame metrics with "frame"}.
    """
    from igslam_jax.evaluation import keyframe_depth_metrics, render_metrics, trajectory_metrics

    cfg = result.state.cfg
    w2c = onp.linalg.inv(result.c2w).astype(onp.float32)

    def images(mapper: MapperState, label: str, **kw) -> tuple[dict, list[dict]]:
        return render_metrics(
            mapper.gaussians, dataset, w2c, result.kf_frames, cfg, skip=skip,
            progress=label if progress else None, **kw,
        )  # fmt: skip

    summary, per_frame = images(result.mapper, "evaluation", render_dir=render_dir)
    no_post = None
    if result.mapper_no_post is not None:
        no_post = images(result.mapper_no_post, "evaluation before post-processing")[0]
    tm = trajectory_metrics(result.c2w, dataset.gt_poses, cfg.eval.align)
    keyframe_depth = {}
    if tm["ate_scale"] is not None:
        kf, k = result.state.tracker.kf, len(result.kf_frames)
        keyframe_depth = keyframe_depth_metrics(
            onp.asarray(kf.disps_up[:k]), onp.asarray(kf.depth_cov_up[:k]), result.kf_frames,
            dataset, tm["ate_scale"],
        )  # fmt: skip
    return {
        "trajectory": tm,
        "images": summary,
        "no_post": no_post,
        "keyframe_depth": keyframe_depth,
        "per_frame": per_frame,
    }
