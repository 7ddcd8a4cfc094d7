"""`igslam track [--data PATH] [--config FILE] [--out DIR] [--set k=v]`: tracking only.

Writes to the run directory:
* `trajectory.txt`: every frame, TUM format (`t tx ty tz qx qy qz qw`, camera→world);
* `keyframes.txt`: the keyframes, same format;
* `trajectory.png`: top view of the estimate (Sim(3)-aligned when ground truth exists) against
  the ground truth;
* `metrics.json`: DESIGN §7 keys (`ate_rmse_m` Sim(3)-aligned when ground truth exists, `fps`,
  `num_frames`, `num_keyframes`, `peak_rss_mb`, `overflow`), the tracking counters
  (`tracking_lost`, `skipped`, `duplicate`, `removed`, ...) and, when the dataset has ground-truth
  depth, `kf_depth_rel_median` (median |s·z − z_gt| / z_gt of the upsampled keyframe depth, s
  the Sim(3) scale) and `kf_depth_cov_spearman` (rank correlation of the depth variance with
  the depth error);
* `config.yaml`: the resolved config.

Without `--data` it tracks the built-in synthetic scene (configs/synthetic.yaml).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as onp

from igslam_jax.commands.common import add_input_arguments, config_from_args, never_initialized
from igslam_jax.data.registry import open_dataset, resolve_camera
from igslam_jax.errors import UserError
from igslam_jax.eval.ate import ate_rmse
from igslam_jax.io.plots import plot_trajectory
from igslam_jax.io.rundir import prepare_run_dir, write_config, write_metrics
from igslam_jax.io.trajectory import write_tum_trajectory
from igslam_jax.tracking.convert import load_params
from igslam_jax.tracking.track import TrackResult, track_sequence

OVERFLOW_KEYS = ("kf_overflow", "edge_overflow", "global_edge_overflow")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser, default_out="runs/track")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def depth_metrics(result: TrackResult, dataset, scale: float) -> dict[str, float]:
    """Keyframe depth accuracy and covariance/error rank correlation against GT depth."""
    from scipy.stats import spearmanr

    kf = result.state.kf
    k = len(result.kf_frames)
    disps_up = onp.asarray(kf.disps_up[:k])
    cov_up = onp.asarray(kf.depth_cov_up[:k])
    rel, err, var = [], [], []
    for slot, f in enumerate(result.kf_frames):
        gt = dataset[int(f)].gt_depth
        if gt is None:
            return {}
        z = scale / onp.maximum(disps_up[slot], 1e-6)
        ok = (gt > 0) & onp.isfinite(z)
        rel.append(onp.abs(z[ok] - gt[ok]) / gt[ok])
        err.append(onp.abs(z[ok] - gt[ok]))
        var.append(cov_up[slot][ok])
    if not rel:
        return {}
    rho = spearmanr(onp.concatenate(var), onp.concatenate(err)).statistic
    return {
        "kf_depth_rel_median": float(onp.median(onp.concatenate(rel))),
        "kf_depth_cov_spearman": float(rho),
    }


def main(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    params = None
    if cfg.tracking.update_operator == "droid":
        if not cfg.tracking.weights:
            raise UserError("config key 'tracking.weights': empty; the droid operator needs one")
        params = load_params(cfg.tracking.weights)
    dataset = open_dataset(cfg)
    cfg = resolve_camera(cfg, dataset)
    out = prepare_run_dir(args.out)
    write_config(out, cfg)
    result = track_sequence(
        cfg, cfg.hyper.to_hyper(), dataset, params, progress=not args.no_progress
    )

    initialized = bool(result.state.initialized)
    if not initialized:
        print(never_initialized(cfg, len(result.kf_frames)), file=sys.stderr)
    write_tum_trajectory(out / "trajectory.txt", result.timestamps, result.c2w)
    write_tum_trajectory(out / "keyframes.txt", result.timestamps[result.kf_frames], result.kf_c2w)
    m = dict(result.metrics)
    metrics = {
        "ate_rmse_m": None,
        "fps": m["fps"],
        "num_frames": m["num_frames"],
        "num_keyframes": m["num_keyframes"],
        "tracking_initialized": initialized,
        "overflow": {k: m[k] for k in OVERFLOW_KEYS},
    }
    metrics.update({k: v for k, v in m.items() if k not in metrics and k not in OVERFLOW_KEYS})
    est = result.c2w[:, :3, 3]
    gt_poses = dataset.gt_poses
    gt_xyz = None
    if gt_poses is not None:
        gt_xyz = onp.asarray(gt_poses)[:, :3, 3]
        ok = onp.all(onp.isfinite(onp.asarray(gt_poses).reshape(len(gt_poses), -1)), axis=1)
        if ok.sum() >= 3:
            rmse, _, (s, R, t) = ate_rmse(gt_xyz[ok], est[ok], cfg.eval.align)
            metrics["ate_rmse_m"] = rmse
            metrics["ate_scale"] = s
            est = s * est @ R.T + t
            metrics.update(depth_metrics(result, dataset, s))
    kf_xyz = est[result.kf_frames]
    plot_trajectory(Path(out) / "trajectory.png", est, gt_xyz, kf_xyz)
    full = write_metrics(out, metrics)
    ate = full["ate_rmse_m"]
    ate_s = "n/a" if ate is None else f"{ate:.4f} m"
    print(
        f"tracked {full['num_frames']} frames, {full['num_keyframes']} keyframes, "
        f"{full['fps']:.2f} fps, ATE {ate_s}; lost {m['tracking_lost']}, skipped {m['skipped']}"
        f" -> {out}"
    )
    return 0
