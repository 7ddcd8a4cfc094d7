"""Absolute trajectory error (ATE RMSE, metres) as `evo_ape ... -a [-s]` computes it.

Association follows evo's nearest-timestamp rule: the trajectory with fewer
poses (the estimate when both have as many) keeps each of its poses whose nearest timestamp in the
other one is within `max_diff` seconds; on a tie the earlier timestamp wins. The estimated
positions are then aligned to the ground truth with Umeyama (Sim(3) for monocular runs, SE(3) for
RGB-D/stereo, or not at all) and the RMSE of the translation differences is reported.

A EuRoC `data.csv` ground truth is used as evo does: positions of the body (IMU) frame.

Shapes:
    t_gt (N,), t_est (M,) seconds; gt_xyz, est_xyz (K, 3) metres.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from igslam_jax.errors import UserError
from igslam_jax.geometry.align import apply_alignment, umeyama
from igslam_jax.io.trajectory import read_euroc_groundtruth, read_tum_trajectory

ALIGNMENTS = ("sim3", "se3", "none")
EVAL_ALIGN = "config key 'eval.align'"  # the run's choice of alignment, named in its errors


def check_alignment(align: str, name: str = "--align") -> None:
    """Raise a UserError naming `name` (the option or config key) unless `align` is known."""
    if align not in ALIGNMENTS:
        raise UserError(f"{name}: expected one of {', '.join(ALIGNMENTS)}, got {align!r}")


def _nearest(short: np.ndarray, long: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices (into short, into long) of the matches of every short stamp within max_diff."""
    if np.all(np.diff(long) >= 0):
        hi = np.searchsorted(long, short, side="right")  # first long stamp > s
        lo = hi - 1  # last long stamp <= s
        d_hi = np.where(hi < len(long), long[np.minimum(hi, len(long) - 1)] - short, np.inf)
        d_lo = np.where(lo >= 0, short - long[np.maximum(lo, 0)], np.inf)
        best = np.where(d_hi < d_lo, hi, lo)
        ok = np.minimum(d_hi, d_lo) <= max_diff
    else:  # unsorted: first minimum of |difference|
        best = np.array([int(np.argmin(np.abs(long - s))) for s in short], dtype=np.int64)
        ok = np.abs(long[best] - short) <= max_diff
    return np.flatnonzero(ok), best[ok]


def associate(
    t_gt: np.ndarray, t_est: np.ndarray, max_diff: float = 0.01
) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-timestamp association of two trajectories (evo's rule, see module docstring).

    Args:
        t_gt: (N,) ground-truth timestamps in seconds.
        t_est: (M,) estimated timestamps in seconds.
        max_diff: largest accepted |t_gt - t_est|.

    Returns:
        (K,) indices into t_gt and (K,) indices into t_est of the associated pairs.
    """
    t_gt = np.asarray(t_gt, dtype=np.float64)
    t_est = np.asarray(t_est, dtype=np.float64)
    if len(t_est) > len(t_gt):
        i_gt, i_est = _nearest(t_gt, t_est, max_diff)
    else:
        i_est, i_gt = _nearest(t_est, t_gt, max_diff)
    return i_gt, i_est


def ate_rmse(
    gt_xyz: np.ndarray, est_xyz: np.ndarray, align: str = "sim3"
) -> tuple[float, np.ndarray, tuple[float, np.ndarray, np.ndarray]]:
    """ATE RMSE of associated positions after aligning the estimate to the ground truth.

    Args:
        gt_xyz: (K, 3) ground-truth positions.
        est_xyz: (K, 3) estimated positions, row-matched to gt_xyz.
        align: "sim3" (rotation, translation and scale), "se3" (no scale) or "none".

    Returns:
        rmse in metres, (K, 3) aligned estimate s R est + t, and (s, R (3, 3), t (3,)).
    """
    check_alignment(align)
    gt_xyz = np.asarray(gt_xyz, dtype=np.float64)
    est_xyz = np.asarray(est_xyz, dtype=np.float64)
    if align == "none":
        s, R, t = 1.0, np.eye(3), np.zeros(3)
    else:
        try:
            s, R, t = umeyama(est_xyz, gt_xyz, with_scale=align == "sim3")
        except ValueError as e:
            raise UserError(f"ATE {align} alignment of {len(est_xyz)} poses: {e}") from None
    aligned = apply_alignment(est_xyz, s, R, t)
    rmse = float(np.sqrt(np.mean(np.sum((aligned - gt_xyz) ** 2, axis=1))))
    return rmse, aligned, (s, R, t)


def _is_euroc_csv(path: str | os.PathLike) -> bool:
    """EuRoC ground truth: a .csv file, or a file whose first data line is comma-separated."""
    if Path(path).suffix.lower() == ".csv":
        return True
    try:
        with open(path) as f:
            for line in f:
                if line.strip() and not line.lstrip().startswith("#"):
                    return "," in line
    except OSError:
        return False  # the TUM reader reports the problem
    return False


def read_ground_truth(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(N,) timestamps and (N, 4, 4) poses from a TUM file or a EuRoC `data.csv` (body frame)."""
    return read_euroc_groundtruth(path) if _is_euroc_csv(path) else read_tum_trajectory(path)


class AteResult(NamedTuple):
    """ATE of two trajectory files and what the association kept."""

    rmse: float  # metres
    num_matched: int
    num_gt: int
    num_est: int
    scale: float  # Sim(3) scale applied to the estimate (1 for se3/none)


def ate_result_from_files(
    gt_path: str | os.PathLike,
    est_path: str | os.PathLike,
    align: str = "sim3",
    max_diff: float = 0.01,
) -> AteResult:
    """ATE between a ground-truth file (TUM or EuRoC CSV) and a TUM estimate, with details.

    Args:
        gt_path: TUM trajectory or EuRoC `state_groundtruth_estimate0/data.csv`.
        est_path: TUM trajectory (camera-to-world, seconds).
        align: "sim3", "se3" or "none".
        max_diff: association threshold in seconds.

    Raises:
        UserError: unreadable files, no associated poses, bad alignment name.
    """
    t_gt, T_gt = read_ground_truth(gt_path)
    t_est, T_est = read_tum_trajectory(est_path)
    i_gt, i_est = associate(t_gt, t_est, max_diff)
    if len(i_gt) == 0:
        raise UserError(
            f"{est_path}: no pose within {max_diff} s of a ground-truth timestamp in {gt_path}"
        )
    rmse, _, (s, _, _) = ate_rmse(T_gt[i_gt, :3, 3], T_est[i_est, :3, 3], align)
    return AteResult(rmse, len(i_gt), len(t_gt), len(t_est), s)


def ate_from_files(
    gt_path: str | os.PathLike,
    est_path: str | os.PathLike,
    align: str = "sim3",
    max_diff: float = 0.01,
) -> float:
    """ATE RMSE in metres between a ground-truth file (TUM or EuRoC CSV) and a TUM estimate."""
    return ate_result_from_files(gt_path, est_path, align, max_diff).rmse
