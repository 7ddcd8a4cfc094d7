"""Trajectory files: TUM `timestamp tx ty tz qx qy qz qw` and the EuRoC ground-truth CSV.

TUM files hold camera-to-world poses in seconds with a scalar-last quaternion (the format of
the TUM benchmark and of evo). The EuRoC `state_groundtruth_estimate0/data.csv` holds
world-from-body (IMU) poses with nanosecond timestamps and a scalar-first quaternion in 17
comma-separated columns.

Shapes:
    timestamps: (N,) float64 seconds
    c2w, T_world_body: (N, 4, 4) float64 homogeneous poses
    quaternions: (N, 4) float64 in (x, y, z, w) order
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from igslam_jax.errors import UserError, warn, where
from igslam_jax.io.atomic import write_text_atomic
from igslam_jax.io.text_rows import content_lines, parse_floats

_TUM_HEADER = "# timestamp tx ty tz qx qy qz qw (camera-to-world, seconds)\n"
_EUROC_COLUMNS = 17
_MIN_QUAT_NORM = 1e-8


def quat_xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices from quaternions (normalised first).

    Args:
        q: (..., 4) quaternions (x, y, z, w), any non-zero norm.

    Returns:
        (..., 3, 3) rotation matrices.
    """
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def matrix_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) with w >= 0 from rotation matrices.

    Args:
        R: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) quaternions (x, y, z, w).
    """
    R = np.asarray(R, dtype=np.float64)

    def m(i, j):
        return R[..., i, j]

    tr = m(0, 0) + m(1, 1) + m(2, 2)
    # Row i of K is 4 q_i (x, y, z, w); the row with the largest diagonal entry is well conditioned.
    rows = [
        [1 + 2 * m(0, 0) - tr, m(0, 1) + m(1, 0), m(0, 2) + m(2, 0), m(2, 1) - m(1, 2)],
        [m(0, 1) + m(1, 0), 1 + 2 * m(1, 1) - tr, m(1, 2) + m(2, 1), m(0, 2) - m(2, 0)],
        [m(0, 2) + m(2, 0), m(1, 2) + m(2, 1), 1 + 2 * m(2, 2) - tr, m(1, 0) - m(0, 1)],
        [m(2, 1) - m(1, 2), m(0, 2) - m(2, 0), m(1, 0) - m(0, 1), 1 + tr],
    ]
    K = np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)  # (..., 4, 4)
    best = np.argmax(np.diagonal(K, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(K, best[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def _poses(t: np.ndarray, q_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4, 4) homogeneous poses from (N, 3) translations and (N, 4) xyzw quaternions."""
    T = np.zeros((len(t), 4, 4))
    T[:, :3, :3] = quat_xyzw_to_matrix(q_xyzw)
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


def _read_lines(path: str | os.PathLike) -> list[str]:
    try:
        return Path(path).read_text().splitlines()
    except FileNotFoundError:
        raise UserError(f"{path}: trajectory file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read trajectory file ({e})") from None


def _parse_rows(
    path: str | os.PathLike, sep: str | None, ncols: int, what: str
) -> tuple[list[int], np.ndarray]:
    """Numeric rows of a text table; `#` comments and blank lines skipped.

    Returns the 1-based line numbers and a (N, ncols) float64 array.
    """
    linenos, rows = [], []
    for lineno, s in content_lines(_read_lines(path)):
        fields = [f.strip() for f in s.split(sep)]
        if len(fields) != ncols:
            raise UserError(
                f"{where(path, lineno)}: expected {ncols} {what} columns, found {len(fields)}"
            )
        linenos.append(lineno)
        rows.append(parse_floats(path, lineno, fields, what))
    if not rows:
        raise UserError(f"{path}: no poses in {what} file")
    return linenos, np.asarray(rows, dtype=np.float64)


