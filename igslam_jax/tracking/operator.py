"""The update-operator interface: one factor graph, BA and covariance for two implementations.

The system must track well without DROID's learned weights (which cannot be shipped), so the
update operator is an interface; `cfg.tracking.update_operator` selects (statically):

* `matcher` (default, no weights): `igslam_jax.tracking.matcher` — correlation search + LK
  refinement on training-free features; no hidden state (`C_NET = 0`), no upsampling mask
  (depth maps are upsampled bilinearly), no depth damping (η = 0: BA's Levenberg–Marquardt
  term is relative to each depth's own information, where an absolute η from confidences held
  the depths of short-baseline keyframes near their start and let the scale drift). Its weights are
  multiplied by a Cauchy factor of each revision against the edge's median revision
  (`robust_weight`, `tracking.robust_k`, default 3): matcher outliers keep a high confidence
  otherwise, and BA would follow them.
* `droid`: the flax port of DROID (`igslam_jax.tracking.network`) with converted weights; the
  correlation pyramid of every edge is rebuilt from the stored `fnet` features at each call
  (as DROID does), hidden state per edge (C_NET = 128), convex upsampling mask per source frame.

Both return, for every edge (i → j) of a fixed-capacity list, a flow revision Δ (new BA target
`coords1 + Δ`), a 2-channel confidence weight, and per source frame the damping η and the
upsampling logits. Invalid edges are inert (Δ = 0, weight = 0, hidden state unchanged).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from igslam_jax.errors import UserError
from igslam_jax.geometry.camera import pixel_grid
from igslam_jax.tracking import corr, matcher, network, upsample

OPERATORS = ("matcher", "droid")
DROID_NET = 128  # GRU hidden / context channels
UPMASK = 576  # 9·8·8 convex-upsampling logits
ROBUST_FLOOR = 0.01  # grid px: smallest median revision of the robust reweighting


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class FrameFeatures:
    """What the operator needs of one frame (a leading KF or edge axis may be added).

    Shapes (grid h = H/8, w = W/8):
        fmap: matcher `MatcherFeatures`, or droid `fnet` features (h, w, 128).
        net: (h, w, C_NET) GRU hidden-state initialiser (droid tanh(cnet[:128]); matcher C = 0).
        inp: (h, w, C_NET) static context (droid relu(cnet[128:]); matcher C = 0).
    """

    fmap: Any
    net: jax.Array
    inp: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class UpdateOutput:
    """One operator application over E edges and N frame slots.

    Shapes:
        net: (E, h, w, C_NET) new hidden state per edge.
        delta: (E, h, w, 2) flow revision (grid px).
        weight: (E, h, w, 2) confidence in [0, 1].
        eta: (N, h, w) damping per source frame (value of frames with no valid edge: ignore).
        upmask: (N, h, w, 576) droid convex-upsampling logits; (N, h, w, 0) for the matcher.
    """

    net: jax.Array
    delta: jax.Array
    weight: jax.Array
    eta: jax.Array
    upmask: jax.Array


def check_params(kind: str, params: Any) -> None:
    """Host-side check that the droid operator was given its converted weights."""
    if kind == "droid" and params is None:
        raise UserError(
            "config key 'tracking.weights': the droid operator needs converted weights "
            "(igslam convert-weights droid.pth OUT)"
        )


def hidden_channels(kind: str) -> int:
    """C_NET of the operator's per-edge hidden state."""
    return DROID_NET if kind == "droid" else 0


def encode(kind: str, params: Any, image: jax.Array) -> FrameFeatures:
    """Per-frame features.

    Args:
        kind: static operator name.
        params: droid network parameters (unused by the matcher, may be None).
        image: (H, W, 3) float32 RGB in [0, 1].
    """
    h, w = image.shape[0] // 8, image.shape[1] // 8
    if kind == "droid":
        fmap = network.encode_features(params, image[None])[0]
        net, inp = network.encode_context(params, image[None])
        return FrameFeatures(fmap=fmap, net=net[0], inp=inp[0])
    return FrameFeatures(
        fmap=matcher.matcher_features(image),
        net=jnp.zeros((h, w, 0), image.dtype),
        inp=jnp.zeros((h, w, 0), image.dtype),
    )


