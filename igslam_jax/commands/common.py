"""Arguments shared by the commands that read a dataset (run, map, track, inspect), the config
they choose, the update operator's weights, and their shared warning lines.

Config choice: the `--config` files if given (merged in order); else, without `--data`, the command's default (the built-in
synthetic scene's config); else the config of the dataset: `data.dataset` where the config file
or a `--set` names it, otherwise detected from the `--data` path
(`igslam_jax.data.detect.detect_dataset`), and with no `--config` that dataset's shipped config
(`DATASET_CONFIGS`: configs/tum.yaml, ..., configs/own.yaml for a video or an image folder).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from igslam_jax.config import CONFIG_DIR, SlamConfig, config_doc, load_config
from igslam_jax.data.detect import detect_dataset

OWN_CONFIG = "own.yaml"  # the official values, for footage of the user's own camera
DATASET_CONFIGS = {
    "tum": "tum.yaml",
    "replica": "replica.yaml",
    "scannet": "scannet.yaml",
    "euroc": "euroc.yaml",
    "folder": OWN_CONFIG,
    "video": OWN_CONFIG,
}


def add_input_arguments(
    parser: argparse.ArgumentParser,
    default_out: str | None = None,
    default_config: str = "synthetic.yaml",
) -> None:
    """`--data`, `--config` (default: the dataset's config with `--data`, else `default_config`
    in configs/), `--set` (and `--out` when the command writes a run directory)."""
    parser.add_argument(
        "--data",
        default=None,
        metavar="PATH",
        help="dataset folder or video file (data.path); its type is detected unless "
        "data.dataset is set",
    )
    add_config_arguments(
        parser,
        f"the dataset's configs/*.yaml with --data, configs/{OWN_CONFIG} for a video or image "
        f"folder; configs/{default_config} without --data",
    )
    parser.set_defaults(default_config=default_config)
    if default_out is not None:
        parser.add_argument("--out", default=default_out, metavar="DIR", help="run directory")


def add_config_arguments(parser: argparse.ArgumentParser, default: str) -> None:
    """`--config FILE` (repeatable: overlays merged in order, as `inherit_from`) and
    `--set KEY=VALUE [KEY=VALUE ...]` (repeatable); `default` describes the config without
    `--config`."""
    parser.add_argument(
        "--config",
        action="append",
        default=None,
        metavar="FILE",
        help=f"YAML config (default: {default}); repeatable: each file's keys override the "
        "ones before, e.g. --config configs/tum.yaml --config configs/cpu.yaml",
    )
    parser.add_argument(
        "--set",
        action="extend",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="override config keys, e.g. --set camera.fx=525.0 mapping.g_max=100000 "
        "(repeatable; applied after every --config)",
    )


def overrides_from_args(args: argparse.Namespace) -> list[str]:
    """The `--set` overrides, with `--data PATH` as `data.path=PATH`."""
    overrides = list(args.set)
    if args.data is not None:
        overrides.append(f"data.path={args.data}")
    return overrides


def config_from_args(args: argparse.Namespace) -> SlamConfig:
    """The config the command runs with (see the module docstring for the choice)."""
    overrides = overrides_from_args(args)
    if args.data is None:
        return load_config(config_paths(args), overrides)
    data = config_doc(args.config or CONFIG_DIR / OWN_CONFIG, overrides).get("data")
    dataset = data.get("dataset") if isinstance(data, dict) else None
    if not dataset:
        dataset = detect_dataset(Path(args.data))
        overrides.append(f"data.dataset={dataset}")
    path = args.config
    if path is None:
        path = CONFIG_DIR / DATASET_CONFIGS.get(str(dataset), args.default_config)
    return load_config(path, overrides)


def config_paths(args: argparse.Namespace) -> list[str]:
    """The `--config` files, or the command's default config file (for a run without `--data`)."""
    if args.config:
        return list(args.config)
    return [str(CONFIG_DIR / getattr(args, "default_config", "synthetic.yaml"))]


def update_operator_params(cfg: SlamConfig) -> Any:
    """The converted DROID weights (`tracking.weights`) for the droid operator, else None."""
    if cfg.tracking.update_operator != "droid":
        return None
    from igslam_jax.tracking.convert import load_params

    return load_params(cfg.tracking.weights)


def never_initialized(cfg: SlamConfig, keyframes: int) -> str:
    """The warning line for a run whose tracking never reached its warmup."""
    return (
        f"warning: tracking never initialised: {keyframes} keyframe(s), "
        f"{cfg.tracking.warmup} needed (tracking.warmup). A frame becomes a keyframe when its "
        "mean flow exceeds hyper.motion_thresh = "
        f"{cfg.hyper.motion_thresh:g} (pixels of the 1/8 grid of a 512x384 image, at any "
        "working size); the clip may be too short or its camera too slow for that: use a "
        "longer clip, or lower it, e.g. --set hyper.motion_thresh=1.0"
    )
