"""The per-frame tracking step (pure, jitted once per run) and the host loop over a dataset.

`track_step(state, image, tstamp, params, hyper, *, cfg)` does, inside one program:
image checks → operator features → motion filter (from zero motion, then from the
constant-velocity prediction for a frame it could not match) → (keyframe?) insertion → warmup
initialisation or the per-keyframe frontend step → global BA every `global_every` keyframes once
`count > frontend_window` (`lax.cond`). Keyframe insertion, removal, edge changes and global BA
change no shape, so `jax.jit(track_step)` compiles once (`track_sequence` checks it).

Bad input never crashes and never leaves NaN in the state:
* a non-finite or blank image, or a frame the operator cannot match to the last keyframe
  from zero motion nor from its constant-velocity prediction (matched share below
  `motion_filter.MIN_MATCHED`, e.g. a sudden jump), is skipped (`skipped`; the previous frame
  may then become a fallback keyframe); a frame identical to the previous one is counted in
  `duplicate` (and is no keyframe: its flow is 0);
* a new keyframe whose frontend step ends with non-finite poses, or with even its best edge
  matching under `operator.LOST_MATCHED` of what its in-view pixels could match (under
  `motion_filter.MIN_MATCHED` for a frame that nothing had matched before), is rolled back
  (`tracking_lost`) and tracking continues from the previous keyframes.

`track_sequence` runs the final global BA through the same compiled step (`FINAL_BA`: no
frame), fills the non-keyframe poses (`filler.fill_trajectory`, compiled in a thread while the
frames are tracked; `filler.hold_trajectory` when tracking never initialised) and returns every
frame's camera→world pose, with a progress bar for each phase.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as onp
from tqdm import tqdm

from igslam_jax.config import Hyper, SlamConfig, program_config
from igslam_jax.errors import UserError
from igslam_jax.geometry import lie, projective
from igslam_jax.precompile import Precompile
from igslam_jax.tracking import backend, depth_warp, filler, frontend, motion_filter, operator
from igslam_jax.tracking.graph import init_edges
from igslam_jax.tracking.state import TrackerState, init_keyframes, to_uint8

BLANK_STD = 1e-3  # image standard deviation below which a frame is blank
DUPLICATE_TOL = 1e-6  # max |Δ| to the previous frame below which it is a duplicate
FALLBACK_SHARE = 0.5  # share of motion_thresh the previous frame must have moved (fallback)
OUT_OF_VIEW = -1e3  # predicted grid position of a keyframe pixel behind the new camera

COUNTERS = (
    "frames", "keyframes_added", "removed", "skipped", "duplicate", "tracking_lost",
    "kf_overflow", "edge_overflow", "global_edge_overflow", "ill_conditioned", "global_ba_runs",
)  # fmt: skip
DIAGNOSTICS = ("ba_cost", "mean_weight", "flow", "confidence")


def _init_metrics() -> dict[str, jax.Array]:
    m = {k: jnp.zeros((), jnp.int32) for k in COUNTERS}
    m.update({k: jnp.zeros((), jnp.float32) for k in DIAGNOSTICS})
    return m


def init_tracker(cfg: SlamConfig, params: Any = None) -> TrackerState:
    """An empty tracker for the configured working resolution and operator.

    The config is checked by `config.validate` when it is loaded (sizes, window, warmup,
    operator name); `params` must hold converted weights for the droid operator.
    """
    tc, cam = cfg.tracking, cfg.camera
    operator.check_params(tc.update_operator, params)
    H, W = cam.H_out, cam.W_out
    blank = jnp.zeros((H, W, 3), jnp.float32)
    feats = operator.encode(tc.update_operator, params, blank)
    h, w = H // 8, W // 8
    e_max = frontend.edge_capacity(cfg)
    return TrackerState(
        kf=init_keyframes(tc.kf_max, H, W, feats, cam.intrinsics_out()),
        edges=init_edges(e_max, h, w),
        net=jnp.zeros((e_max, h, w, operator.hidden_channels(tc.update_operator)), jnp.float32),
        last_image=blank,
        last_features=feats,
        last_tstamp=jnp.zeros((), jnp.float32),
        last_flow=jnp.zeros((), jnp.float32),
        last_skipped=jnp.zeros((), bool),
        initialized=jnp.zeros((), bool),
        frames=jnp.zeros((), jnp.int32),
        last_global=jnp.zeros((), jnp.int32),
        metrics=_init_metrics(),
    )


def _bump(metrics: dict, **inc) -> dict:
    return {k: (v + inc[k].astype(v.dtype) if k in inc else v) for k, v in metrics.items()}


def _new_kf_matched(state: TrackerState, matchable: jax.Array) -> jax.Array:
    """`operator.best_matched_share` of the edges out of the newest keyframe after its frontend
    step.

    Args:
        state: tracker state after the frontend step.
        matchable: (h, w, 2) `operator.matchable` of the newest keyframe.
    """
    e, kf = state.edges, state.kf
    coords = projective.reproject(kf.poses, kf.disps, kf.intrinsics, e.ii, e.jj).coords
    used = e.valid & (e.ii == kf.count - 1)
    return operator.best_matched_share(e.weight, matchable[None], coords, used)


def _decide(
    state: TrackerState,
    feats: operator.FrameFeatures,
    params: Any,
    hyper: Hyper,
    image_ok: jax.Array,
    retry_ok: jax.Array,
    *,
    kind: str,
) -> motion_filter.MotionDecision:
    """The motion filter of a frame against the newest keyframe of `state`.

    A frame the filter cannot match from zero motion (fast motion: the keyframe's content moved
    beyond the matcher's reach or partly out of view) is tried again from where the keyframe's
    pixels land at the frame's constant-velocity pose (`filler.guess`), once the keyframes have
    poses and depth to predict with (and when `retry_ok`).

    Args:
        state: tracker state; the frame's index is `state.frames`.
        feats: the frame's `FrameFeatures`.
        image_ok, retry_ok: () bool.
    """
    kf = state.kf
    last = jnp.maximum(kf.count - 1, 0)
    feat_kf = jax.tree_util.tree_map(lambda x: x[last], kf.features)
    thresh = hyper.motion_thresh
    dec = motion_filter.motion_filter(kind, params, feat_kf, feats, thresh, image_ok)

    def predicted() -> motion_filter.MotionDecision:
        pair = jnp.stack([kf.poses[last], filler.guess(kf, state.frames)])
        disps = jnp.stack([kf.disps[last]] * 2)
        i, j = jnp.zeros((1,), jnp.int32), jnp.ones((1,), jnp.int32)
        proj = projective.reproject(pair, disps, kf.intrinsics, i, j)
        start = jnp.where(proj.valid[0, ..., None] > 0.5, proj.coords[0], OUT_OF_VIEW)
        return motion_filter.motion_filter(kind, params, feat_kf, feats, thresh, image_ok, start)

    return jax.lax.cond(dec.skipped & state.initialized & retry_ok, predicted, lambda: dec)


def _finite(state: TrackerState) -> jax.Array:
    kf = state.kf
    return jnp.all(jnp.isfinite(kf.poses)) & jnp.all(jnp.isfinite(kf.disps))


def _select(pred: jax.Array, a: Any, b: Any) -> Any:
    return jax.tree_util.tree_map(lambda x, y: jnp.where(pred, x, y), a, b)


def track_step(
    state: TrackerState,
    image: jax.Array,
    tstamp: jax.Array,
    params: Any,
    hyper: Hyper,
    *,
    cfg: SlamConfig,
    no_frame: jax.Array | bool = False,
    final_ba: jax.Array | bool = False,
) -> tuple[TrackerState, dict[str, jax.Array]]:
    """Track one frame.

    Args:
        state: `TrackerState`.
        image: (H, W, 3) float32 RGB in [0, 1] at the working resolution.
        tstamp: () float32 seconds since the first frame.
        params: droid parameters (None for the matcher).
        hyper: traced knobs (`motion_thresh`, `keyframe_thresh`, `ba_lm/ep`, `global_lm/ep`).
        cfg: static config.
        no_frame: () bool; there is no frame: the image is ignored and nothing is inserted or
            counted (`slam.finish` runs its last steps in the per-frame program this way).
        final_ba: () bool; run global BA now when initialised (with `no_frame`: the final global
            BA of `finish`, through the same call site as the periodic one).

    Returns:
        new state and per-frame outputs: `pose` (7,) world→camera of the newest keyframe,
        `is_keyframe`, `skipped`, `lost` (() bool), `num_keyframes` () int32, `flow` () float.
    """
    tc = cfg.tracking
    kind = tc.update_operator
    kf_max = tc.kf_max
    no_frame, final_ba = jnp.asarray(no_frame, bool), jnp.asarray(final_ba, bool)
    finite = jnp.all(jnp.isfinite(image))
    image = jnp.clip(jnp.nan_to_num(image, nan=0.0, posinf=1.0, neginf=0.0), 0.0, 1.0)
    image_ok = finite & (jnp.std(image) > BLANK_STD) & ~no_frame
    duplicate = (state.frames > 0) & (jnp.max(jnp.abs(image - state.last_image)) < DUPLICATE_TOL)
    feats = operator.encode(kind, params, image)

    count = state.kf.count
    last = jnp.maximum(count - 1, 0)
    retry_ok = image_ok & ~duplicate
    dec = _decide(state, feats, params, hyper, image_ok, retry_ok, kind=kind)
    first = (count == 0) & image_ok
    # Keyframe of last resort: a frame that moved too far to match the last keyframe (fast
    # motion, a blur) while the previous frame still matched it and had moved on: the previous
    # frame becomes the keyframe, so that the next frames are matched against a closer one
    # instead of being skipped until the camera comes back. Once tracking is initialised, a
    # previous frame that could not be matched either (the chain of keyframes broke) is tried
    # too (`rescue`): the frontend starts it at its motion-only pose, and rolls it back
    # (`tracking_lost`) unless its best edge matches as well as a trusted frame's must
    # (`motion_filter.MIN_MATCHED`); so every frame after a break is a new attempt to get back
    # in, and each failed one is counted.
    rescue = state.initialized & state.last_skipped
    fallback = (
        (count > 0) & dec.skipped & image_ok & ~duplicate
        & ((state.last_flow >= FALLBACK_SHARE * hyper.motion_thresh) | rescue)
    )  # fmt: skip
    want = first | ((count > 0) & dec.is_keyframe) | fallback
    room = count < kf_max
    insert = want & room & ~no_frame
    new_feats = _select(fallback, state.last_features, feats)
    new_image = jnp.where(fallback, state.last_image, image)
    new_tstamp = jnp.where(fallback, state.last_tstamp, tstamp)
    new_frame = state.frames - fallback.astype(jnp.int32)

    def add_keyframe(st: TrackerState) -> tuple[TrackerState, jax.Array]:
        kf = frontend.insert_keyframe(st.kf, new_feats, to_uint8(new_image), new_tstamp, new_frame)

        # Once the keyframes have depth, start the new one at its motion-only pose against the
        # last keyframe (as the trajectory filler does), not at the last keyframe's pose, and at
        # the last keyframe's depth seen from there (`depth_warp`), not at a constant: its
        # edges then start near their targets, well inside the matcher's capture range.
        def guess():
            pose, _ = filler.fill_frame(st.kf, new_feats, new_frame, params, hyper, cfg=cfg)
            disp = depth_warp.warp_disparity(
                kf.poses[last], kf.disps[last], pose, kf.intrinsics, kf.disps[count, 0, 0]
            )
            return pose, disp

        pose, disp = jax.lax.cond(st.initialized, guess, lambda: (kf.poses[count], kf.disps[count]))
        kf = dataclasses.replace(
            kf, poses=kf.poses.at[count].set(pose), disps=kf.disps.at[count].set(disp)
        )
        st = dataclasses.replace(st, kf=kf)
        n = kf.count

        needs = st.initialized | (n == tc.warmup)
        new = jax.lax.cond(
            needs,
            lambda s: frontend.frontend_phase(
                s, ~s.initialized, params, hyper, cfg=cfg, bridge=fallback
            ),
            lambda s: s,
            st,
        )
        need = jnp.where(fallback & rescue, motion_filter.MIN_MATCHED, operator.LOST_MATCHED)
        ok = _finite(new) & (
            ~new.initialized
            | (_new_kf_matched(new, operator.matchable(kind, new_feats)) > need)
            | ~st.initialized
        )
        new = _select(ok, new, st_before)
        return new, ~ok

    st_before = state
    state, lost = jax.lax.cond(insert, add_keyframe, lambda s: (s, jnp.zeros((), bool)), state)
    # The current frame was measured against the old keyframe only: measure it against the
    # fallback keyframe too, so that the next frame can fall back on it in turn (through a
    # fast turn every frame becomes a keyframe this way, instead of every later frame being
    # skipped against a keyframe that the camera has left behind).
    bridged = insert & fallback & ~lost
    dec_next = jax.lax.cond(
        bridged,
        lambda s: _decide(s, feats, params, hyper, image_ok, retry_ok, kind=kind),
        lambda s: dec,
        state,
    )

    def run_global(s):
        s = backend.global_ba(s, params, hyper, cfg=cfg)
        return dataclasses.replace(s, last_global=s.kf.count)

    periodic = (
        (state.kf.count > tc.frontend_window)
        & (state.kf.count - state.last_global >= tc.global_every)
        & insert
        & ~lost
    )
    due = state.initialized & (periodic | final_ba)
    state = jax.lax.cond(due, run_global, lambda s: s, state)

    skipped = dec.skipped & ~first & ~no_frame
    metrics = _bump(
        state.metrics,
        frames=~no_frame,
        keyframes_added=insert & ~lost,
        skipped=skipped,
        duplicate=duplicate & ~no_frame,
        tracking_lost=lost,
        kf_overflow=want & ~room & ~no_frame,
    )
    metrics["flow"] = jnp.where(no_frame, metrics["flow"], dec.flow)
    metrics["confidence"] = jnp.where(no_frame, metrics["confidence"], dec.confidence)
    state = dataclasses.replace(
        state,
        metrics=metrics,
        frames=state.frames + (~no_frame).astype(jnp.int32),
        last_image=jnp.where(no_frame, state.last_image, image),
        last_features=_select(no_frame, state.last_features, feats),
        last_tstamp=jnp.where(no_frame, state.last_tstamp, tstamp),
        last_flow=jnp.where(
            no_frame,
            state.last_flow,
            jnp.where(bridged, dec_next.flow, jnp.where(insert, 0.0, dec.flow)),
        ),
        last_skipped=jnp.where(
            no_frame,
            state.last_skipped,
            jnp.where(bridged, dec_next.skipped, dec.skipped & image_ok & ~(insert & ~lost)),
        ),
    )
    out = dict(
        pose=state.kf.poses[jnp.maximum(state.kf.count - 1, 0)],
        is_keyframe=insert & ~lost,
        skipped=skipped,
        lost=lost,
        num_keyframes=state.kf.count,
        flow=dec.flow,
    )
    return state, out


@dataclasses.dataclass
class TrackResult:
    """Host-side outcome of `track_sequence` (numpy).

    Shapes (N frames, K keyframes):
        timestamps: (N,) float64 seconds; c2w: (N, 4, 4) float64 camera→world of every frame.
        kf_frames: (K,) int frame index of each keyframe; kf_c2w: (K, 4, 4).
        state: final `TrackerState` (device arrays).
        metrics: counters and timings (plain Python numbers; `first_frame_seconds` is the
            first step including its compilation, `fps_after_first` excludes it; `seconds`:
            first_step, tracking (the other frames), global_ba, filler_compile_wait (the
            filler's compilation still under way when the global BA ended), filler).
    """

    timestamps: onp.ndarray
    c2w: onp.ndarray
    kf_frames: onp.ndarray
    kf_c2w: onp.ndarray
    state: TrackerState
    metrics: dict[str, Any]


# `make_track_step`'s mode arguments: a frame to track, or no frame and the final global BA
FRAME = dict(no_frame=onp.bool_(False), final_ba=onp.bool_(False))
FINAL_BA = dict(no_frame=onp.bool_(True), final_ba=onp.bool_(True))


def make_track_step(cfg: SlamConfig):
    """`jax.jit` of `track_step` for one config (the state is donated). Pass `**FRAME` or
    `**FINAL_BA` on every call: the modes are traced, so both run one compiled program."""
    return jax.jit(functools.partial(track_step, cfg=cfg), donate_argnums=0)


def track_sequence(
    cfg: SlamConfig, hyper: Hyper, dataset, params: Any = None, *, progress: bool = True
) -> TrackResult:
    """Track every frame of a dataset, run the final global BA and fill the trajectory.

    Args:
        cfg: static config; hyper: traced knobs; dataset: a `Dataset` (frames at the working
            resolution); params: droid parameters when `update_operator == "droid"`.
        progress: show a tqdm bar per phase (tracking, global BA, filler).
    """
    n = len(dataset)
    if n == 0:
        raise UserError(f"dataset {getattr(dataset, 'name', '')}: no frames")
    state = init_tracker(cfg, params)
    cfg = program_config(cfg)  # what the programs read: shared by runs that differ elsewhere
    step = make_track_step(cfg)
    stamps = onp.asarray(dataset.timestamps, onp.float64)
    specs = jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state.kf)
    warm = Precompile(functools.partial(filler.precompile, cfg=cfg), specs, params, hyper)
    seconds: dict[str, float] = {}
    t_start = time.perf_counter()
    with warm:
        bar = tqdm(range(n), desc="track", unit="frame", disable=not progress)
        for i in bar:
            frame = dataset[i]
            img = onp.asarray(frame.image, onp.float32)
            if img.shape != (cfg.camera.H_out, cfg.camera.W_out, 3):
                raise UserError(
                    f"{frame.name or f'frame {i}'}: image is {img.shape}, expected "
                    f"({cfg.camera.H_out}, {cfg.camera.W_out}, 3)"
                )
            t = onp.float32(stamps[i] - stamps[0])
            state, out = step(state, img, t, params, hyper, **FRAME)
            if i == 0:
                jax.block_until_ready(out)
                seconds["first_step"] = time.perf_counter() - t_start  # mostly its compilation
            if progress and i % 10 == 0:
                bar.set_postfix(kf=int(out["num_keyframes"]))
        jax.block_until_ready(state.kf.poses)
        bar.close()
        seconds["tracking"] = time.perf_counter() - t_start - seconds["first_step"]
        t0 = time.perf_counter()
        with tqdm(total=1, desc="global BA", unit="run", disable=not progress) as ba_bar:
            blank = onp.zeros_like(img)
            state, _ = step(state, blank, onp.float32(0.0), params, hyper, **FINAL_BA)
            jax.block_until_ready(state.kf.poses)
            ba_bar.update(1)
        seconds["global_ba"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        # the filler's program, compiled while the frames were tracked
        warm.wait("compiling the filler" if progress else None)
        seconds["filler_compile_wait"] = time.perf_counter() - t0
    t_track = time.perf_counter() - t_start
    t0 = time.perf_counter()
    if bool(state.initialized):
        poses, held = filler.fill_trajectory(
            state, dataset, params, hyper, cfg=cfg, progress=progress
        )
    else:  # flat depth, unoptimised poses: nothing for the filler to match against
        poses, held = filler.hold_trajectory(state, n)
    seconds["filler"] = time.perf_counter() - t0
    t_total = time.perf_counter() - t_start
    t_first = seconds["first_step"]

    kf = jax.device_get(state.kf)
    k = int(kf.count)
    kf_frames = onp.asarray(kf.frame[:k])
    c2w = onp.asarray(lie.c2w_matrix_from_pose(jnp.asarray(poses)), onp.float64)
    metrics = {key: v.item() for key, v in jax.device_get(state.metrics).items()}
    metrics.update(
        num_frames=n,
        num_keyframes=k,
        filler_held=int(held.sum()),
        track_seconds=t_track,
        total_seconds=t_total,
        first_frame_seconds=t_first,
        fps=n / t_total,
        fps_after_first=(n - 1) / max(t_total - t_first, 1e-9),
        compilations=int(step._cache_size()),
        seconds=seconds,
    )
    return TrackResult(
        timestamps=stamps,
        c2w=c2w,
        kf_frames=kf_frames,
        kf_c2w=c2w[kf_frames],
        state=state,
        metrics=metrics,
    )
