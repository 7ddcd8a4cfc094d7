"""Writers of tiny on-disk sequences in the exact dataset formats, plus test-content generators.

Every writer takes RGB uint8 colour (N, H, W, 3), depth in metres (N, H, W) and camera-to-world
poses (N, 4, 4) and lays them out as the real dataset does (TUM, Replica, ScanNet, EuRoC). Depth
is stored as round(depth * scale) in uint16, so depth given as k / scale round-trips exactly.
Quaternions are written with scipy (independent of igslam_jax.io.trajectory).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as onp
from scipy.spatial.transform import Rotation

EUROC_HEADER_IMAGES = "#timestamp [ns],filename\n"
EUROC_HEADER_GT = (
    "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
    "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
    "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
    "b_a_RS_S_z [m s^-2]\n"
)


# JPEG (quality 95, OpenCV's default 4:2:0 chroma subsampling, as the real datasets) of
# `smooth_rgb` content, then a 2x bilinear downscale: measured max error 11.3/255 and mean
# error 1.7/255 per channel on 32x64 images. The tolerances leave room above those.
JPEG_MAX_ERR = 16 / 255
JPEG_MEAN_ERR = 3 / 255


def assert_jpeg_close(image: onp.ndarray, ref: onp.ndarray) -> None:
    """Compare a decoded-JPEG working image (H, W, 3) in [0, 1] with its lossless reference."""
    err = onp.abs(image.astype(onp.float64) - ref)
    assert err.max() <= JPEG_MAX_ERR, err.max() * 255
    assert err.mean() <= JPEG_MEAN_ERR, err.mean() * 255


# ----------------------------------------------------------------------------------------------
# content generators


def smooth_rgb(n: int, h: int, w: int, seed: int = 0) -> onp.ndarray:
    """(n, h, w, 3) uint8 smooth colour images (low-frequency sinusoids; JPEG-friendly)."""
    rng = onp.random.default_rng(seed)
    y, x = onp.mgrid[0:h, 0:w] / max(h, w)
    out = onp.empty((n, h, w, 3), onp.uint8)
    for i in range(n):
        for c in range(3):
            fx, fy, ph = rng.uniform(0.5, 2.0), rng.uniform(0.5, 2.0), rng.uniform(0, 2 * onp.pi)
            v = 0.5 + 0.4 * onp.sin(2 * onp.pi * (fx * x + fy * y) + ph)
            out[i, :, :, c] = onp.round(255 * v)
    return out


def random_rgb(n: int, h: int, w: int, seed: int = 0) -> onp.ndarray:
    """(n, h, w, 3) uint8 uniform noise (for lossless formats)."""
    return onp.random.default_rng(seed).integers(0, 256, (n, h, w, 3), dtype=onp.uint8)


def random_depth(n: int, h: int, w: int, scale: float, seed: int = 0) -> onp.ndarray:
    """(n, h, w) float64 metres = uint16 / scale in [0.5, 5] m, ~10 % zeros (missing)."""
    rng = onp.random.default_rng(seed)
    raw = onp.round(rng.uniform(0.5, 5.0, (n, h, w)) * scale)
    raw[rng.uniform(size=raw.shape) < 0.1] = 0
    return raw / scale


def random_poses(n: int, seed: int = 0) -> onp.ndarray:
    """(n, 4, 4) float64 random rigid transforms (translations within +-2 m)."""
    rng = onp.random.default_rng(seed)
    T = onp.tile(onp.eye(4), (n, 1, 1))
    T[:, :3, :3] = Rotation.random(n, random_state=seed).as_matrix()
    T[:, :3, 3] = rng.uniform(-2, 2, (n, 3))
    return T


def bilinear_downscale(img: onp.ndarray, s: int) -> onp.ndarray:
    """Reference for cv2 INTER_LINEAR at an even integer factor s (float64, unrounded).

    cv2 samples src = s * dst + (s - 1) / 2, i.e. the mean of the central 2x2 pixels of each
    s x s block (an independent formula, not a call to cv2).
    """
    a = img.astype(onp.float64)
    o = s // 2
    return 0.25 * (
        a[o - 1 :: s, o - 1 :: s] + a[o::s, o - 1 :: s] + a[o - 1 :: s, o::s] + a[o::s, o::s]
    )


# ----------------------------------------------------------------------------------------------
# primitive writers


def write_png_rgb(path: Path, rgb: onp.ndarray) -> None:
    """Write (H, W, 3) uint8 RGB as a PNG (or JPEG by suffix, quality 95)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if path.suffix.lower() in (".jpg", ".jpeg") else []
    assert cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)


