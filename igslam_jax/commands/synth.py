"""`igslam synth OUT --format tum|replica`: write the built-in synthetic scene to disk.

The scene (`data.synthetic`: seed, num_frames, fps) is rendered at the raw camera of the config
(`camera.H, W, fx, fy, cx, cy`; default `configs/synthetic.yaml`, 160 x 120), so for example
`--config configs/tum.yaml` gives 640 x 480 TUM-like frames. OUT must not exist or be empty.
OUT/igslam.yaml is a config that reads the folder back (`igslam run --config OUT/igslam.yaml`).

`--traj FILE` drives the camera along a real ground-truth trajectory (TUM groundtruth.txt or
EuRoC state_groundtruth_estimate0/data.csv) placed in the room, from `--traj-start` seconds (or
`--traj-start-frame` source-camera frames) for `--frames` frames at `--speed` times the real
speed. `--nuisance` adds real-camera effects (exposure, blur, noise, vignette, lowtex, or all;
comma-separated for several) at the levels of `igslam_jax.data.nuisance.PRESETS`.
"""

from __future__ import annotations

import argparse

from igslam_jax.commands.common import add_config_arguments
from igslam_jax.config import load_config
from igslam_jax.data.nuisance import PRESETS
from igslam_jax.data.synthetic import FORMATS, write_synthetic
from igslam_jax.data.trajectory_path import CAMERA_RATE, trajectory_kind
from igslam_jax.errors import UserError

NUISANCES = ("none", *PRESETS, "all")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT", help="folder to create (must not exist or be empty)")
    parser.add_argument("--format", required=True, choices=FORMATS, help="on-disk layout")
    add_config_arguments(parser, "configs/synthetic.yaml")
    parser.add_argument("--frames", type=int, default=None, help="data.synthetic.num_frames")
    parser.add_argument("--seed", type=int, default=None, help="data.synthetic.seed")
    parser.add_argument(
        "--traj",
        default=None,
        metavar="FILE",
        help="real camera path: TUM groundtruth.txt or EuRoC data.csv (data.synthetic.trajectory)",
    )
    start = parser.add_mutually_exclusive_group()
    start.add_argument(
        "--traj-start",
        type=float,
        default=None,
        metavar="SECONDS",
        help="window start after the file's first pose (data.synthetic.trajectory_start)",
    )
    start.add_argument(
        "--traj-start-frame",
        type=int,
        default=None,
        metavar="N",
        help="window start in source-camera frames (TUM 30 Hz, EuRoC 20 Hz)",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=None,
        metavar="K",
        help="K x the real speed: every K-th camera frame at the same rate (data.synthetic.speed)",
    )
    parser.add_argument(
        "--nuisance",
        default="none",
        metavar="NAME[,NAME]",
        help=f"real-camera effects: {' | '.join(NUISANCES)}",
    )


def nuisance_overrides(spec: str) -> list[str]:
    """`--nuisance` value -> data.synthetic overrides (UserError naming an unknown one)."""
    names = [n.strip() for n in spec.split(",") if n.strip()]
    out: list[str] = []
    for name in names:
        if name not in NUISANCES:
            raise UserError(f"--nuisance: unknown {name!r}; expected {', '.join(NUISANCES)}")
        chosen = PRESETS if name == "all" else {name: PRESETS[name]} if name != "none" else {}
        for values in chosen.values():
            out += [f"data.synthetic.{k}={v!r}" for k, v in values.items()]
    return out


def main(args: argparse.Namespace) -> int:
    overrides = list(args.set)
    if args.frames is not None:
        if args.frames < 1:
            raise UserError(f"--frames: must be >= 1, got {args.frames}")
        overrides.append(f"data.synthetic.num_frames={args.frames}")
    if args.seed is not None:
        overrides.append(f"data.synthetic.seed={args.seed}")
    if args.traj is not None:
        overrides.append(f"data.synthetic.trajectory={args.traj}")
    elif args.traj_start is not None or args.traj_start_frame is not None:
        raise UserError("--traj-start / --traj-start-frame: need --traj FILE")
    if args.traj_start is not None:
        overrides.append(f"data.synthetic.trajectory_start={args.traj_start!r}")
    if args.traj_start_frame is not None:
        if args.traj_start_frame < 0:
            raise UserError(f"--traj-start-frame: must be >= 0, got {args.traj_start_frame}")
        start = args.traj_start_frame / CAMERA_RATE[trajectory_kind(args.traj)]
        overrides.append(f"data.synthetic.trajectory_start={start!r}")
    if args.speed is not None:
        overrides.append(f"data.synthetic.speed={args.speed!r}")
    overrides += nuisance_overrides(args.nuisance)
    cfg = load_config(args.config, overrides)
    out = write_synthetic(args.out, args.format, cfg, progress=True)
    cam, syn = cfg.camera, cfg.data.synthetic
    path = (
        f", camera path {syn.trajectory} from {syn.trajectory_start:g} s" if syn.trajectory else ""
    )
    print(
        f"wrote {syn.num_frames} frames ({cam.W}x{cam.H}, seed {syn.seed}{path}, speed "
        f"{syn.speed:g}) to {out} in the {args.format} layout; "
        f"read back with --config {out / 'igslam.yaml'}"
    )
    return 0
