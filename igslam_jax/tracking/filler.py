"""Trajectory filler: poses of the non-keyframes after tracking, as DROID's `PoseTrajectoryFiller`.

For every frame t with bracketing keyframes k0 (last keyframe at or before t) and k1 (first
after t; k0 when t is past the last keyframe):

1. initial pose by SE3 interpolation `exp(s·log(G_k1 G_k0⁻¹))·G_k0`, s = (t − t0)/(t1 − t0 + 1e-3),
   or past the last keyframe by constant velocity (`extrapolate`);
2. edges k0 → t and k1 → t with the keyframes' depths, the frame's own features;
3. `filler_iters` operator steps, each followed by `ba_iters` motion-only GN iterations on the
   frame's pose alone (keyframes fixed), each residual weighted by how well the keyframe's
   edges measured its depth (`depth_marginal_weight`);
4. if even the frame's best edge then matches under `operator.LOST_MATCHED` of what it could
   (`operator.best_matched_share`, as a new keyframe's lost test; the camera turned to where the
   keyframes see nothing, or the frame is blurred or blank), the frame keeps the step-1 guess
   and is counted as held: a pose fitted to unmatched flow can land anywhere.

Frames are processed in chunks of `CHUNK` (one compiled program for every chunk; the last chunk
is padded). Keyframes keep their buffer pose. Host side: `fill_trajectory` reads the
non-keyframes again from the dataset, the next chunk's images while the device fills the
current one. A tracker that never initialised has nothing to match against (flat depth,
unoptimised poses): `hold_trajectory` gives every frame its last keyframe's pose instead.
"""

from __future__ import annotations

import functools
import threading
from typing import Any

import jax
import jax.numpy as jnp
import numpy as onp
from tqdm import tqdm

from igslam_jax.config import Hyper, SlamConfig
from igslam_jax.geometry import lie, projective
from igslam_jax.tracking import ba, operator
from igslam_jax.tracking.state import KeyframeBuffer

CHUNK = 16