def write_depth_png(path: Path, depth_m: onp.ndarray, scale: float) -> None:
    """Write (H, W) metres as a 16-bit PNG of round(depth * scale)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), onp.round(depth_m * scale).astype(onp.uint16))


def write_calib(path: Path, values: list[float]) -> Path:
    """Write a DROID calibration file `fx fy cx cy [k1 k2 p1 p2 [k3]]`."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(" ".join(repr(float(v)) for v in values) + "\n")
    return path


def _quat_xyzw(T: onp.ndarray) -> onp.ndarray:
    return Rotation.from_matrix(T[:, :3, :3]).as_quat()  # (N, 4) x, y, z, w


# ----------------------------------------------------------------------------------------------
# dataset layouts


def _numbers_line(values) -> str:
    """One text line of the values, exactly (%.17g), space-separated."""
    return " ".join(f"{v:.17g}" for v in values) + "\n"


def write_tum(
    root: Path,
    rgb: onp.ndarray,
    depth_m: onp.ndarray,
    t_rgb: onp.ndarray,
    t_depth: onp.ndarray,
    t_gt: onp.ndarray,
    c2w_gt: onp.ndarray,
    depth_scale: float = 5000.0,
) -> Path:
    """TUM RGB-D folder: rgb/, depth/, rgb.txt, depth.txt, groundtruth.txt (3 comment lines each).

    Args:
        rgb: (N, H, W, 3) uint8; depth_m: (M, H, W); t_rgb: (N,); t_depth: (M,);
        t_gt: (G,); c2w_gt: (G, 4, 4).
    """
    root.mkdir(parents=True, exist_ok=True)
    lines = ["# color images\n", "# file: 'fixture.bag'\n", "# timestamp filename\n"]
    for t, im in zip(t_rgb, rgb, strict=True):
        name = f"rgb/{t:.6f}.png"
        write_png_rgb(root / name, im)
        lines.append(f"{t:.6f} {name}\n")
    (root / "rgb.txt").write_text("".join(lines))
    lines = ["# depth maps\n", "# file: 'fixture.bag'\n", "# timestamp filename\n"]
    for t, d in zip(t_depth, depth_m, strict=True):
        name = f"depth/{t:.6f}.png"
        write_depth_png(root / name, d, depth_scale)
        lines.append(f"{t:.6f} {name}\n")
    (root / "depth.txt").write_text("".join(lines))
    q = _quat_xyzw(c2w_gt)
    lines = [
        "# ground truth trajectory\n",
        "# file: 'fixture.bag'\n",
        "# timestamp tx ty tz qx qy qz qw\n",
    ]
    for t, T, qq in zip(t_gt, c2w_gt, q, strict=True):
        lines.append(f"{t:.6f} {_numbers_line((*T[:3, 3], *qq))}")
    (root / "groundtruth.txt").write_text("".join(lines))
    return root


def write_replica(
    root: Path,
    rgb: onp.ndarray,
    depth_m: onp.ndarray,
    c2w: onp.ndarray,
    depth_scale: float = 6553.5,
    color_suffix: str = ".jpg",
) -> Path:
    """Replica (NICE-SLAM) folder: results/frame%06d.jpg, results/depth%06d.png, traj.txt."""
    for i, (im, d) in enumerate(zip(rgb, depth_m, strict=True)):
        write_png_rgb(root / "results" / f"frame{i:06d}{color_suffix}", im)
        write_depth_png(root / "results" / f"depth{i:06d}.png", d, depth_scale)
    rows = [_numbers_line(T.reshape(-1)) for T in c2w]
    (root / "traj.txt").write_text("".join(rows))
    return root