def timestamp_warnings(
    path: str | os.PathLike, linenos: list[int], t: np.ndarray, unit: str = "s"
) -> list[str]:
    """Warning lines for timestamps that repeat or go back in time, naming the first line of
    each kind (a nearest-time association of such a file silently picks one of the poses).

    Args:
        path: the file, for the messages.
        linenos: (N,) 1-based line of each row.
        t: (N,) timestamps of the rows, in file order.
        unit: the timestamps' unit, for the messages.
    """
    t = np.asarray(t, dtype=np.float64)
    digits = 0 if unit == "ns" else 6

    def show(x: float) -> str:
        return f"{x:.{digits}f} {unit}"

    out = []
    _, first, counts = np.unique(t, return_index=True, return_counts=True)
    dup = np.setdiff1d(np.arange(len(t)), first)  # rows whose time an earlier row has
    if dup.size:
        i = int(dup[0])
        j = int(np.flatnonzero(t == t[i])[0])
        out.append(
            f"{where(path, linenos[i])}: duplicate timestamp {show(t[i])} (as on line "
            f"{linenos[j]}; {int(np.sum(counts > 1))} repeated time(s) in the file); poses are "
            "associated by nearest time, which takes one of them"
        )
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0]) + 1
        out.append(
            f"{where(path, linenos[i])}: timestamp {show(t[i])} is earlier than line "
            f"{linenos[i - 1]}'s ({show(t[i - 1])}); the file is out of order "
            f"({back.size} place(s))"
        )
    return out


def _check_quats(path: str | os.PathLike, linenos: list[int], q: np.ndarray) -> None:
    norms = np.linalg.norm(q, axis=-1)
    bad = np.flatnonzero(norms < _MIN_QUAT_NORM)
    if bad.size:
        raise UserError(f"{where(path, linenos[bad[0]])}: quaternion has zero norm")


def read_tum_trajectory(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM trajectory file.

    Args:
        path: text file with `timestamp tx ty tz qx qy qz qw` lines (camera-to-world).

    Returns:
        timestamps (N,) float64 seconds and c2w (N, 4, 4) float64.

    Raises:
        UserError: missing file, or a malformed line (named as `path:line`). Repeated or
            decreasing timestamps are warned about (`timestamp_warnings`), not refused.
    """
    linenos, a = _parse_rows(path, None, 8, "TUM trajectory")
    _check_quats(path, linenos, a[:, 4:8])
    for message in timestamp_warnings(path, linenos, a[:, 0]):
        warn(message)
    return a[:, 0].copy(), _poses(a[:, 1:4], a[:, 4:8])


def write_tum_trajectory(path: str | os.PathLike, timestamps: np.ndarray, c2w: np.ndarray) -> None:
    """Write a TUM trajectory file atomically (`igslam_jax.io.atomic`, mode 0644 as every output).

    Args:
        path: output file.
        timestamps: (N,) seconds.
        c2w: (N, 4, 4) camera-to-world poses.
    """
    timestamps = np.asarray(timestamps, dtype=np.float64)
    c2w = np.asarray(c2w, dtype=np.float64)
    if c2w.ndim != 3 or c2w.shape[1:] != (4, 4) or timestamps.shape != (len(c2w),):
        raise ValueError(
            f"need (N,) timestamps and (N, 4, 4) poses, got {timestamps.shape}, {c2w.shape}"
        )
    q = matrix_to_quat_xyzw(c2w[:, :3, :3])
    table = np.concatenate([timestamps[:, None], c2w[:, :3, 3], q], axis=1)
    buf = io.StringIO()
    buf.write(_TUM_HEADER)
    np.savetxt(buf, table, fmt=["%.9f"] + ["%.12f"] * 7)
    write_text_atomic(path, buf.getvalue())


def read_euroc_groundtruth(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read an EuRoC/ASL `state_groundtruth_estimate0/data.csv`.

    Columns: `#timestamp [ns], p_RS_R_x, p_RS_R_y, p_RS_R_z, q_RS_w, q_RS_x, q_RS_y, q_RS_z`, then
    velocity and biases (ignored); 17 in all.

    Args:
        path: the CSV file.

    Returns:
        timestamps (N,) float64 seconds and T_world_body (N, 4, 4) float64 (body = IMU frame).

    Raises:
        UserError: missing file, or a malformed line (named as `path:line`).
    """
    linenos, a = _parse_rows(path, ",", _EUROC_COLUMNS, "EuRoC ground-truth")
    q_wxyz = a[:, 4:8]
    _check_quats(path, linenos, q_wxyz)
    for message in timestamp_warnings(path, linenos, a[:, 0], unit="ns"):
        warn(message)
    return a[:, 0] / 1e9, _poses(a[:, 1:4], q_wxyz[:, [1, 2, 3, 0]])
