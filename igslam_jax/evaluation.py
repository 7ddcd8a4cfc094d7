"""Evaluation of every command's results, and the one `metrics.json` record they all write.

* `trajectory_metrics`: the ATE RMSE of every frame after the configured alignment (None, with
  the reason, when no alignment exists); `igslam run`, `track` and `eval` use it.
* `render_metrics`: renders the protocol's frames (every `eval.every`-th frame, keyframes
  skipped) from a map and scores them: PSNR (GT > 0), SSIM, LPIPS-Alex (when the `lpips` extra
  is installed and `eval.lpips` is on) and depth L1 in cm (per-frame mean-ratio scale, where
  ground-truth depth exists); it can save each render next to its ground truth as a PNG, and
  a depth-error image (rendered depth | ground truth | error) where ground-truth depth exists.
  `evaluate_map` scores given views the same way (ablations hold their frames as arrays).
* `keyframe_depth_metrics`: the tracker's keyframe depths (what the map is built from) against
  ground-truth depth.
* `metrics_json`: the record of `metrics.json`, the same common keys for every command.
* `write_plots`: the trajectory and the PSNR-per-frame curve.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import jax.numpy as jnp
import numpy as onp
from tqdm import tqdm

from igslam_jax.config import MappingConfig, SlamConfig
from igslam_jax.errors import UserError
from igslam_jax.eval.ate import EVAL_ALIGN, ate_rmse, check_alignment
from igslam_jax.eval.depth import depth_l1_cm
from igslam_jax.eval.image_metrics import psnr, ssim
from igslam_jax.eval.protocol import eval_frame_indices, summarize
from igslam_jax.io.atomic import write_bytes_atomic
from igslam_jax.io.plots import plot_per_frame, plot_trajectory
from igslam_jax.io.rundir import METRIC_KEYS, peak_rss_mb
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.sequence import render_frames

# capacity counters of the tracker and the mapper: `overflow` in metrics.json
OVERFLOW_KEYS = (
    "kf_overflow", "edge_overflow", "global_edge_overflow",
    "overflow_insert", "overflow_densify", "overflow_tile",
)  # fmt: skip
IMAGE_KEYS = ("psnr", "ssim", "lpips", "depth_l1_cm")


def split_overflow(counters: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(the capacity overflow counters among `counters`, the other entries)."""
    overflow = {k: v for k, v in counters.items() if k in OVERFLOW_KEYS}
    return overflow, {k: v for k, v in counters.items() if k not in OVERFLOW_KEYS}


def trajectory_metrics(c2w: onp.ndarray, gt_c2w: onp.ndarray | None, align: str) -> dict:
    """ATE RMSE (m) of every frame with a finite ground-truth pose, and the aligned positions.

    Args:
        c2w: (N, 4, 4) estimated camera->world; gt_c2w: (N, 4, 4) ground truth or None.
        align: sim3 | se3 | none.

    Returns:
        {"ate_rmse_m", "ate_scale", "aligned_xyz" (N, 3), "ate_error"}; ATE None without ground
        truth (or with fewer than 3 finite poses), and None with the reason in `ate_error` when
        no alignment exists (e.g. an estimate that never moved: its positions coincide).
    """
    check_alignment(align, EVAL_ALIGN)  # a config error, unlike the degenerate sets caught below
    est = onp.asarray(c2w, onp.float64)[:, :3, 3]
    out = {"ate_rmse_m": None, "ate_scale": None, "aligned_xyz": est, "ate_error": None}
    if gt_c2w is None:
        return out
    gt = onp.asarray(gt_c2w, onp.float64)
    ok = onp.all(onp.isfinite(gt.reshape(len(gt), -1)), axis=1)
    if ok.sum() < 3:
        return out
    try:
        rmse, _, (s, R, t) = ate_rmse(gt[ok, :3, 3], est[ok], align)
    except UserError as e:  # a degenerate point set: the run's other results still stand
        out["ate_error"] = str(e)
        return out
    out.update(ate_rmse_m=rmse, ate_scale=float(s), aligned_xyz=s * est @ R.T + t)
    return out


