"""Arguments shared by the commands that read a dataset (run, map, track, inspect)."""

from __future__ import annotations

import argparse

from igslam_jax.config import SlamConfig, load_config


def add_input_arguments(parser: argparse.ArgumentParser, default_out: str | None = None) -> None:
    """`--data`, `--config`, `--set` (and `--out` when the command writes a run directory)."""
    parser.add_argument("--data", default=None, metavar="PATH", help="dataset root (data.path)")
    parser.add_argument(
        "--config", default=None, help="YAML config (default: configs/synthetic.yaml)"
    )
    if default_out is not None:
        parser.add_argument("--out", default=default_out, metavar="DIR", help="run directory")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config key, e.g. --set camera.fx=525.0 (repeatable)",
    )


def overrides_from_args(args: argparse.Namespace) -> list[str]:
    """The `--set` overrides, with `--data PATH` as `data.path=PATH`."""
    overrides = list(args.set)
    if args.data is not None:
        overrides.append(f"data.path={args.data}")
    return overrides


def config_from_args(args: argparse.Namespace) -> SlamConfig:
    return load_config(args.config, overrides_from_args(args))
