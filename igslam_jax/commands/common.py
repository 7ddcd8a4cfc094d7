"""Arguments shared by the commands that read a dataset (run, map, track, inspect), and their
shared warning lines."""

from __future__ import annotations

import argparse

from igslam_jax.config import CONFIG_DIR, SlamConfig, load_config


def add_input_arguments(
    parser: argparse.ArgumentParser,
    default_out: str | None = None,
    default_config: str = "synthetic.yaml",
) -> None:
    """`--data`, `--config` (default: `default_config` in configs/), `--set` (and `--out` when
    the command writes a run directory)."""
    parser.add_argument("--data", default=None, metavar="PATH", help="dataset root (data.path)")
    parser.add_argument(
        "--config", default=None, help=f"YAML config (default: configs/{default_config})"
    )
    parser.set_defaults(default_config=default_config)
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
    return load_config(config_path(args), overrides_from_args(args))


def config_path(args: argparse.Namespace) -> str:
    """`--config`, or the command's default config file."""
    if args.config is not None:
        return args.config
    return str(CONFIG_DIR / getattr(args, "default_config", "synthetic.yaml"))


def never_initialized(cfg: SlamConfig, keyframes: int) -> str:
    """The warning line for a run whose tracking never reached its warmup."""
    return (
        f"warning: tracking never initialised: {keyframes} keyframe(s), "
        f"{cfg.tracking.warmup} needed (tracking.warmup). A frame becomes a keyframe when its "
        f"mean flow (pixels at 1/8 resolution) exceeds hyper.motion_thresh = "
        f"{cfg.hyper.motion_thresh:g}; for slow motion or small images lower it, e.g. "
        "--set hyper.motion_thresh=0.1"
    )