def write_scannet(
    root: Path,
    rgb: onp.ndarray,
    depth_m: onp.ndarray,
    c2w: onp.ndarray,
    frames: bool = True,
    depth_scale: float = 1000.0,
) -> Path:
    """ScanNet SensReader export: [frames/]{color/<i>.jpg, depth/<i>.png, pose/<i>.txt}."""
    base = root / "frames" if frames else root
    for i, (im, d, T) in enumerate(zip(rgb, depth_m, c2w, strict=True)):
        write_png_rgb(base / "color" / f"{i}.jpg", im)
        write_depth_png(base / "depth" / f"{i}.png", d, depth_scale)
        (base / "pose").mkdir(parents=True, exist_ok=True)
        (base / "pose" / f"{i}.txt").write_text("".join(_numbers_line(row) for row in T))
    return root


def write_euroc(
    root: Path,
    gray: onp.ndarray,
    t_ns: onp.ndarray,
    t_gt_ns: onp.ndarray,
    T_world_body: onp.ndarray,
    T_bs: onp.ndarray | None = None,
) -> Path:
    """EuRoC ASL folder: mav0/cam0/{data.csv, data/<t>.png, [sensor.yaml]} and the GT CSV.

    Args:
        gray: (N, H, W) uint8 grayscale images; t_ns: (N,) int64 nanoseconds.
        t_gt_ns: (G,) int64; T_world_body: (G, 4, 4) body (IMU) poses.
        T_bs: (4, 4) cam0 -> body written to sensor.yaml; None writes no sensor.yaml.
    """
    cam0 = root / "mav0" / "cam0"
    (cam0 / "data").mkdir(parents=True, exist_ok=True)
    lines = [EUROC_HEADER_IMAGES]
    for t, im in zip(t_ns, gray, strict=True):
        assert cv2.imwrite(str(cam0 / "data" / f"{int(t)}.png"), im)
        lines.append(f"{int(t)},{int(t)}.png\n")
    (cam0 / "data.csv").write_text("".join(lines))
    if T_bs is not None:
        data = ", ".join(f"{v:.17g}" for v in T_bs.reshape(-1))
        (cam0 / "sensor.yaml").write_text(
            "# General sensor definitions.\nsensor_type: camera\ncomment: VI-Sensor cam0\n\n"
            f"# Sensor extrinsics wrt. the body-frame.\nT_BS:\n  cols: 4\n  rows: 4\n"
            f"  data: [{data}]\n\n# Camera specific definitions.\nrate_hz: 20\n"
            "resolution: [752, 480]\ncamera_model: pinhole\n"
            "intrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\n"
            "distortion_model: radial-tangential\n"
            "distortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n"
        )
    gt_dir = root / "mav0" / "state_groundtruth_estimate0"
    gt_dir.mkdir(parents=True, exist_ok=True)
    q = _quat_xyzw(T_world_body)[:, [3, 0, 1, 2]]  # w, x, y, z
    lines = [EUROC_HEADER_GT]
    for t, T, qq in zip(t_gt_ns, T_world_body, q, strict=True):
        vals = [*T[:3, 3], *qq, 0.1, -0.2, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        lines.append(f"{int(t)}," + ",".join(f"{v:.17g}" for v in vals) + "\n")
    (gt_dir / "data.csv").write_text("".join(lines))
    return root


def write_folder(root: Path, rgb: onp.ndarray, suffix: str = ".png") -> list[Path]:
    """Image folder: img_<i><suffix> (unpadded numbers, so name order differs from natural)."""
    paths = []
    for i, im in enumerate(rgb):
        p = root / f"img_{i}{suffix}"
        write_png_rgb(p, im)
        paths.append(p)
    return paths


def write_video(path: Path, rgb: onp.ndarray, fps: float) -> Path:
    """Lossless FFV1 .avi of (N, H, W, 3) uint8 RGB frames."""
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = rgb.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), fps, (w, h))
    assert writer.isOpened()
    for im in rgb:
        writer.write(cv2.cvtColor(im, cv2.COLOR_RGB2BGR))
    writer.release()
    return path