def _take(tree: Any, idx: jax.Array) -> Any:
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def update(
    kind: str,
    params: Any,
    feats: FrameFeatures,
    net: jax.Array,
    ii: jax.Array,
    jj: jax.Array,
    coords1: jax.Array,
    target: jax.Array,
    valid: jax.Array,
    fresh: jax.Array | None = None,
    *,
    forward_backward: bool = False,
    robust_k: float = 0.0,
) -> UpdateOutput:
    """One application of the update operator on a fixed-capacity edge list.

    Args:
        kind: static operator name.
        params: droid parameters (None for the matcher).
        feats: `FrameFeatures` of N frame slots (leading axis N).
        net: (E, h, w, C_NET) hidden state per edge.
        ii, jj: (E,) int32 source / target slots in [0, N).
        coords1: (E, h, w, 2) current reprojection of the grid of ii into jj.
        target: (E, h, w, 2) previous BA target (droid motion input).
        valid: (E,) bool; invalid edges are inert.
        fresh: (E,) bool, default all: the edge's first update, whose `coords1` may be several
            grid pixels off (the matcher then searches from its coarsest pyramid level, later
            updates only refine; the droid operator ignores it).
        forward_backward: static; matcher forward-backward consistency weighting.
        robust_k: static; > 0 multiplies the matcher's weights by
            `robust_weight(delta, weight, robust_k)` (the droid weights are left as learned).

    Returns:
        `UpdateOutput` (shapes in its docstring).
    """
    n = feats.net.shape[0]
    ii = jnp.where(valid, ii, 0)
    jj = jnp.where(valid, jj, 0)
    coords1 = jnp.where(valid[:, None, None, None], coords1, 0.0)
    if kind == "droid":
        h, w = coords1.shape[1:3]
        pyr = corr.corr_pyramid(_take(feats.fmap, ii), _take(feats.fmap, jj))
        cr = corr.corr_lookup(pyr, coords1)
        motion = network.motion_features(pixel_grid(h, w, coords1.dtype), coords1, target)
        new_net, delta, weight, eta, upmask = network.apply_update(
            params, net, feats.inp[ii], cr, motion, ii, valid, n
        )
        return UpdateOutput(new_net, delta, weight, eta, upmask)
    delta, weight = matcher.matcher_update_edges(
        feats.fmap, ii, jj, coords1, valid, fresh, forward_backward=forward_backward
    )
    if robust_k > 0:
        weight = weight * robust_weight(delta, weight, robust_k)
    h, w = coords1.shape[1:3]
    eta = jnp.zeros((n, h, w), coords1.dtype)
    upmask = jnp.zeros((n, h, w, 0), coords1.dtype)
    return UpdateOutput(net, delta, weight, eta, upmask)