def _lpips_fn(cfg: SlamConfig) -> Callable | None:
    """`lpips_alex` when enabled and its weights are installed, else None."""
    if not cfg.eval.lpips:
        return None
    from igslam_jax.eval.lpips import load_params, lpips_alex

    try:
        load_params()
    except UserError:
        return None
    return lpips_alex


def _score(
    color: onp.ndarray,
    depth: onp.ndarray,
    gt: onp.ndarray,
    gt_depth: onp.ndarray | None,
    lpips_fn: Callable | None,
) -> dict[str, float | None]:
    """PSNR, SSIM, LPIPS and depth L1 (cm) of one render.

    Args:
        color: (H, W, 3) render in [0, 1]; depth: (H, W) rendered depth.
        gt: (H, W, 3) ground-truth image; gt_depth: (H, W) metres (0 / NaN / inf = missing)
            or None (no depth metric).
        lpips_fn: `lpips_alex` or None (no LPIPS).
    """
    row = {
        "psnr": float(psnr(jnp.asarray(color), jnp.asarray(gt))),
        "ssim": float(ssim(jnp.asarray(color), jnp.asarray(gt))),
        "lpips": None if lpips_fn is None else lpips_fn(color, gt),
        "depth_l1_cm": None,
    }
    if gt_depth is not None:
        gd = onp.nan_to_num(onp.asarray(gt_depth, onp.float32), nan=0.0, posinf=0.0)
        row["depth_l1_cm"] = float(depth_l1_cm(jnp.asarray(depth), jnp.asarray(gd)))
    return row


def _summary(rows: list[dict]) -> dict[str, float | None]:
    """Means of the image metrics over `rows` (None where no row has one), num_eval_frames."""
    summary = summarize([{k: r[k] for k in IMAGE_KEYS} for r in rows])
    return {**{k: summary.get(k) for k in IMAGE_KEYS}, "num_eval_frames": len(rows)}


def _save_pair(path: Path, render: onp.ndarray, gt: onp.ndarray) -> None:
    """Render | ground truth side by side as an 8-bit PNG."""
    pair = onp.concatenate([render, gt], axis=1)
    u8 = onp.round(onp.clip(pair, 0.0, 1.0) * 255.0).astype(onp.uint8)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(u8, cv2.COLOR_RGB2BGR))
    if ok:
        write_bytes_atomic(path, buf.tobytes())


DEPTH_ERROR_RANGE_M = 0.2  # error at which the depth-error image saturates


def _colormap(x: onp.ndarray, lo: float, hi: float, cmap: int) -> onp.ndarray:
    """(H, W) values -> (H, W, 3) uint8 BGR through an OpenCV colormap over [lo, hi]."""
    t = onp.clip((x - lo) / max(hi - lo, 1e-9), 0.0, 1.0)
    return cv2.applyColorMap(onp.round(t * 255.0).astype(onp.uint8), cmap)


def _save_depth_error(path: Path, depth: onp.ndarray, gt_depth: onp.ndarray) -> None:
    """Rendered depth | ground truth | |error| as an 8-bit PNG.

    The rendered depth is scaled as `depth_l1_cm` scores it (mean(gt) / mean(rendered)); both
    depths share a colormap over [0, max gt], the error (magma) saturates at
    `DEPTH_ERROR_RANGE_M`; pixels without ground truth are black.
    """
    gt = onp.nan_to_num(onp.asarray(gt_depth, onp.float32), nan=0.0, posinf=0.0)
    d = onp.asarray(depth, onp.float32)
    d = d * (gt.mean() / max(float(d.mean()), 1e-9))
    has = (gt > 0.01)[..., None]
    top = float(gt.max()) if has.any() else 1.0
    parts = [
        _colormap(d, 0.0, top, cv2.COLORMAP_TURBO),
        _colormap(gt, 0.0, top, cv2.COLORMAP_TURBO) * has,
        _colormap(onp.abs(d - gt), 0.0, DEPTH_ERROR_RANGE_M, cv2.COLORMAP_MAGMA) * has,
    ]
    ok, buf = cv2.imencode(".png", onp.concatenate(parts, axis=1))
    if ok:
        write_bytes_atomic(path, buf.tobytes())


