"""Global bundle adjustment over every keyframe (GO-SLAM / IG-SLAM `dense_ba`), DROID's backend.

Where the frontend only optimises a window of recent keyframes, the backend rebuilds a
flow-distance graph over the whole keyframe buffer (`graph.global_edges`) and runs the update
operator and dense BA on all KF_MAX slots, to correct the drift the window cannot see.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from igslam_jax.config import Hyper, SlamConfig
from igslam_jax.geometry import projective
from igslam_jax.tracking import ba, operator
from igslam_jax.tracking.frontend import bundle_adjust, depth_damping
from igslam_jax.tracking.graph import global_edges
from igslam_jax.tracking.state import TrackerState


def global_ba(state: TrackerState, params: Any, hyper: Hyper, *, cfg: SlamConfig) -> TrackerState:
    """GO-SLAM/IG-SLAM `dense_ba` over every keyframe: a fresh flow-distance graph (at most
    `(radius + 2)·2·count` edges, `global_e_max` slots), `global_iters` operator steps with
    `ba_iters` GN iterations each on all KF_MAX slots (damping `Hyper.global_lm/ep`).
    Every edge is refined from its current reprojection (never `fresh`): the graph only joins
    keyframes whose estimates already overlap, and the coarse pyramid levels would move
    correctly matched pixels by the misalignment of their surroundings (on a 300-frame EuRoC
    V1_02 window a fresh first step took the keyframe ATE from 0.47 to 4.5 cm).

    Skipped (state unchanged) when the graph has fewer than 3 edges. Depth covariances are not
    recomputed (as IG-SLAM); upsampled disparities are.
    """
    tc = cfg.tracking
    kind = tc.update_operator
    kf = state.kf
    n = kf.poses.shape[0]
    ii, jj, valid, gm = global_edges(
        kf.poses, kf.disps, kf.intrinsics, kf.valid, tc.beta, tc.backend_thresh,
        e_max=tc.global_e_max, radius=tc.backend_radius, nms=tc.backend_nms,
    )  # fmt: skip
    dropped = gm["n_dropped"]
    target = projective.reproject(kf.poses, kf.disps, kf.intrinsics, ii, jj).coords
    weight = jnp.zeros_like(target)
    net = kf.features.net[ii]
    fixed = (jnp.arange(n) < tc.fix_gauge) | ~kf.valid

    def body(carry, _):
        poses, disps, damping, target, weight, net = carry
        coords1 = projective.reproject(poses, disps, kf.intrinsics, ii, jj).coords
        out = operator.update(
            kind, params, kf.features, net, ii, jj, coords1, target, valid,
            jnp.zeros(valid.shape, bool), forward_backward=tc.matcher_fb,
            robust_k=tc.robust_k,
        )  # fmt: skip
        v4 = valid[:, None, None, None]
        target = jnp.where(v4, coords1 + out.delta, target)
        weight = jnp.where(v4, out.weight, weight)
        is_src = jnp.zeros((n,), bool).at[ii].max(valid)
        damping = jnp.where(is_src[:, None, None], out.eta, damping)
        eta = depth_damping(damping)
        problem = ba.Problem(poses, disps, kf.intrinsics, ii, jj, target, weight, eta, valid, fixed)
        poses, disps, m = bundle_adjust(problem, hyper.global_lm, hyper.global_ep, cfg=cfg)
        return (poses, disps, damping, target, weight, out.net), (m["ill_conditioned"], out.upmask)

    init = (kf.poses, kf.disps, kf.damping, target, weight, net)
    (poses, disps, damping, *_), (ill, upmasks) = jax.lax.scan(
        body, init, jnp.arange(tc.global_iters)
    )
    run = ~gm["too_few"]
    ok = run & jnp.all(jnp.isfinite(poses)) & jnp.all(jnp.isfinite(disps))
    keep = kf.valid[:, None, None]
    disps_up, _ = operator.upsample_keyframes(
        disps, kf.depth_cov, kf.images, upmasks[-1], tc.upsample
    )
    disps_up = jnp.where(keep, disps_up, kf.disps_up)
    new_kf = dataclasses.replace(kf, poses=poses, disps=disps, damping=damping, disps_up=disps_up)
    kf = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), new_kf, kf)
    met = dict(state.metrics)
    met["global_ba_runs"] = met["global_ba_runs"] + ok.astype(jnp.int32)
    met["global_edge_overflow"] = met["global_edge_overflow"] + dropped
    met["ill_conditioned"] = met["ill_conditioned"] + jnp.any(ill & ok).astype(jnp.int32)
    return dataclasses.replace(state, kf=kf, metrics=met)
