"""Least-squares Sim(3) / SE(3) alignment of point sets (Umeyama 1991), host side, float64.

Used by the evaluation (ATE after aligning the estimated trajectory to ground truth).
"""

from __future__ import annotations

import numpy as onp

_RANK_TOL = 1e-9  # relative singular-value threshold for "collinear"


def _check_points(name: str, X: onp.ndarray) -> None:
    if X.ndim != 2 or X.shape[1] != 3:
        raise ValueError(f"umeyama: {name} must have shape (N, 3), got {X.shape}")
    if not onp.all(onp.isfinite(X)):
        raise ValueError(f"umeyama: {name} contains NaN or inf")
    sv = onp.linalg.svd(X - X.mean(axis=0), compute_uv=False)
    if sv[1] <= _RANK_TOL * max(sv[0], onp.finfo(onp.float64).tiny):
        raise ValueError(
            f"umeyama: {name} points are collinear or coincident; the rotation is undetermined"
        )


def umeyama(
    src: onp.ndarray, dst: onp.ndarray, with_scale: bool
) -> tuple[float, onp.ndarray, onp.ndarray]:
    """Similarity (s, R, t) minimising Σ ||dst_k − (s·R·src_k + t)||².

    Args:
        src: (N, 3) points to move (e.g. estimated positions).
        dst: (N, 3) corresponding target points (e.g. ground truth).
        with_scale: estimate s (Sim(3)); otherwise s = 1 (SE(3)).

    Returns:
        s (float), R (3, 3) rotation with det +1, t (3,).

    Raises:
        ValueError: shapes differ or are not (N, 3), N < 3, non-finite values, or either point set
            is collinear.
    """
    src = onp.asarray(src, onp.float64)
    dst = onp.asarray(dst, onp.float64)
    if src.shape != dst.shape:
        raise ValueError(f"umeyama: src {src.shape} and dst {dst.shape} differ in shape")
    if src.ndim == 2 and src.shape[0] < 3:
        raise ValueError(f"umeyama: need at least 3 point pairs, got {src.shape[0]}")
    _check_points("src", src)
    _check_points("dst", dst)

    mu_src, mu_dst = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_src, dst - mu_dst
    cov = b.T @ a / src.shape[0]  # (3, 3) cross-covariance dst × src
    U, D, Vt = onp.linalg.svd(cov)
    signs = onp.ones(3)
    if onp.linalg.det(U) * onp.linalg.det(Vt) < 0:
        signs[2] = -1.0  # reflection -> closest proper rotation
    R = (U * signs) @ Vt
    s = float(onp.sum(D * signs) / onp.mean(onp.sum(a * a, axis=1))) if with_scale else 1.0
    t = mu_dst - s * R @ mu_src
    return s, R, t


def apply_alignment(points: onp.ndarray, s: float, R: onp.ndarray, t: onp.ndarray) -> onp.ndarray:
    """s·R·p + t for each point. points: (..., 3); R: (3, 3); t: (3,). Returns (..., 3)."""
    return s * onp.asarray(points) @ onp.asarray(R).T + onp.asarray(t)