def bracket(kf: KeyframeBuffer, t: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Keyframe slots around frame index t and the interpolation fraction.

    Args:
        kf: keyframe buffer (`frame` in temporal order over slots 0..count-1).
        t: () int32 frame index.

    Returns:
        k0, k1 () int32 slots and s () float in [0, 1).
    """
    slots = jnp.arange(kf.frame.shape[0])
    before = kf.valid & (kf.frame <= t)
    after = kf.valid & (kf.frame > t)
    k0 = jnp.max(jnp.where(before, slots, 0))
    k1 = jnp.where(jnp.any(after), jnp.min(jnp.where(after, slots, kf.frame.shape[0])), k0)
    f0 = kf.frame[k0].astype(jnp.float32)
    f1 = kf.frame[k1].astype(jnp.float32)
    s = jnp.where(k1 == k0, 0.0, (t - f0) / (f1 - f0 + 1e-3))
    return k0, k1, jnp.clip(s, 0.0, 1.0)


def extrapolate(kf: KeyframeBuffer, k0: jax.Array, t: jax.Array) -> jax.Array:
    """Pose guess (7,) for frame t past keyframe slot k0: constant velocity from the keyframe
    before k0, `exp(r · log(G_k0 G_prev⁻¹)) · G_k0` with r = (t − f_k0) / (f_k0 − f_prev),
    at most one keyframe interval ahead (r ≤ 1); G_k0 itself when k0 is the first keyframe."""
    prev = jnp.maximum(k0 - 1, 0)
    f0, fp = kf.frame[k0].astype(jnp.float32), kf.frame[prev].astype(jnp.float32)
    r = jnp.where(k0 > 0, jnp.clip((t - f0) / jnp.maximum(f0 - fp, 1.0), 0.0, 1.0), 0.0)
    return lie.interpolate(kf.poses[prev], kf.poses[k0], 1.0 + r)


def guess(kf: KeyframeBuffer, t: jax.Array) -> jax.Array:
    """The unrefined pose (7,) of frame t: SE3 interpolation between its bracketing keyframes,
    or past the last keyframe `extrapolate`."""
    k0, k1, s = bracket(kf, t)
    inside = lie.interpolate(kf.poses[k0], kf.poses[k1], s)
    return jnp.where(k1 == k0, extrapolate(kf, k0, t), inside)


def depth_marginal_weight(weight: jax.Array, jz: jax.Array, info: jax.Array) -> jax.Array:
    """Confidence of a flow residual for a pose-only fit that holds uncertain source depths.

    A source depth d known with information I (`KeyframeBuffer.disp_info`) moves its
    reprojection by ∂x/∂d · δd with variance ‖∂x/∂d‖²/I, which adds to the flow's own variance
    1/(0.001·w) (BA's weight scale): w' = w / (1 + 0.001·w·‖∂x/∂d‖²/I), isotropic, so on the
    safe side across the epipolar line too. A depth no edge has measured (I = 0: say where the
    keyframe's frontend edges left the view) then carries no weight, however well its pixel
    matches: its guessed depth would pull the pose to a wrong minimum (on a 640×480 TUM
    sequence: the rotation right and a few per cent of the translation).

    Args:
        weight: (E, h, w, 2) confidences in [0, 1].
        jz: (E, h, w, 2) ∂x/∂d of each edge's source depth (`projective.reproject`).
        info: (E, h, w) information of each edge's source depth.
    """
    spread = ba.WEIGHT_SCALE * weight * jnp.sum(jz**2, axis=-1, keepdims=True)
    return weight / (1.0 + spread / jnp.maximum(info[..., None], 1e-12))


def fill_frame(
    kf: KeyframeBuffer,
    feats: operator.FrameFeatures,
    t: jax.Array,
    params: Any,
    hyper: Hyper,
    *,
    cfg: SlamConfig,
) -> tuple[jax.Array, jax.Array]:
    """World→camera pose (7,) of frame t with features `feats` (no leading axis), refined from
    the guess, and the best matched share () of its edges at that pose."""
    tc = cfg.tracking
    k0, k1, _ = bracket(kf, t)
    pose0 = guess(kf, t)
    poses = jnp.stack([kf.poses[k0], kf.poses[k1], pose0])
    h, w = kf.disps.shape[1:]
    disps = jnp.stack([kf.disps[k0], kf.disps[k1], jnp.ones((h, w), kf.disps.dtype)])
    take = lambda x: jnp.stack([x[k0], x[k1]])  # noqa: E731
    three = jax.tree_util.tree_map(
        lambda kx, fx: jnp.concatenate([take(kx), fx[None]]), kf.features, feats
    )
    ii = jnp.asarray([0, 1], jnp.int32)
    jj = jnp.asarray([2, 2], jnp.int32)
    valid = jnp.stack([jnp.ones((), bool), k1 != k0])
    fixed = jnp.asarray([True, True, False])
    eta = jnp.ones((3, h, w), kf.disps.dtype)
    net = three.net[ii]
    target = projective.reproject(poses, disps, kf.intrinsics, ii, jj).coords

    info = jnp.stack([kf.disp_info[k0], kf.disp_info[k1]])

    def body(carry, step):
        poses, net, target, _ = carry
        rp = projective.reproject(poses, disps, kf.intrinsics, ii, jj, jacobians=True)
        coords1 = rp.coords
        out = operator.update(
            tc.update_operator, params, three, net, ii, jj, coords1, target, valid,
            jnp.full(valid.shape, step == 0), forward_backward=tc.matcher_fb,
            robust_k=tc.robust_k,
        )  # fmt: skip
        target = coords1 + out.delta
        wgt = depth_marginal_weight(out.weight, rp.Jz, info)
        problem = ba.Problem(poses, disps, kf.intrinsics, ii, jj, target, wgt, eta, valid, fixed)
        poses, _, _ = ba.ba(problem, hyper.ba_lm, hyper.ba_ep, iters=tc.ba_iters, motion_only=True)
        return (poses, out.net, target, out.weight), None

    weight = jnp.zeros((2, h, w, 2), kf.disps.dtype)
    init = (poses, net, target, weight)
    (poses, _, _, weight), _ = jax.lax.scan(body, init, jnp.arange(tc.filler_iters))
    coords = projective.reproject(poses, disps, kf.intrinsics, ii, jj).coords
    sources = jax.tree_util.tree_map(lambda x: x[:2], three)  # the two keyframes
    matchable = jax.vmap(lambda f: operator.matchable(tc.update_operator, f))(sources)
    share = operator.best_matched_share(weight, matchable, coords, valid)
    pose = poses[2]
    return jnp.where(jnp.all(jnp.isfinite(pose)), pose, pose0), share


@functools.partial(jax.jit, static_argnames="cfg")
def fill_chunk(
    kf: KeyframeBuffer,
    images: jax.Array,
    frames: jax.Array,
    params: Any,
    hyper: Hyper,
    *,
    cfg: SlamConfig,
) -> jax.Array:
    """Poses of a chunk of frames.

    Args:
        kf: final keyframe buffer.
        images: (F, H, W, 3) float32 RGB in [0, 1].
        frames: (F,) int32 frame indices.
        params, hyper, cfg: as `track.track_step`.

    Returns:
        (F, 7) world→camera poses and (F,) bool `held`: the frame kept its guess (step 4).
    """
    kind = cfg.tracking.update_operator

    def one(image, t):
        image = jnp.clip(jnp.nan_to_num(image, nan=0.0), 0.0, 1.0)
        feats = operator.encode(kind, params, image)
        pose, share = fill_frame(kf, feats, t, params, hyper, cfg=cfg)
        held = share <= operator.LOST_MATCHED
        return jnp.where(held, guess(kf, t), pose), held

    return jax.lax.map(lambda a: one(*a), (images, frames))


def precompile(
    kf: KeyframeBuffer,
    params: Any,
    hyper: Hyper,
    *,
    cfg: SlamConfig,
    stop: threading.Event | None = None,
) -> None:
    """Compile `fill_chunk` for this buffer's shapes without running it (`precompile.Precompile`
    runs it in a thread while tracking does); `kf`, `params`, `hyper` may be
    `jax.ShapeDtypeStruct` trees. Nothing is compiled once `stop` is set."""
    if stop is not None and stop.is_set():
        return
    h, w = cfg.camera.H_out, cfg.camera.W_out
    images = jax.ShapeDtypeStruct((CHUNK, h, w, 3), jnp.float32)
    frames = jax.ShapeDtypeStruct((CHUNK,), jnp.int32)
    fill_chunk.lower(kf, images, frames, params, hyper, cfg=cfg).compile()


def fill_trajectory(
    state, dataset, params: Any, hyper: Hyper, *, cfg: SlamConfig, progress: bool = False
) -> tuple[onp.ndarray, onp.ndarray]:
    """World→camera poses (N, 7) of every frame of `dataset` (host loop over chunks), and (N,)
    bool `held`: the frames whose edges did not match, which kept their guess.

    Keyframes take their buffer pose; only the other frames are read again and filled. The
    images of the next chunk are read while the device fills the current one. `progress`
    shows a tqdm bar over the filled frames.
    """
    n = len(dataset)
    out = onp.zeros((n, 7), onp.float32)
    held = onp.zeros(n, bool)
    valid, kf_frame, kf_poses = jax.device_get((state.kf.valid, state.kf.frame, state.kf.poses))
    out[kf_frame[valid]] = kf_poses[valid]
    todo = sorted(set(range(n)) - set(kf_frame[valid].tolist()))
    H, W = cfg.camera.H_out, cfg.camera.W_out
    chunks = [todo[start : start + CHUNK] for start in range(0, len(todo), CHUNK)]

    def read(idx: list[int]) -> onp.ndarray:
        images = onp.zeros((CHUNK, H, W, 3), onp.float32)
        for k, i in enumerate(idx):
            images[k] = dataset[i].image
        return images

    bar = tqdm(total=len(todo), desc="filler", unit="frame", disable=not progress or not todo)
    images = read(chunks[0]) if chunks else None
    for c, idx in enumerate(chunks):
        frames = onp.asarray(idx + [idx[-1]] * (CHUNK - len(idx)), onp.int32)
        poses, kept = fill_chunk(state.kf, images, frames, params, hyper, cfg=cfg)  # dispatched
        if c + 1 < len(chunks):
            images = read(chunks[c + 1])  # while the device fills this chunk
        out[idx] = onp.asarray(poses)[: len(idx)]
        held[idx] = onp.asarray(kept)[: len(idx)]
        bar.update(len(idx))
    bar.close()
    return out, held


def hold_trajectory(state, n: int) -> tuple[onp.ndarray, onp.ndarray]:
    """World→camera poses (N, 7): every frame takes the pose of its last keyframe at or before
    it (the first keyframe's before that), with no refinement; for a tracker that never
    initialised, whose flat depths and unoptimised poses give the filler nothing to match.
    Also (N,) bool `held`, as `fill_trajectory`'s: every frame but the keyframes."""
    valid, kf_frame, kf_poses = jax.device_get((state.kf.valid, state.kf.frame, state.kf.poses))
    frames, poses = kf_frame[valid], kf_poses[valid]
    held = ~onp.isin(onp.arange(n), frames)
    if len(frames) == 0:
        return onp.asarray(lie.identity_poses(n)), held
    order = onp.argsort(frames)
    frames, poses = frames[order], poses[order]
    slot = onp.clip(onp.searchsorted(frames, onp.arange(n), side="right") - 1, 0, None)
    return onp.asarray(poses[slot], onp.float32), held