def render_metrics(
    gaussians: GaussianBuffer,
    dataset,
    w2c: onp.ndarray,
    keyframes: Iterable[int],
    cfg: SlamConfig,
    *,
    skip: Iterable[int] = (),
    render_dir: str | Path | None = None,
    progress: str | None = None,
) -> tuple[dict, list[dict]]:
    """Render and score the protocol's frames (every `eval.every`-th, keyframes left out); an
    empty map (no valid Gaussian) renders nothing and scores no frame.

    Args:
        gaussians: the map.
        dataset: the `Dataset` (ground-truth images and depths).
        w2c: (N, 4, 4) world->camera pose of every frame of the dataset (estimated or GT).
        keyframes: frame indices of the keyframes (left out when `eval.skip_keyframes`).
        cfg: config (camera working size, mapping render settings, eval protocol).
        skip: frame indices to leave out as well (e.g. unreadable frames).
        render_dir: folder for `frame%06d.png` (render | GT) and, with ground-truth depth,
            `frame%06d_depth.png` (`_save_depth_error`); None = no images.
        progress: the label of a tqdm bar over the frames; None = no bar.

    Returns:
        (summary {psnr, ssim, lpips, depth_l1_cm, num_eval_frames}, per-frame dicts with "frame").
    """
    if not bool(jnp.any(gaussians.valid)):  # nothing to render
        return _summary([]), []
    skip = set(skip)
    frames = eval_frame_indices(
        len(dataset), keyframes, every=cfg.eval.every, skip_keyframes=cfg.eval.skip_keyframes
    )
    H, W = cfg.camera.H_out, cfg.camera.W_out
    lp = _lpips_fn(cfg)
    if render_dir is not None:
        Path(render_dir).mkdir(parents=True, exist_ok=True)
    per_frame = []
    todo = [i for i in frames if i not in skip]
    for i in tqdm(todo, desc=progress, unit="frame", disable=progress is None):
        frame = dataset[i]
        intr = onp.asarray(frame.intrinsics, onp.float32)
        cols, deps = render_frames(gaussians, w2c[i : i + 1], intr, cfg.mapping, H, W)
        gt = onp.asarray(frame.image, onp.float32)
        per_frame.append({"frame": i, **_score(cols[0], deps[0], gt, frame.gt_depth, lp)})
        if render_dir is not None:
            _save_pair(Path(render_dir) / f"frame{i:06d}.png", cols[0], gt)
            if frame.gt_depth is not None:
                _save_depth_error(
                    Path(render_dir) / f"frame{i:06d}_depth.png", deps[0], frame.gt_depth
                )
    return _summary(per_frame), per_frame


def evaluate_map(
    gaussians: GaussianBuffer,
    images: onp.ndarray,
    depths: onp.ndarray,
    viewmats: onp.ndarray,
    intrinsics: onp.ndarray,
    cfg: MappingConfig,
) -> dict[str, float | None]:
    """Mean PSNR, SSIM and depth L1 (cm) of the map seen from the given views (no LPIPS).

    Args:
        gaussians: the map.
        images: (N, H, W, 3) ground truth; depths: (N, H, W) GT depth (0 = missing).
        viewmats: (N, 4, 4) world -> camera; intrinsics: (4,).
        cfg: mapping config (render settings).

    Returns:
        {psnr, ssim, lpips (None), depth_l1_cm, num_eval_frames}.
    """
    h, w = images.shape[1:3]
    cols, deps = render_frames(gaussians, viewmats, intrinsics, cfg, h, w)
    rows = [_score(*v, None) for v in zip(cols, deps, images, depths, strict=True)]
    return _summary(rows)


