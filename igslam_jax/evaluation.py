"""Host-side evaluation shared by `igslam map`, `igslam run` and `igslam eval`.

`render_metrics` renders the evaluation frames (every `eval.every`-th frame, keyframes skipped,
specs/mapping.md 12.12) from the map and scores them: PSNR (GT > 0), SSIM, LPIPS-Alex (when the
`lpips` extra is installed and `eval.lpips` is on) and depth L1 in cm (per-frame mean-ratio
scale, where ground-truth depth exists). It can save each render next to its ground truth as a
PNG. `trajectory_metrics` gives the ATE RMSE of every frame after the configured alignment.
`write_plots` draws the trajectory and the PSNR-per-frame curve.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import jax.numpy as jnp
import numpy as onp

from igslam_jax.config import SlamConfig
from igslam_jax.errors import UserError
from igslam_jax.eval.ate import EVAL_ALIGN, ate_rmse, check_alignment
from igslam_jax.eval.depth import depth_l1_cm
from igslam_jax.eval.image_metrics import psnr, ssim
from igslam_jax.eval.protocol import eval_frame_indices, summarize
from igslam_jax.io.plots import plot_per_frame, plot_trajectory
from igslam_jax.io.rundir import write_bytes_atomic
from igslam_jax.mapping.sequence import render_frames


def evaluation_frames(cfg: SlamConfig, num_frames: int, keyframes) -> list[int]:
    """Indices of the frames to score (every `eval.every`-th, keyframes left out)."""
    return eval_frame_indices(
        num_frames, keyframes, every=cfg.eval.every, skip_keyframes=cfg.eval.skip_keyframes
    )


def _lpips_fn(cfg: SlamConfig):
    """`lpips_alex` when enabled and its weights are installed, else None."""
    if not cfg.eval.lpips:
        return None
    from igslam_jax.eval.lpips import load_params, lpips_alex

    try:
        load_params()
    except UserError:
        return None
    return lpips_alex


def _save_pair(path: Path, render: onp.ndarray, gt: onp.ndarray) -> None:
    """Render | ground truth side by side as an 8-bit PNG."""
    pair = onp.concatenate([render, gt], axis=1)
    u8 = onp.round(onp.clip(pair, 0.0, 1.0) * 255.0).astype(onp.uint8)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(u8, cv2.COLOR_RGB2BGR))
    if ok:
        write_bytes_atomic(path, buf.tobytes())


def render_metrics(
    mapper_state,
    dataset,
    frame_ids: list[int],
    w2c: onp.ndarray,
    cfg: SlamConfig,
    *,
    render_dir: str | Path | None = None,
) -> tuple[dict, list[dict]]:
    """Render and score the evaluation frames.

    Args:
        mapper_state: a `MapperState` (its `gaussians` are rendered).
        dataset: the `Dataset` (ground-truth images and depths).
        frame_ids: frames to score.
        w2c: (N, 4, 4) world->camera pose of every frame of the dataset (estimated or GT).
        cfg: config (camera working size, mapping render settings, eval switches).
        render_dir: folder for `frame%06d.png` (render | GT); None = no images.

    Returns:
        (summary {psnr, ssim, lpips, depth_l1_cm, num_eval_frames}, per-frame dicts with "frame").
    """
    H, W = cfg.camera.H_out, cfg.camera.W_out
    lp = _lpips_fn(cfg)
    if render_dir is not None:
        Path(render_dir).mkdir(parents=True, exist_ok=True)
    per_frame = []
    for i in frame_ids:
        frame = dataset[i]
        intr = onp.asarray(frame.intrinsics, onp.float32)
        cols, deps = render_frames(mapper_state, w2c[i : i + 1], intr, cfg.mapping, H, W)
        col, dep = cols[0], deps[0]
        gt = onp.asarray(frame.image, onp.float32)
        row = {
            "frame": i,
            "psnr": float(psnr(jnp.asarray(col), jnp.asarray(gt))),
            "ssim": float(ssim(jnp.asarray(col), jnp.asarray(gt))),
            "lpips": None if lp is None else lp(col, gt),
            "depth_l1_cm": None,
        }
        if frame.gt_depth is not None:
            gd = onp.nan_to_num(onp.asarray(frame.gt_depth, onp.float32), nan=0.0, posinf=0.0)
            row["depth_l1_cm"] = float(depth_l1_cm(jnp.asarray(dep), jnp.asarray(gd)))
        per_frame.append(row)
        if render_dir is not None:
            _save_pair(Path(render_dir) / f"frame{i:06d}.png", col, gt)
    summary = summarize([{k: v for k, v in r.items() if k != "frame"} for r in per_frame])
    for k in ("psnr", "ssim", "lpips", "depth_l1_cm"):
        summary.setdefault(k, None)
    return summary, per_frame


def trajectory_metrics(c2w: onp.ndarray, gt_c2w: onp.ndarray | None, align: str) -> dict:
    """ATE RMSE (m) of every frame with a finite ground-truth pose, and the aligned positions.

    Args:
        c2w: (N, 4, 4) estimated camera->world; gt_c2w: (N, 4, 4) ground truth or None.
        align: sim3 | se3 | none.

    Returns:
        {"ate_rmse_m", "ate_scale", "aligned_xyz" (N, 3), "ate_error"}; ATE None without ground
        truth, and None with the reason in `ate_error` when no alignment exists (e.g. an
        estimate that never moved: its positions coincide).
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


def write_plots(
    out: str | Path,
    per_frame: list[dict],
    *,
    est_xyz: onp.ndarray | None = None,
    gt_c2w: onp.ndarray | None = None,
    keyframes=(),
) -> None:
    """`psnr_per_frame.png` and, when `est_xyz` (N, 3) is given, `trajectory.png`."""
    out = Path(out)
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
