"""The clean inputs the bad-input harness mutates: a tiny sequence in every dataset layout, a
finished run directory, a run directory to resume, trajectories, and the config that reads them.

`build_base(root)` writes them once per test module (4 frames of 64 x 48, a few KB each);
each harness row works on a copy of the parts it names. The run directories' `config.yaml`
point at the copy of the TUM sequence in `root`.
"""

from __future__ import annotations

import sys
import types
from pathlib import Path

import numpy as onp

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from fixtures import (  # noqa: E402
    random_depth,
    random_poses,
    smooth_rgb,
    write_calib,
    write_euroc,
    write_folder,
    write_replica,
    write_scannet,
    write_tum,
    write_video,
)

N, H, W = 4, 48, 64
INTRINSICS = [48.0, 48.0, 31.5, 23.5]
T0 = 1.0  # TUM timestamps T0 + i / 30 s
CAMERA = (
    "camera:\n  H: 48\n  W: 64\n  fx: 48.0\n  fy: 48.0\n  cx: 31.5\n  cy: 23.5\n"
    "  H_out: 48\n  W_out: 64\n"
)


def config_text() -> str:
    """The config every dataset row reads with: the built-in scene's settings at 64 x 48, the
    dataset type left to the detection from `--data`."""
    from igslam_jax.config import CONFIG_DIR

    return f"inherit_from: {CONFIG_DIR / 'synthetic.yaml'}\ndata:\n  dataset: ''\n{CAMERA}"


def _sequence() -> tuple[onp.ndarray, onp.ndarray, onp.ndarray]:
    """(N, H, W, 3) uint8 colour, (N, H, W) metres depth, (N, 4, 4) camera-to-world."""
    depth = random_depth(N, H, W, 5000.0)
    depth[depth == 0] = 1.0  # every layout's depth scale keeps it exactly
    return smooth_rgb(N, H, W), depth, random_poses(N)


def _gaussians(n: int = 8) -> types.SimpleNamespace:
    """A tiny valid map, in the fields `write_ply` reads."""
    rng = onp.random.default_rng(0)
    quats = rng.normal(size=(n, 4))
    return types.SimpleNamespace(
        means=rng.normal(size=(n, 3)),
        log_scales=onp.full((n, 3), -3.0),
        quats=quats / onp.linalg.norm(quats, axis=1, keepdims=True),
        logit_opacities=onp.zeros(n),
        colors=rng.uniform(size=(n, 3)),
        valid=onp.ones(n, bool),
    )


def _datasets(root: Path) -> None:
    rgb, depth, c2w = _sequence()
    t = T0 + onp.arange(N) / 30.0
    write_tum(root / "tum", rgb, depth, t, t, t, c2w)
    write_replica(root / "replica", rgb, depth, c2w)
    write_scannet(root / "scannet", rgb, depth, c2w)
    t_ns = (10**9 + onp.arange(N) * 50_000_000).astype(onp.int64)
    gray = rgb[..., 0].copy()
    write_euroc(root / "euroc", gray, t_ns, t_ns, c2w)
    write_folder(root / "folder", rgb)
    write_calib(root / "folder" / "calib.txt", INTRINSICS)
    write_video(root / "video" / "clip.avi", rgb, 10.0)
    write_calib(root / "video" / "calib.txt", INTRINSICS)
    (root / "cam.yaml").write_text(config_text())


def _trajectories(root: Path) -> None:
    """traj/gt.txt and traj/est.txt: 6 poses 0.1 s apart along a curve, the estimate scaled."""
    from igslam_jax.io.trajectory import write_tum_trajectory

    t = onp.arange(6) * 0.1
    c2w = onp.tile(onp.eye(4), (6, 1, 1))
    c2w[:, :3, 3] = onp.stack([t, t**2, onp.sin(3 * t)], axis=1)
    (root / "traj").mkdir()
    write_tum_trajectory(root / "traj" / "gt.txt", t, c2w)
    est = c2w.copy()
    est[:, :3, 3] *= 2.0
    write_tum_trajectory(root / "traj" / "est.txt", t, est)


def _run_dirs(root: Path) -> None:
    """run/: a finished run of the TUM sequence; resume/: one stopped after its first
    checkpoint (a valid state of its config, kept as the previous generation too)."""
    from igslam_jax import slam
    from igslam_jax.config import load_config
    from igslam_jax.data.registry import open_dataset, resolve_camera
    from igslam_jax.io.checkpoint import previous_path, save_checkpoint
    from igslam_jax.io.ply import write_ply
    from igslam_jax.io.rundir import write_config, write_metrics
    from igslam_jax.io.trajectory import write_tum_trajectory

    cfg = load_config(root / "cam.yaml", [f"data.path={root / 'tum'}", "data.dataset=tum"])
    dataset = open_dataset(cfg)
    cfg = resolve_camera(cfg, dataset)
    run = root / "run"
    run.mkdir()
    write_config(run, cfg)
    write_tum_trajectory(run / "trajectory.txt", dataset.timestamps, dataset.gt_poses)
    write_tum_trajectory(run / "keyframes.txt", dataset.timestamps[:2], dataset.gt_poses[:2])
    write_ply(run / "map.ply", _gaussians())
    write_metrics(run, {"psnr": 20.0, "fps": 1.5, "seconds": {"first_step": 3.0}, "no_post": {}})
    resume = root / "resume"
    resume.mkdir()
    write_config(resume, cfg)
    state = slam.init_state(cfg, cfg.hyper.to_hyper(), dataset[0])
    meta = {"next_frame": 1, "elapsed_s": 1.0, "bad_frames": {}}
    save_checkpoint(resume / "checkpoint.npz", state, meta)
    save_checkpoint(resume / "checkpoint.npz", state, meta)
    assert previous_path(resume / "checkpoint.npz").is_file()


def build_base(root: Path) -> Path:
    """Write every clean input under `root` (see the module docstring); returns `root`."""
    _datasets(root)
    _trajectories(root)
    _run_dirs(root)
    return root
