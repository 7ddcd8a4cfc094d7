"""`igslam inspect [--data PATH] [--config FILE] [--set k=v]`: check a dataset before a long run.

Opens the dataset exactly as `igslam run` would, reads every frame (so a corrupt image, a size
mismatch or a malformed list line is found now, not an hour into a run) and prints a summary:
frame count, working resolution, intrinsics, time span and which ground truth is present.
"""

from __future__ import annotations

import argparse

import numpy as onp
from tqdm import tqdm

from igslam_jax.commands.common import add_input_arguments, config_from_args
from igslam_jax.data.registry import open_dataset, resolve_camera


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_input_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def main(args: argparse.Namespace) -> int:
    cfg = config_from_args(args)
    dataset = open_dataset(cfg)
    cfg = resolve_camera(cfg, dataset)
    n = len(dataset)
    n_pose = n_depth = 0
    first = None
    for i in tqdm(range(n), desc="inspect", unit="frame", disable=args.no_progress or n < 2):
        frame = dataset[i]
        first = first or frame
        n_pose += frame.gt_pose is not None and bool(onp.all(onp.isfinite(frame.gt_pose)))
        n_depth += frame.gt_depth is not None
    if first is None:
        print(f"{cfg.data.dataset} {cfg.data.path}: no frames")
        return 0
    t = onp.asarray(dataset.timestamps)
    h, w = first.image.shape[:2]
    fx, fy, cx, cy = (float(v) for v in first.intrinsics)
    print(f"dataset       {cfg.data.dataset} {cfg.data.path or '(built-in)'}")
    print(f"frames        {n} (start_idx {cfg.data.start_idx}, stride {cfg.data.stride})")
    print(f"resolution    {w}x{h} (1/8 grid {w // 8}x{h // 8})")
    print(f"intrinsics    fx {fx:.3f} fy {fy:.3f} cx {cx:.3f} cy {cy:.3f}")
    print(f"time span     {t[0]:.3f} .. {t[-1]:.3f} s")
    print(f"ground truth  poses {n_pose}/{n}, depth {n_depth}/{n}")
    return 0
