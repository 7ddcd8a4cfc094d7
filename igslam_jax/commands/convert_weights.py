"""`igslam convert-weights droid.pth OUT`: DROID PyTorch weights → orbax flax checkpoint."""

from __future__ import annotations

import argparse

from igslam_jax.tracking.convert import convert_state_dict, read_torch_state_dict, save_params


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("checkpoint", help="DROID PyTorch state dict (droid.pth)")
    parser.add_argument("out", help="output directory of the orbax checkpoint")
    parser.add_argument("--force", action="store_true", help="overwrite OUT if it exists")


def main(args: argparse.Namespace) -> int:
    params = convert_state_dict(read_torch_state_dict(args.checkpoint), source=args.checkpoint)
    out = save_params(params, args.out, force=args.force)
    print(f"wrote {out}")
    return 0
