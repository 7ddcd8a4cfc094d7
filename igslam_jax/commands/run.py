"""`igslam run [--data PATH] [--config FILE] [--out DIR] [--resume] [--set k=v]`: full IG-SLAM.

Tracks and maps every frame (`slam.slam_step`, one compiled program), then `slam.finish` (final
global BA, trajectory filler, post-processing) and `slam.evaluate`. Writes to the run directory:

* `config.yaml` (resolved config), `trajectory.txt` (TUM, every frame, camera->world),
  `keyframes.txt`, `map.ply` (standard 3DGS layout);
* `renders/frame%06d.png` (render | ground truth of every evaluation frame) and, with
  ground-truth depth, `renders/frame%06d_depth.png` (rendered depth | ground truth | error);
* `metrics.json` (`evaluation.metrics_json`: the common keys, the tracker's keyframe depth error
  `kf_depth_*`, `no_post` = image metrics before post-processing, tracking and mapping counters,
  timings, per-frame metrics), `trajectory.png`,
  `psnr_per_frame.png`;
* `checkpoint.npz` every `run.checkpoint_every` frames and on Ctrl-C (the one before kept as
  `checkpoint.prev.npz`); `--resume` continues from it (same config), or from the previous one
  when it is damaged, and ends with the same results as an uninterrupted run.

Without `--data` it runs the built-in synthetic scene. Everything that can be checked is checked
before the first step compiles (config, input files, the checkpoint to resume, that some frame
can be read), and the run directory and its `config.yaml` are written only then. A frame whose
image cannot be read is skipped with a warning naming it (it is tracked as a blank frame, which
the tracker skips); a frame whose ground-truth depth alone cannot be read is tracked, and
evaluated without the depth metric (`frames_without_depth` in metrics.json). Ctrl-C while
tracking stops after the current step (`igslam_jax.commands.interrupt`), writes the checkpoint
and exits with code 130.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
from tqdm import tqdm

from igslam_jax import slam
from igslam_jax.commands.common import (
    add_input_arguments,
    config_from_args,
    never_initialized,
    overrides_from_args,
    update_operator_params,
)
from igslam_jax.commands.frames import SafeFrames, first_readable
from igslam_jax.commands.interrupt import DeferredInterrupt
from igslam_jax.config import config_to_dict, load_config
from igslam_jax.data.registry import open_dataset, resolve_camera
from igslam_jax.errors import UserError, warn
from igslam_jax.evaluation import metrics_json, split_overflow, write_plots
from igslam_jax.io.atomic import os_reason
from igslam_jax.io.checkpoint import (
    CheckpointDamaged,
    CheckpointMissing,
    SavedCheckpoint,
    read_latest_checkpoint,
    restore_checkpoint,
    save_checkpoint,
)
from igslam_jax.io.ply import write_ply
from igslam_jax.io.rundir import (
    check_run_dir,
    holds_results,
    prepare_run_dir,
    write_config,
    write_metrics,
)
from igslam_jax.io.trajectory import write_tum_trajectory
from igslam_jax.mapping.capacity import bucket
from igslam_jax.precompile import Precompile
from igslam_jax.viewer.live import add_viewer_arguments, start_live_viewer

CHECKPOINT = "checkpoint.npz"
DAMAGED = "checkpoint.damaged.npz"  # a damaged newest checkpoint, moved aside on resuming
NO_MAP = (
    "no map: tracking never initialised, so the trajectory filler, post-processing and the "
    "image evaluation were skipped (every frame has its keyframe's pose; image metrics null)"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser, default_out="runs/run")
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its checkpoint"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    add_viewer_arguments(parser)


def _resolve_config(args):
    """The config and the opened dataset: the run directory's config on `--resume` (the one
    asked for, if any, must resolve to it), else the one asked for; camera resolved."""
    out = Path(args.out)
    if args.resume and (out / "config.yaml").is_file():
        resolved = load_config(out / "config.yaml")
        dataset = open_dataset(resolved)
        if args.config is not None or overrides_from_args(args):
            asked = config_from_args(args)
            if config_to_dict(asked) != config_to_dict(resolved):
                asked = resolve_camera(asked, open_dataset(asked))
            if config_to_dict(asked) != config_to_dict(resolved):
                raise UserError(
                    f"{out / 'config.yaml'}: --resume with a different configuration; "
                    "resume with no --config/--set/--data or start a new --out"
                )
        return resolved, dataset
    cfg = config_from_args(args)
    dataset = open_dataset(cfg)
    return resolve_camera(cfg, dataset), dataset


def _saved_checkpoint(out: Path) -> SavedCheckpoint:
    """The checkpoint `--resume` continues from (before anything is built or compiled)."""
    try:
        return read_latest_checkpoint(out / CHECKPOINT)
    except CheckpointMissing as e:
        again = "start afresh with another --out"
        if not holds_results(out):
            again = "the run stopped before its first one: run it again without --resume"
        raise UserError(f"{e}; {again}") from None
    except CheckpointDamaged as e:
        raise UserError(f"{e}; it cannot be resumed: start afresh with another --out") from None


def _resumed(saved: SavedCheckpoint, template, out: Path):
    """The state of `saved` (in the structure of `template`); a damaged newest generation is
    moved aside (so that the next checkpoint does not push the good one out), with a warning."""
    # the buffer may have grown past the template's first capacity bucket (mapping.capacity)
    grown = [x.shape[0] for k, x in saved.arrays.items() if k.endswith(".mapper.gaussians.valid")]
    cap = grown[0] if grown else 0
    if cap > template.mapper.gaussians.capacity and bucket(template.cfg.mapping, cap) == cap:
        template = slam.with_capacity(template, cap)
    state = restore_checkpoint(saved, template)
    if saved.note:
        ckpt = out / CHECKPOINT
        try:
            if ckpt.exists():
                ckpt.replace(out / DAMAGED)
        except OSError as e:
            raise UserError(
                f"{ckpt}: cannot move the damaged checkpoint aside ({os_reason(e)})"
            ) from None
        warn(
            f"{saved.note}; resuming from the previous checkpoint {saved.path} "
            f"(frame {saved.meta['next_frame']})"
        )
    return state


def main(args: argparse.Namespace) -> int:
    check_run_dir(args.out, resume=args.resume)  # a finished --out: before reading anything
    cfg, dataset = _resolve_config(args)
    params = update_operator_params(cfg)
    n = len(dataset)
    if n == 0:
        raise UserError(f"dataset {dataset.name}: no frames")
    out = Path(args.out)
    saved = _saved_checkpoint(out) if args.resume else None
    first_readable(dataset)  # an empty rgb/ or images of another size: before compiling
    frames = SafeFrames(dataset, (cfg.camera.H_out, cfg.camera.W_out))
    t0 = float(frames.timestamps[0])
    state = slam.init_state(cfg, cfg.hyper.to_hyper(), frames[0], params=params)
    start, elapsed = 0, 0.0
    ckpt = out / CHECKPOINT
    viewer = start_live_viewer(args, cfg, dataset)  # None without --viewer
    if saved is not None:
        state = _resumed(saved, state, out)
        start, elapsed = int(saved.meta["next_frame"]), float(saved.meta.get("elapsed_s", 0.0))
        frames.bad.update({int(k): v for k, v in saved.meta.get("bad_frames", {}).items()})
        frames.no_depth.update({int(k): v for k, v in saved.meta.get("no_depth", {}).items()})
        out = prepare_run_dir(out, resume=True)
    else:  # the input and the config passed every check: the run directory now
        out = prepare_run_dir(out)
        write_config(out, cfg)
    step = slam.make_step()

    def checkpoint(next_frame: int, seconds: float) -> None:
        meta = {
            "next_frame": next_frame,
            "elapsed_s": seconds,
            "bad_frames": frames.bad,
            "no_depth": frames.no_depth,
        }
        save_checkpoint(ckpt, state, meta)

    every = cfg.run.checkpoint_every
    bar = tqdm(total=n, initial=start, desc="slam", unit="frame", disable=args.no_progress)
    t_run = time.perf_counter()
    i, done, t_first = start, start, 0.0
    with (
        DeferredInterrupt() as interrupt,
        Precompile(slam.precompile_finish, slam.finish_specs(state)) as warm,
    ):
        try:
            for i in range(start, n):
                state, step_out = step(slam.fit_capacity(state), frames.track_input(i, t0))
                if viewer is not None:
                    viewer.update(state, step_out, i)
                if i == start:
                    jax.block_until_ready(step_out)
                    t_first = time.perf_counter() - t_run  # mostly the compilation
                done = i + 1
                if every and done % every == 0 and done < n:
                    checkpoint(done, elapsed + time.perf_counter() - t_run)
                if not args.no_progress:
                    fps = (done - start) / max(time.perf_counter() - t_run, 1e-9)
                    bar.set_postfix(fps=f"{fps:.2f}", kf=int(step_out["num_keyframes"]))
                bar.update(1)
                interrupt.check()  # Ctrl-C: here, between steps, never inside a compilation
            bar.close()
            jax.block_until_ready(state)
            t_track = elapsed + time.perf_counter() - t_run
            if len(frames.bad) == n:
                raise UserError(
                    f"{dataset.name}: no frame could be read (frame 0: {frames.bad[0]})"
                )
            initialized = bool(state.tracker.initialized)
            if not initialized:
                print(never_initialized(cfg, int(state.tracker.kf.count)), file=sys.stderr)
            checkpoint(n, t_track)
            warm.wait(None if args.no_progress else "compiling the finish programs")
            interrupt.check()
        except KeyboardInterrupt:
            bar.close()
            warm.stop()
            leaves = jax.tree_util.tree_leaves(state)
            if not any(getattr(x, "is_deleted", lambda: False)() for x in leaves):
                checkpoint(done, elapsed + time.perf_counter() - t_run)
            print(
                f"interrupted after frame {done}; resume with --resume --out {out}",
                file=sys.stderr,
            )
            raise

    t1 = time.perf_counter()
    result = slam.finish(state, frames, progress=not args.no_progress)
    jax.block_until_ready(result.mapper)
    t_total = t_track + time.perf_counter() - t1
    # the results first: they stand whatever the evaluation finds
    write_tum_trajectory(out / "trajectory.txt", result.timestamps, result.c2w)
    kf = result.kf_frames
    write_tum_trajectory(out / "keyframes.txt", result.timestamps[kf], result.c2w[kf])
    num_g = write_ply(out / "map.ply", jax.device_get(result.mapper.gaussians))
    t2 = time.perf_counter()
    if not initialized:
        print(NO_MAP, file=sys.stderr)
    ev = slam.evaluate(
        result, frames, render_dir=out / "renders", skip=frames.bad, progress=not args.no_progress
    )
    t_eval = time.perf_counter() - t2
    tm = ev["trajectory"]
    if tm["ate_error"]:
        print(f"warning: no ATE: {tm['ate_error']}", file=sys.stderr)
    write_plots(
        out,
        per_frame=ev["per_frame"],
        est_xyz=tm["aligned_xyz"],
        gt_c2w=dataset.gt_poses,
        keyframes=kf,
    )
    overflow, counters = split_overflow(result.metrics)
    finish_seconds = counters.pop("finish_seconds")
    metrics = metrics_json(
        num_frames=n,
        fps=n / t_total,
        num_keyframes=len(kf),
        num_gaussians=num_g,
        overflow=overflow,
        trajectory=tm,
        images=ev["images"],
        **ev["keyframe_depth"],
        tracking_initialized=initialized,
        no_post=ev["no_post"],
        track_map_seconds=t_track,
        total_seconds=t_total,
        seconds={
            "first_step": t_first,
            "track_map": t_track,
            **finish_seconds,
            "evaluation": t_eval,
        },
        compilations=int(step._cache_size()),
        unreadable_frames={str(k): v for k, v in frames.bad.items()},
        frames_without_depth={str(k): v for k, v in frames.no_depth.items()},
        counters=counters,
        per_frame=ev["per_frame"],
    )
    full = write_metrics(out, metrics)
    for k, v in full["overflow"].items():
        if v:
            print(f"warning: capacity overflow {k} = {v} (see metrics.json)", file=sys.stderr)
    print(_summary(full, out))
    return 0


def _summary(m: dict, out: Path) -> str:
    def f(x, spec, unit=""):
        return "n/a" if x is None else format(x, spec) + unit

    line = (
        f"{m['num_frames']} frames, {m['num_keyframes']} keyframes, {m['num_gaussians']} "
        f"Gaussians, {f(m['fps'], '.2f')} fps: ATE {f(m['ate_rmse_m'], '.4f', ' m')}, PSNR "
        f"{f(m['psnr'], '.2f', ' dB')}, SSIM {f(m['ssim'], '.3f')}, LPIPS {f(m['lpips'], '.3f')}, "
        f"depth L1 {f(m['depth_l1_cm'], '.2f', ' cm')}"
    )
    if m.get("no_post"):
        line += f" (before post-processing: PSNR {f(m['no_post']['psnr'], '.2f', ' dB')})"
    return f"{line} -> {out}"