def keyframe_depth_metrics(
    disps_up: onp.ndarray,
    depth_cov_up: onp.ndarray,
    kf_frames: onp.ndarray,
    dataset,
    scale: float,
) -> dict[str, float]:
    """Keyframe depth accuracy and the covariance/error rank correlation against GT depth.

    Args:
        disps_up: (K, H, W) upsampled keyframe disparity; depth_cov_up: (K, H, W) its depth
            variance; kf_frames: (K,) frame index of each keyframe.
        dataset: the frames (`gt_depth`).
        scale: the ATE's Sim(3) scale (applied to the estimated depth).

    Returns:
        {kf_depth_rel_median, kf_depth_rel_mean (median and mean of |s z - z_gt| / z_gt over
        the pixels with GT depth), kf_depth_l1_cm (the map's `depth_l1_cm` of s z: the same
        clamped, per-frame-scaled L1, averaged over keyframes, to compare with the rendered
        map's), kf_depth_cov_spearman (rank correlation of the variance with |s z - z_gt|)};
        {} when a keyframe has no GT depth.
    """
    from scipy.stats import spearmanr

    rel, err, var, l1 = [], [], [], []
    for slot, f in enumerate(kf_frames):
        gt = dataset[int(f)].gt_depth
        if gt is None:
            return {}
        gt = onp.nan_to_num(onp.asarray(gt, onp.float32), nan=0.0, posinf=0.0)
        z = scale / onp.maximum(disps_up[slot], 1e-6)
        ok = (gt > 0) & onp.isfinite(z)
        rel.append(onp.abs(z[ok] - gt[ok]) / gt[ok])
        err.append(onp.abs(z[ok] - gt[ok]))
        var.append(depth_cov_up[slot][ok])
        l1.append(float(depth_l1_cm(jnp.asarray(z, jnp.float32), jnp.asarray(gt))))
    if not rel:
        return {}
    rho = spearmanr(onp.concatenate(var), onp.concatenate(err)).statistic
    rel = onp.concatenate(rel)
    return {
        "kf_depth_rel_median": float(onp.median(rel)),
        "kf_depth_rel_mean": float(onp.mean(rel)),
        "kf_depth_l1_cm": float(onp.mean(l1)),
        "kf_depth_cov_spearman": float(rho),
    }


def metrics_json(
    *,
    num_frames: int,
    fps: float | None = None,
    num_keyframes: int | None = None,
    num_gaussians: int | None = None,
    overflow: dict[str, int] | None = None,
    trajectory: dict | None = None,
    images: dict | None = None,
    **extras: Any,
) -> dict[str, Any]:
    """The `metrics.json` record of every command: the common keys (`METRIC_KEYS`, in that
    order, null where a value does not apply to the command), then the command's own keys.

    Args:
        num_frames, fps, num_keyframes, num_gaussians: the run's sizes and speed.
        overflow: capacity overflow counters (`split_overflow`).
        trajectory: `trajectory_metrics` (ate_rmse_m; ate_scale and ate_error follow as extras);
            None = no trajectory was evaluated.
        images: a `render_metrics` summary (psnr, ssim, lpips, depth_l1_cm; num_eval_frames
            follows as an extra); None = nothing was rendered.
        extras: the command's own keys (counters, timings, per-frame metrics, ...).
    """
    record: dict[str, Any] = dict.fromkeys(METRIC_KEYS)
    record.update(
        fps=fps,
        num_frames=num_frames,
        num_keyframes=num_keyframes,
        num_gaussians=num_gaussians,
        peak_rss_mb=round(peak_rss_mb(), 1),
        overflow=overflow,
    )
    if trajectory is not None:
        record["ate_rmse_m"] = trajectory["ate_rmse_m"]
        record.update(ate_scale=trajectory["ate_scale"], ate_error=trajectory["ate_error"])
    if images is not None:
        record.update({k: images[k] for k in IMAGE_KEYS})
        record["num_eval_frames"] = images["num_eval_frames"]
    return {**record, **extras}


def write_plots(
    out: str | Path,
    *,
    per_frame: list[dict] | None = None,
    est_xyz: onp.ndarray | None = None,
    gt_c2w: onp.ndarray | None = None,
    keyframes=(),
) -> None:
    """`psnr_per_frame.png` when `per_frame` is given and `trajectory.png` when `est_xyz` (N, 3)
    is (against the ground-truth positions of `gt_c2w` (N, 4, 4), keyframes marked)."""
    out = Path(out)
    if per_frame is not None:
        plot_per_frame(
            out / "psnr_per_frame.png",
            [r["frame"] for r in per_frame],
            [r["psnr"] for r in per_frame],
            "PSNR [dB]",
            "PSNR of the evaluation frames",
        )
    if est_xyz is not None:
        gt_xyz = None if gt_c2w is None else onp.asarray(gt_c2w)[:, :3, 3]
        kf = onp.asarray(list(keyframes), int)
        plot_trajectory(out / "trajectory.png", est_xyz, gt_xyz, est_xyz[kf] if len(kf) else None)
