"""A finished `igslam run` directory, read for the viewer.

Needs `config.yaml`, `map.ply`, `trajectory.txt` and `keyframes.txt`; `metrics.json` is shown
when it is readable. The ground-truth poses and the keyframes' input frames come from the
dataset the run's config names: when it cannot be opened any more (moved, deleted), the page
shows the run without them, with a warning.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as onp

from igslam_jax.commands.eval import gaussians_from_ply
from igslam_jax.config import SlamConfig, load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.errors import UserError, warn
from igslam_jax.io.trajectory import read_tum_trajectory
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.viewer.scene import Camera, Keyframe, ground_truth_in_map, to_uint8

REQUIRED = ("config.yaml", "map.ply", "trajectory.txt", "keyframes.txt")


@dataclasses.dataclass(frozen=True)
class FinishedRun:
    """What the page of a finished run shows.

    Shapes (N frames, K keyframes, G Gaussians):
        gaussians: the map of `map.ply` (capacity G, every slot valid).
        estimate: (N, 3) estimated camera positions; ground_truth: (N, 3) in the map frame
            (NaN rows where unknown) or None.
        keyframes: K keyframes in stream order.
    """

    cfg: SlamConfig
    camera: Camera
    gaussians: GaussianBuffer
    estimate: onp.ndarray
    ground_truth: onp.ndarray | None
    keyframes: tuple[Keyframe, ...]
    metrics: dict


def _metrics(path: Path) -> dict:
    """`metrics.json`, or {} with a warning when it is missing or unreadable."""
    try:
        record = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        warn(f"{path}: no metrics shown ({type(e).__name__})")
        return {}
    if not isinstance(record, dict):
        warn(f"{path}: no metrics shown (not a JSON object)")
        return {}
    return record


def _image(dataset, i: int) -> onp.ndarray | None:
    try:
        return to_uint8(dataset[i].image)
    except UserError as e:
        warn(f"keyframe at frame {i}: no thumbnail ({e})")
        return None


def load_run(run: str | Path) -> FinishedRun:
    """Read the run directory `run` (see the module docstring).

    Raises:
        UserError: `run` is not a directory, a required file is missing or malformed.
    """
    run = Path(run)
    if not run.is_dir():
        raise UserError(f"{run}: not a directory; give a finished run directory")
    for name in REQUIRED:
        if not (run / name).is_file():
            raise UserError(f"{run / name}: missing; is {run} a finished run directory?")
    cfg = load_config(run / "config.yaml")
    gaussians = gaussians_from_ply(run / "map.ply")
    stamps, c2w = read_tum_trajectory(run / "trajectory.txt")
    kf_stamps, kf_c2w = read_tum_trajectory(run / "keyframes.txt")
    kf_frames = [int(onp.argmin(onp.abs(stamps - t))) for t in kf_stamps]
    try:
        dataset = open_dataset(cfg)
        if len(dataset) != len(stamps):
            raise UserError(f"{len(dataset)} frames, the run's trajectory has {len(stamps)}")
    except UserError as e:
        warn(f"dataset of {run / 'config.yaml'}: no ground truth or thumbnails ({e})")
        dataset = None
    ground_truth = None
    if dataset is not None:
        ground_truth, why = ground_truth_in_map(c2w, dataset.gt_poses, cfg.eval.align)
        if why:
            warn(f"no ground-truth trajectory shown: {why}")
    keyframes = tuple(
        Keyframe(frame=f, c2w=pose, image=None if dataset is None else _image(dataset, f))
        for f, pose in zip(kf_frames, kf_c2w, strict=True)
    )
    return FinishedRun(
        cfg=cfg,
        camera=Camera.from_config(cfg.camera),
        gaussians=gaussians,
        estimate=c2w[:, :3, 3],
        ground_truth=ground_truth,
        keyframes=keyframes,
        metrics=_metrics(run / "metrics.json"),
    )
