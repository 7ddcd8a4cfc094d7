"""`igslam map [--data PATH] [--config FILE] [--out DIR] [--set k=v]`: mapping only.

Maps from ground-truth poses and ground-truth depth (no tracking): every `--kf-every`-th frame is
a keyframe. `--depth-noise S` corrupts the keyframe depths with Gaussian noise of standard
deviation S * z^2 (constant noise S in inverse depth, as a stereo/flow depth; S in 1/m) and hands
the mapper the matching variance (S z^2)^2, so far pixels are down-weighted and masked by the
covariance mask. After mapping and post-processing it evaluates every `eval.every`-th
non-keyframe frame both before and after post-processing and writes to the run directory:

* `map.ply` (standard 3DGS layout), `config.yaml` (resolved config);
* `renders/frame%06d.png` (render | ground truth, after post-processing);
* `metrics.json` (`evaluation.metrics_json`): the common keys after post-processing
  (`ate_rmse_m` null: the poses are the ground truth's), `no_post` (the same image metrics
  before post-processing), `per_frame`, timings (`map_seconds` mapping + post-processing incl.
  compile, `eval_seconds`, `wall_seconds` of the whole command before writing, `cpu_seconds` of
  the process: the machine's other load shows as wall >> cpu / cores);
* `psnr_per_frame.png`.

Without `--data` it maps the built-in synthetic scene (configs/synthetic_map.yaml: the scene's
config with more mapping iterations, as mapping from ground truth has no tracking cost).
"""

from __future__ import annotations

import argparse
import time

import jax
import numpy as onp
from tqdm import tqdm

from igslam_jax.commands.common import add_input_arguments, config_from_args
from igslam_jax.data.registry import open_dataset, resolve_camera
from igslam_jax.errors import UserError
from igslam_jax.evaluation import metrics_json, render_metrics, split_overflow, write_plots
from igslam_jax.io.ply import write_ply
from igslam_jax.io.rundir import check_run_dir, prepare_run_dir, write_config, write_metrics
from igslam_jax.mapping.mapper import metrics_of
from igslam_jax.mapping.sequence import keyframe_data, map_sequence


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser, default_out="runs/map", default_config="synthetic_map.yaml")
    parser.add_argument("--kf-every", type=int, default=4, help="keyframe every N frames")
    parser.add_argument(
        "--depth-noise",
        type=float,
        default=0.0,
        metavar="S",
        help="depth noise std S*z^2 (inverse-depth noise, 1/m) with matching variance",
    )
    parser.add_argument("--noise-seed", type=int, default=0, help="seed of the depth noise")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def noisy_depth(
    depth: onp.ndarray, sigma: float, rng: onp.random.Generator
) -> tuple[onp.ndarray, onp.ndarray]:
    """(H, W) depth corrupted by N(0, (sigma z^2)^2) and its variance (1 where sigma = 0)."""
    z = onp.nan_to_num(depth.astype(onp.float32), nan=0.0, posinf=0.0, neginf=0.0)
    if sigma <= 0:
        return z, onp.ones_like(z)
    std = sigma * z**2
    noisy = onp.where(z > 0, z + std * rng.standard_normal(z.shape).astype(onp.float32), 0.0)
    var = onp.maximum(std**2, 1e-12)
    return onp.maximum(noisy, 0.0).astype(onp.float32), var.astype(onp.float32)


def main(args: argparse.Namespace) -> int:
    if args.kf_every < 1:
        raise UserError(f"--kf-every: must be >= 1, got {args.kf_every}")
    if not args.depth_noise >= 0:
        raise UserError(f"--depth-noise: must be >= 0, got {args.depth_noise}")
    t_start, cpu_start = time.perf_counter(), time.process_time()
    check_run_dir(args.out)  # a finished --out: before reading anything
    cfg = config_from_args(args)
    dataset = open_dataset(cfg)
    cfg = resolve_camera(cfg, dataset)
    n = len(dataset)
    if n == 0:
        raise UserError(f"dataset {dataset.name}: no frames")
    if dataset.gt_poses is None:
        raise UserError(f"dataset {dataset.name}: igslam map needs ground-truth poses")

    kf_idx = list(range(0, n, args.kf_every))
    rng = onp.random.default_rng(args.noise_seed)
    imgs, deps, vars_ = [], [], []
    for i in kf_idx:
        f = dataset[i]
        if f.gt_depth is None:
            raise UserError(f"{f.name or f'frame {i}'}: igslam map needs ground-truth depth")
        d, v = noisy_depth(f.gt_depth, args.depth_noise, rng)
        imgs.append(onp.asarray(f.image, onp.float32))
        deps.append(d)
        vars_.append(v)
    c2w = onp.asarray(dataset.gt_poses, onp.float64)
    w2c = onp.linalg.inv(c2w).astype(onp.float32)
    intr = onp.asarray(dataset[0].intrinsics, onp.float32)
    kfs = keyframe_data(
        onp.stack(imgs), onp.stack(deps), w2c[kf_idx], intr, variances=onp.stack(vars_)
    )
    out = prepare_run_dir(args.out)  # every input read: the run directory now
    write_config(out, cfg)

    bar = tqdm(total=len(kf_idx), desc="map", unit="kf", disable=args.no_progress)

    def on_cycle(slot, m):
        bar.update(1)
        bar.set_postfix(gaussians=int(m["num_gaussians"]))

    t0 = time.perf_counter()
    mapped, post = map_sequence(
        cfg.mapping, cfg.hyper.to_hyper(), kfs, jax.random.PRNGKey(cfg.run.seed), on_cycle=on_cycle
    )
    final = mapped if post is None else post
    jax.block_until_ready(final)
    bar.close()
    t_map = time.perf_counter() - t0

    t1 = time.perf_counter()
    summary, per_frame = render_metrics(
        final.gaussians, dataset, w2c, kf_idx, cfg, render_dir=out / "renders"
    )
    no_post = None
    if post is not None:
        no_post, _ = render_metrics(mapped.gaussians, dataset, w2c, kf_idx, cfg)
    num_g = write_ply(out / "map.ply", jax.device_get(final.gaussians))
    overflow, mm = split_overflow({k: int(v) for k, v in jax.device_get(metrics_of(final)).items()})
    write_plots(out, per_frame=per_frame)
    metrics = metrics_json(
        num_frames=n,
        fps=n / t_map,
        num_keyframes=len(kf_idx),
        num_gaussians=num_g,
        overflow=overflow,
        images=summary,
        post_processing=post is not None,
        no_post=no_post,
        map_seconds=t_map,
        eval_seconds=time.perf_counter() - t1,
        wall_seconds=time.perf_counter() - t_start,
        cpu_seconds=time.process_time() - cpu_start,
        mapping_iterations=mm["step"],
        depth_noise=args.depth_noise,
        kf_every=args.kf_every,
        per_frame=per_frame,
    )
    full = write_metrics(out, metrics)
    for k, v in overflow.items():
        if v:
            print(f"warning: capacity overflow {k} = {v} (see metrics.json)")
    line = f"PSNR {full['psnr']:.2f} dB, depth L1 {_fmt(full['depth_l1_cm'])} cm"
    if no_post is not None:
        line += (
            f" (before post-processing: PSNR {no_post['psnr']:.2f} dB, depth L1 "
            f"{_fmt(no_post['depth_l1_cm'])} cm)"
        )
    print(
        f"mapped {len(kf_idx)} keyframes of {n} frames in {t_map:.0f} s, {num_g} Gaussians; "
        f"{line} on {summary['num_eval_frames']} frames -> {out}"
    )
    return 0


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"
