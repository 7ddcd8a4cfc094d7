"""PNG plots of a run: trajectory top view against ground truth, and a per-frame metric curve."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as onp  # noqa: E402

from igslam_jax.io.atomic import write_bytes_atomic  # noqa: E402


def _save(fig, path: str | Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    write_bytes_atomic(path, buf.getvalue())


def plot_trajectory(
    path: str | Path,
    est_xyz: onp.ndarray,  # (N, 3) estimated positions (already aligned to GT when GT exists)
    gt_xyz: onp.ndarray | None = None,  # (M, 3) ground-truth positions
    keyframe_xyz: onp.ndarray | None = None,  # (K, 3) keyframe positions
    title: str = "trajectory (top view)",
) -> None:
    """Top view (x-z plane, the OpenCV ground plane) of the estimate against ground truth."""
    fig, ax = plt.subplots(figsize=(6, 5))
    if gt_xyz is not None and len(gt_xyz):
        ax.plot(gt_xyz[:, 0], gt_xyz[:, 2], "k--", lw=1.2, label="ground truth")
    ax.plot(est_xyz[:, 0], est_xyz[:, 2], "-", color="tab:blue", lw=1.5, label="estimate")
    if keyframe_xyz is not None and len(keyframe_xyz):
        ax.plot(
            keyframe_xyz[:, 0], keyframe_xyz[:, 2], "o", ms=3, color="tab:orange", label="keyframes"
        )
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)
    _save(fig, path)


def plot_per_frame(
    path: str | Path, frames: list[int], values: list[float], ylabel: str, title: str = ""
) -> None:
    """A per-frame metric (e.g. PSNR of every evaluated frame) with its mean."""
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.plot(frames, values, "o-", ms=3)
    if len(values):
        mean = float(onp.mean(values))
        ax.axhline(mean, color="tab:red", lw=1, ls="--", label=f"mean {mean:.2f}")
        ax.legend()
    ax.set_xlabel("frame")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.set_title(title or ylabel)
    _save(fig, path)
