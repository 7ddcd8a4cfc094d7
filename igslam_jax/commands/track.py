"""`igslam track [--data PATH] [--config FILE] [--out DIR] [--set k=v]`: tracking only.

Writes to the run directory:
* `trajectory.txt`: every frame, TUM format (`t tx ty tz qx qy qz qw`, camera→world);
* `keyframes.txt`: the keyframes, same format;
* `trajectory.png`: top view of the estimate (aligned when ground truth exists) against the
  ground truth;
* `metrics.json` (`evaluation.metrics_json`): the common keys (`ate_rmse_m` after the
  `eval.align` alignment when ground truth exists; the image metrics and `num_gaussians` are
  null: nothing is mapped), `ate_scale` / `ate_error`, the tracking counters (`tracking_lost`,
  `skipped`, `duplicate`, `removed`, ...) and timings and, when the dataset has ground-truth
  depth, `kf_depth_rel_median`, `kf_depth_rel_mean`, `kf_depth_l1_cm` and `kf_depth_cov_spearman`
  (`evaluation.keyframe_depth_metrics`);
* `config.yaml`: the resolved config.

Without `--data` it tracks the built-in synthetic scene (configs/synthetic.yaml).
"""

from __future__ import annotations

import argparse
import sys

import numpy as onp

from igslam_jax.commands.common import (
    add_input_arguments,
    config_from_args,
    never_initialized,
    update_operator_params,
)
from igslam_jax.data.registry import open_dataset, resolve_camera
from igslam_jax.evaluation import (
    keyframe_depth_metrics,
    metrics_json,
    split_overflow,
    trajectory_metrics,
    write_plots,
)
from igslam_jax.io.rundir import check_run_dir, prepare_run_dir, write_config, write_metrics
from igslam_jax.io.trajectory import write_tum_trajectory
from igslam_jax.tracking.track import track_sequence


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser, default_out="runs/track")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def main(args: argparse.Namespace) -> int:
    check_run_dir(args.out)  # a finished --out: before reading anything
    cfg = config_from_args(args)
    params = update_operator_params(cfg)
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
    kf = result.kf_frames
    write_tum_trajectory(out / "trajectory.txt", result.timestamps, result.c2w)
    write_tum_trajectory(out / "keyframes.txt", result.timestamps[kf], result.kf_c2w)
    tm = trajectory_metrics(result.c2w, dataset.gt_poses, cfg.eval.align)
    if tm["ate_error"]:
        print(f"warning: no ATE: {tm['ate_error']}", file=sys.stderr)
    depth = {}
    if tm["ate_scale"] is not None:
        k = len(kf)
        disps_up = onp.asarray(result.state.kf.disps_up[:k])
        cov_up = onp.asarray(result.state.kf.depth_cov_up[:k])
        depth = keyframe_depth_metrics(disps_up, cov_up, kf, dataset, tm["ate_scale"])
    write_plots(out, est_xyz=tm["aligned_xyz"], gt_c2w=dataset.gt_poses, keyframes=kf)
    overflow, m = split_overflow(result.metrics)
    sizes = {k: m.pop(k) for k in ("fps", "num_frames", "num_keyframes")}
    metrics = metrics_json(
        **sizes,
        overflow=overflow,
        trajectory=tm,
        tracking_initialized=initialized,
        **m,
        **depth,
    )
    full = write_metrics(out, metrics)
    ate = full["ate_rmse_m"]
    ate_s = "n/a" if ate is None else f"{ate:.4f} m"
    print(
        f"tracked {full['num_frames']} frames, {full['num_keyframes']} keyframes, "
        f"{full['fps']:.2f} fps, ATE {ate_s}; lost {m['tracking_lost']}, skipped {m['skipped']}"
        f", held {m['filler_held']}"
        f" -> {out}"
    )
    return 0
