"""`igslam run [--data PATH] [--config FILE] [--out DIR] [--resume] [--set k=v]`: full IG-SLAM.

Tracks and maps every frame (`slam.slam_step`, one compiled program), then `slam.finish` (final
global BA, trajectory filler, post-processing) and `slam.evaluate`. Writes to the run directory:

* `config.yaml` (resolved config), `trajectory.txt` (TUM, every frame, camera->world),
  `keyframes.txt`, `map.ply` (standard 3DGS layout);
* `renders/frame%06d.png` (render | ground truth of every evaluation frame);
* `metrics.json` (`evaluation.metrics_json`: the common keys, `no_post` = image metrics before
  post-processing, tracking and mapping counters, timings, per-frame metrics), `trajectory.png`,
  `psnr_per_frame.png`;
* `checkpoint.npz` every `run.checkpoint_every` frames and on Ctrl-C; `--resume` continues from
  it (same config) and ends with the same results as an uninterrupted run.

Without `--data` it runs the built-in synthetic scene. A frame whose image cannot be read is
skipped with a warning naming it (it is tracked as a blank frame, which the tracker skips).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import jax
import numpy as onp
from tqdm import tqdm

from igslam_jax import slam
from igslam_jax.commands.common import (
    add_input_arguments,
    config_from_args,
    never_initialized,
    overrides_from_args,
    update_operator_params,
)
from igslam_jax.config import config_to_dict, load_config
from igslam_jax.data.registry import open_dataset, resolve_camera
from igslam_jax.errors import UserError
from igslam_jax.evaluation import metrics_json, split_overflow, write_plots
from igslam_jax.io.checkpoint import load_checkpoint, save_checkpoint
from igslam_jax.io.ply import write_ply
from igslam_jax.io.rundir import prepare_run_dir, write_config, write_metrics
from igslam_jax.io.trajectory import write_tum_trajectory

CHECKPOINT = "checkpoint.npz"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser, default_out="runs/run")
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its checkpoint"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


class SafeFrames:
    """A dataset view that turns an unreadable frame into a blank one (and remembers it).

    The tracker skips blank frames, so indices stay aligned with the stream; the filler gets the
    last readable image for a skipped frame.
    """

    def __init__(self, dataset, shape: tuple[int, int]):
        self.dataset = dataset
        self.name = getattr(dataset, "name", "")
        self.shape = shape
        self.bad: dict[int, str] = {}
        self._last_good = None

    def __len__(self) -> int:
        return len(self.dataset)

    @property
    def timestamps(self):
        return self.dataset.timestamps

    @property
    def gt_poses(self):
        return self.dataset.gt_poses

    def __getitem__(self, i: int):
        try:
            frame = self.dataset[i]
        except UserError as e:
            if i not in self.bad:
                self.bad[i] = str(e)
                tqdm.write(f"warning: skipping frame {i}: {e}", file=sys.stderr)
            from igslam_jax.data.frame import Frame

            base = self._last_good
            image = onp.zeros((*self.shape, 3), onp.float32) if base is None else base.image
            intr = None if base is None else base.intrinsics
            return Frame(
                index=i,
                timestamp=float(self.timestamps[i]),
                image=image,
                intrinsics=intr,
                name=f"unreadable frame {i}",
            )
        self._last_good = frame
        return frame

    def track_input(self, i: int, t0: float) -> slam.FrameInput:
        """The frame for the tracker: blank when unreadable (the tracker skips it)."""
        frame = self[i]
        if i in self.bad:
            frame = type(frame)(
                index=i,
                timestamp=frame.timestamp,
                image=onp.zeros((*self.shape, 3), onp.float32),
                intrinsics=frame.intrinsics,
            )
        return slam.frame_input(frame, t0)


class Precompile:
    """`slam.precompile_finish` in a daemon thread (started at construction), so that finish's
    programs compile while the first step does; `wait()` joins it and re-raises its error."""

    def __init__(self, specs):
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, args=(specs,), daemon=True)
        self._thread.start()

    def _run(self, specs) -> None:
        try:
            slam.precompile_finish(specs)
        except BaseException as e:  # handed to the main thread by wait()
            self._error = e

    def wait(self) -> None:
        self._thread.join()
        if self._error is not None:
            raise self._error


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


def main(args: argparse.Namespace) -> int:
    cfg, dataset = _resolve_config(args)
    params = update_operator_params(cfg)
    n = len(dataset)
    if n == 0:
        raise UserError(f"dataset {dataset.name}: no frames")
    out = prepare_run_dir(args.out, resume=args.resume)
    frames = SafeFrames(dataset, (cfg.camera.H_out, cfg.camera.W_out))
    t0 = float(frames.timestamps[0])
    state = slam.init_state(cfg, cfg.hyper.to_hyper(), frames[0], params=params)
    start, elapsed = 0, 0.0
    ckpt = out / CHECKPOINT
    if args.resume:
        state, meta = load_checkpoint(ckpt, state)
        start, elapsed = int(meta["next_frame"]), float(meta["elapsed_s"])
        frames.bad.update({int(k): v for k, v in meta.get("bad_frames", {}).items()})
    else:
        write_config(out, cfg)
    step = slam.make_step()

    def checkpoint(next_frame: int, seconds: float) -> None:
        meta = {"next_frame": next_frame, "elapsed_s": seconds, "bad_frames": frames.bad}
        save_checkpoint(ckpt, state, meta)

    warm = Precompile(slam.finish_specs(state))
    every = cfg.run.checkpoint_every
    bar = tqdm(total=n, initial=start, desc="slam", unit="frame", disable=args.no_progress)
    t_run = time.perf_counter()
    i, done, t_first = start, start, 0.0
    try:
        for i in range(start, n):
            state, step_out = step(state, frames.track_input(i, t0))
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
    except KeyboardInterrupt:
        bar.close()
        leaves = jax.tree_util.tree_leaves(state)
        if not any(getattr(x, "is_deleted", lambda: False)() for x in leaves):
            checkpoint(done, elapsed + time.perf_counter() - t_run)
        print(f"interrupted after frame {done}; resume with --resume --out {out}", file=sys.stderr)
        raise
    bar.close()
    jax.block_until_ready(state)
    t_track = elapsed + time.perf_counter() - t_run
    if len(frames.bad) == n:
        raise UserError(f"{dataset.name}: no frame could be read (frame 0: {frames.bad[0]})")
    initialized = bool(state.tracker.initialized)
    if not initialized:
        print(never_initialized(cfg, int(state.tracker.kf.count)), file=sys.stderr)
    checkpoint(n, t_track)
    warm.wait()

    t1 = time.perf_counter()
    result = slam.finish(state, frames)
    jax.block_until_ready(result.mapper)
    t_total = t_track + time.perf_counter() - t1
    # the results first: they stand whatever the evaluation finds
    write_tum_trajectory(out / "trajectory.txt", result.timestamps, result.c2w)
    kf = result.kf_frames
    write_tum_trajectory(out / "keyframes.txt", result.timestamps[kf], result.c2w[kf])
    num_g = write_ply(out / "map.ply", jax.device_get(result.mapper.gaussians))
    t2 = time.perf_counter()
    ev = slam.evaluate(result, frames, render_dir=out / "renders", skip=frames.bad)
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