def robust_weight(delta: jax.Array, weight: jax.Array, k: float) -> jax.Array:
    """Cauchy factor 1 / (1 + (‖Δ‖ / c)²) per pixel, c = k · the edge's median ‖Δ‖.

    The median runs over the pixels with nonzero weight (floored at `ROBUST_FLOOR` grid px), so
    the factor is invariant to the overall size of the revisions (large right after a keyframe
    is added, small once BA has converged) and only singles out pixels far off the edge's
    consensus: matcher outliers whose target BA cannot reach.

    Args:
        delta: (E, h, w, 2) flow revisions (grid px); weight: (E, h, w, 2) confidences.
        k: static scale factor.

    Returns:
        (E, h, w, 1) factors in (0, 1], no gradient.
    """
    delta, weight = jax.lax.stop_gradient((delta, weight))
    norm = jnp.linalg.norm(delta, axis=-1)  # (E, h, w)
    e = norm.shape[0]
    used = (weight[..., 0] > 0).reshape(e, -1)
    ranked = jnp.sort(jnp.where(used, norm.reshape(e, -1), jnp.inf), axis=1)
    n = jnp.sum(used, axis=1, keepdims=True)
    mid = jnp.concatenate([(n - 1) // 2, n // 2], axis=1)  # the two middle ranks (numpy median)
    med = jnp.mean(jnp.take_along_axis(ranked, jnp.maximum(mid, 0), axis=1), axis=1)
    med = jnp.where(n[:, 0] > 0, med, ROBUST_FLOOR)
    c = k * jnp.maximum(med, ROBUST_FLOOR)[:, None, None]
    return (1.0 / (1.0 + (norm / c) ** 2))[..., None]


def motion_flow(
    kind: str,
    params: Any,
    feat_kf: FrameFeatures,
    feat_new: FrameFeatures,
    start: jax.Array | None = None,
):
    """Flow from the last keyframe to a new frame (the motion filter), from zero motion or from
    a predicted reprojection.

    Args:
        kind: static operator name.
        params: droid parameters (None for the matcher).
        feat_kf, feat_new: `FrameFeatures` of the last keyframe and the new frame (no batch axis).
        start: (h, w, 2) grid px, where each keyframe pixel is expected in the new frame
            (default: where it is in the keyframe, zero motion).

    Returns:
        delta (h, w, 2) grid px (the match is `start + delta`), weight (h, w, 2), and
        `matchable` (h, w, 2): the weight an exact match of each keyframe pixel would get (the
        matcher's texture factor; ones for droid, whose weights are learned), the yardstick of
        how much of the keyframe matched.
    """
    h, w = feat_kf.net.shape[:2]
    grid = pixel_grid(h, w)[None]
    coords = grid if start is None else start[None]
    one = jnp.ones((1,), bool)
    zero = jnp.zeros((1,), jnp.int32)
    add = lambda t: jax.tree_util.tree_map(lambda x: x[None], t)  # noqa: E731
    if kind == "droid":
        cr = corr.corr_lookup(corr.corr_pyramid(feat_kf.fmap[None], feat_new.fmap[None]), coords)
        motion = network.motion_features(grid, coords, coords)
        _, delta, weight, _, _ = network.apply_update(
            params, feat_kf.net[None], feat_kf.inp[None], cr, motion, zero, one, 1
        )
        return delta[0], weight[0], matchable(kind, feat_kf)
    delta, weight = matcher.matcher_update(add(feat_kf.fmap), add(feat_new.fmap), coords, one)
    return delta[0], weight[0], matchable(kind, feat_kf)


def matchable(kind: str, feats: FrameFeatures) -> jax.Array:
    """The weight an exact match of each grid pixel of a frame would get (h, w, 2).

    The yardstick for "how much of this frame was matched": the matcher's texture factor, or
    ones for droid (its weights are learned, with no separate texture term).

    Args:
        kind: static operator name.
        feats: one frame's `FrameFeatures` (no leading axis).
    """
    if kind == "droid":
        return jnp.ones((*feats.net.shape[:2], 2), feats.net.dtype)
    return matcher.texture_weight(feats.fmap)


LOST_MATCHED = 0.25  # `best_matched_share` below which a frame or keyframe is unmatched


def best_matched_share(
    weight: jax.Array, matchable: jax.Array, coords: jax.Array, used: jax.Array
) -> jax.Array:
    """The best matched share among a set of edges. An edge's share is the sum of its weights
    over the sum of what exact matches could get, both over the pixels that the current estimate
    puts inside the target frame (so it is at most 1).

    The best edge, not all of them pooled: a wrong pose or depth makes every edge fail, the one
    to the nearest keyframe included, while edges to far keyframes can fail with a right
    estimate (motion beyond the matcher's reach, occlusion) and would pull a well-matched frame
    under the threshold; a small overlap alone does not lower a share.

    Args:
        weight: (E, h, w, 2) the edges' confidence weights.
        matchable: (E, h, w, 2) `matchable` of each edge's source frame (or (1, h, w, 2),
            one frame for every edge).
        coords: (E, h, w, 2) the source pixels reprojected into the target frame (grid px).
        used: (E,) bool edges that count.

    Returns:
        () share in [0, 1] (0 when no edge is used).
    """
    h, w = coords.shape[1:3]
    x, y = coords[..., 0], coords[..., 1]
    inside = (x >= 0) & (x <= w - 1) & (y >= 0) & (y <= h - 1)  # the matcher may also
    # weight a pixel just outside; only in-view pixels count
    got = jnp.sum(jnp.where(inside, weight[..., 0], 0.0), axis=(1, 2))
    could = jnp.sum(jnp.where(inside, matchable[..., 0], 0.0), axis=(1, 2))
    return jnp.max(jnp.where(used, got / jnp.maximum(could, 1e-9), 0.0))


UPSAMPLERS = ("confidence", "guided", "bilinear")
CONFIDENCE_SPREAD = 3.0  # relative disparity std, in image medians, at which confidence is 1/2


def upsample_keyframes(
    disps: jax.Array,
    depth_var: jax.Array,
    images: jax.Array,
    upmask: jax.Array,
    mode: str = "confidence",
) -> tuple[jax.Array, jax.Array]:
    """Full-resolution disparity and depth variance of keyframes, upsampled with one set of
    weights.

    A droid mask (576 channels) upsamples both convexly (DROID). Without one, `mode` picks:
    "bilinear"; "confidence": `upsample.confidence_upsample` with each grid pixel's confidence
    1 / (1 + (r / (CONFIDENCE_SPREAD · median r))²), r = σ_d / d its relative disparity std
    (σ_d = σ_z d², so r = σ_z / z: unchanged by a global scale of the scene, and the median
    takes out the covariance's arbitrary absolute level); "guided": the same with the keyframe
    image as joint bilateral guide. These two average the disparity d and its std σ_d with the
    same weights and return σ²_z = σ_d² / d⁴ of the averages (a variance itself would be
    dominated by the 10¹⁰-times larger variance of a point no edge constrains, however small
    its weight).

    Args:
        disps: (N, h, w) grid disparity; depth_var: (N, h, w) its depth variance σ²_z.
        images: (N, 8h, 8w, 3) uint8 keyframe images (the "guided" guide).
        upmask: (N, h, w, 576) droid logits, or (N, h, w, 0).
        mode: static, one of `UPSAMPLERS`.

    Returns:
        (disps_up, depth_var_up), each (N, 8h, 8w).
    """
    if upmask.shape[-1] == UPMASK:
        return upsample.convex_upsample(disps, upmask), upsample.convex_upsample(depth_var, upmask)
    if mode == "bilinear":
        return upsample.bilinear_upsample(disps), upsample.bilinear_upsample(depth_var)
    rel = jnp.sqrt(jnp.maximum(depth_var, 0.0)) * jnp.abs(disps)
    med = jnp.median(rel.reshape(rel.shape[0], -1), axis=1)[:, None, None]
    conf = 1.0 / (1.0 + (rel / jnp.maximum(CONFIDENCE_SPREAD * med, 1e-30)) ** 2)
    guide = images.astype(jnp.float32) / 255.0 if mode == "guided" else None
    sigma_d = rel * jnp.abs(disps)
    up = upsample.confidence_upsample(jnp.stack([disps, sigma_d], -1), conf, guide)
    d_up = up[..., 0]
    return d_up, (up[..., 1] / jnp.maximum(d_up * d_up, 1e-12)) ** 2
