"""`igslam eval RUN_DIR`: recompute the metrics of a finished `igslam run` / `igslam map`.

Reads the run directory's `config.yaml`, `map.ply`, `trajectory.txt` (when present; otherwise
the ground-truth poses, as `igslam map` uses) and `keyframes.txt`, reopens the dataset, renders
the evaluation frames again and rewrites `metrics.json` (`evaluation.metrics_json`: the metric
keys are replaced, the rest of the old file, e.g. its fps, overflow and timings, is kept),
`renders/` and the plots. A damaged `metrics.json` (truncated, not a JSON object) is refused
before anything is rendered, since rewriting it would drop what cannot be recomputed.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as onp

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset, resolve_camera
from igslam_jax.errors import UserError
from igslam_jax.evaluation import metrics_json, render_metrics, trajectory_metrics, write_plots
from igslam_jax.io.ply import read_ply
from igslam_jax.io.rundir import write_metrics
from igslam_jax.io.trajectory import read_tum_trajectory
from igslam_jax.mapping.gaussians import GaussianBuffer


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a finished run directory")


def gaussians_from_ply(path: Path) -> GaussianBuffer:
    """A full `GaussianBuffer` (capacity = number of Gaussians) from a 3DGS PLY."""
    d = read_ply(path)
    n = len(d["means"])
    q = d["quats"] / onp.maximum(onp.linalg.norm(d["quats"], axis=1, keepdims=True), 1e-12)
    return GaussianBuffer(
        means=jnp.asarray(d["means"]),
        log_scales=jnp.asarray(d["log_scales"]),
        quats=jnp.asarray(q, jnp.float32),
        logit_opacities=jnp.asarray(d["logit_opacities"]),
        colors=jnp.asarray(d["colors"]),
        valid=jnp.ones((n,), bool),
        kf_id=jnp.zeros((n,), jnp.int32),
    )


def previous_metrics(path: Path) -> dict:
    """The run's `metrics.json` as written (empty when there is none).

    Raises:
        UserError: the file is damaged (truncated, not JSON, not an object): eval would drop
            what it cannot recompute (timings, counters, `no_post`), so it leaves the file be.
    """
    if not path.is_file():
        return {}
    try:
        old = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        problem = f"unreadable ({e})"
    else:
        if isinstance(old, dict):
            return old
        problem = f"holds a JSON {type(old).__name__}, not an object"
    raise UserError(
        f"{path}: {problem}; eval keeps from it what it cannot recompute (fps, timings, "
        "counters, no_post): restore it, or move it away to write the recomputed metrics alone"
    )


def main(args: argparse.Namespace) -> int:
    run = Path(args.run_dir)
    for name in ("config.yaml", "map.ply"):
        if not (run / name).is_file():
            raise UserError(f"{run / name}: missing; is {run} a finished run directory?")
    old = previous_metrics(run / "metrics.json")
    cfg = load_config(run / "config.yaml")
    dataset = open_dataset(cfg)
    cfg = resolve_camera(cfg, dataset)
    n = len(dataset)

    traj = run / "trajectory.txt"
    if traj.is_file():
        _, c2w = read_tum_trajectory(traj)
        if len(c2w) != n:
            raise UserError(f"{traj}: {len(c2w)} poses for a dataset of {n} frames")
    elif dataset.gt_poses is not None:
        c2w = onp.asarray(dataset.gt_poses, onp.float64)
    else:
        raise UserError(f"{traj}: missing and the dataset has no ground-truth poses")
    kf_frames: list[int] = []
    if (run / "keyframes.txt").is_file():
        t_kf, _ = read_tum_trajectory(run / "keyframes.txt")
        stamps = onp.asarray(dataset.timestamps, onp.float64)
        kf_frames = [int(onp.argmin(onp.abs(stamps - t))) for t in t_kf]
    elif old.get("kf_every"):
        kf_frames = list(range(0, n, int(old["kf_every"])))

    gaussians = gaussians_from_ply(run / "map.ply")
    w2c = onp.linalg.inv(c2w).astype(onp.float32)
    summary, per_frame = render_metrics(
        gaussians, dataset, w2c, kf_frames, cfg, render_dir=run / "renders"
    )
    tm = None  # a map run's poses are the ground truth's: no ATE
    if traj.is_file():
        tm = trajectory_metrics(c2w, dataset.gt_poses, cfg.eval.align)
        if tm["ate_error"]:
            print(f"warning: no ATE: {tm['ate_error']}", file=sys.stderr)
    write_plots(
        run,
        per_frame=per_frame,
        est_xyz=None if tm is None else tm["aligned_xyz"],
        gt_c2w=dataset.gt_poses,
        keyframes=kf_frames,
    )
    metrics = metrics_json(
        num_frames=n,
        fps=old.get("fps"),  # the run's speed: not measured again
        num_keyframes=len(kf_frames),
        num_gaussians=int(gaussians.valid.shape[0]),
        overflow=old.get("overflow"),
        trajectory=tm,
        images=summary,
        per_frame=per_frame,
    )
    full = write_metrics(run, {**metrics, **{k: v for k, v in old.items() if k not in metrics}})
    ate = full.get("ate_rmse_m")
    print(
        f"{summary['num_eval_frames']} frames: PSNR {full['psnr']:.2f} dB, SSIM "
        f"{full['ssim']:.3f}, depth L1 "
        f"{'n/a' if full['depth_l1_cm'] is None else format(full['depth_l1_cm'], '.3f')} cm"
        f"{'' if ate is None else f', ATE {ate:.4f} m'} -> {run / 'metrics.json'}"
    )
    return 0
