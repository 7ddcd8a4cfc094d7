"""`igslam synth OUT --format tum|replica`: write the built-in synthetic scene to disk.

The scene (`data.synthetic`: seed, num_frames, fps) is rendered at the raw camera of the config
(`camera.H, W, fx, fy, cx, cy`; default `configs/synthetic.yaml`, 160 x 120), so for example
`--config configs/tum.yaml` gives 640 x 480 TUM-like frames. OUT must not exist or be empty.
OUT/igslam.yaml is a config that reads the folder back (`igslam run --config OUT/igslam.yaml`).
"""

from __future__ import annotations

import argparse

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import FORMATS, write_synthetic
from igslam_jax.errors import UserError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out", metavar="OUT", help="folder to create (must not exist or be empty)")
    parser.add_argument("--format", required=True, choices=FORMATS, help="on-disk layout")
    parser.add_argument(
        "--config", default=None, help="YAML config (default: configs/synthetic.yaml)"
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set camera.W=320 (repeatable)",
    )
    parser.add_argument("--frames", type=int, default=None, help="data.synthetic.num_frames")
    parser.add_argument("--seed", type=int, default=None, help="data.synthetic.seed")


def main(args: argparse.Namespace) -> int:
    overrides = list(args.set)
    if args.frames is not None:
        if args.frames < 1:
            raise UserError(f"--frames: must be >= 1, got {args.frames}")
        overrides.append(f"data.synthetic.num_frames={args.frames}")
    if args.seed is not None:
        overrides.append(f"data.synthetic.seed={args.seed}")
    cfg = load_config(args.config, overrides)
    out = write_synthetic(args.out, args.format, cfg, progress=True)
    cam, syn = cfg.camera, cfg.data.synthetic
    print(
        f"wrote {syn.num_frames} frames ({cam.W}x{cam.H}, seed {syn.seed}) to {out} "
        f"in the {args.format} layout; read back with --config {out / 'igslam.yaml'}"
    )
    return 0
