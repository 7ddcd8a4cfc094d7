"""Shared reader machinery: image/depth preparation, stream clipping and the file-list dataset.

Every reader turns a raw frame into the working geometry with the rule the DROID-derived loaders
(GO-SLAM, IG-SLAM) share, so that the official per-dataset intrinsics apply unchanged:

1. colour only: `cv2.undistort` with the raw K when `camera.distortion` is set (or a precomputed
   rectification remap, EuRoC);
2. `cv2.resize` bilinear to (W_out + 2 W_edge) x (H_out + 2 H_edge), aspect not preserved;
3. crop H_edge rows / W_edge columns from each side; colour / 255 -> float32 RGB in [0, 1].

Depth is never undistorted: metres, NaN/inf -> 0 (missing), nearest resize, same crop. The
intrinsics follow `CameraConfig.intrinsics_out()`.

Shapes:
    raw colour: (H, W, 3) uint8 RGB (grayscale (H, W) is replicated to 3 channels)
    raw depth: (H, W) float metres
    prepared colour: (H_out, W_out, 3) float32; prepared depth: (H_out, W_out) float32
"""

from __future__ import annotations

import functools
import re
from pathlib import Path

import cv2
import numpy as onp

from igslam_jax.config import CameraConfig, DataConfig, SlamConfig
from igslam_jax.data.frame import DepthUnreadable, Frame
from igslam_jax.data.frame_list import FrameList
from igslam_jax.data.working_size import with_working_size
from igslam_jax.errors import UserError

# EuRoC cam0 (its sensor.yaml calibration) and the ORB-SLAM2 stereo rectification of the left
# camera, which DROID's EuRoC evaluation and IG-SLAM's loader use; configs/euroc.yaml holds the
# rectified intrinsics.
EUROC_K = onp.array([[458.654, 0.0, 367.215], [0.0, 457.296, 248.375], [0.0, 0.0, 1.0]])
EUROC_DIST = onp.array([-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05])
EUROC_R_RECT = onp.array(
    [
        [0.999966347530033, -0.001422739138722922, 0.008079580483432283],
        [0.001365741834644127, 0.9999741760894847, 0.007055629199258132],
        [-0.008089410156878961, -0.007044357138835809, 0.9999424675829176],
    ]
)
EUROC_K_RECT = onp.array(
    [
        [435.2046959714599, 0.0, 367.4517211914062],
        [0.0, 435.2046959714599, 252.2008514404297],
        [0.0, 0.0, 1.0],
    ]
)
EUROC_T_BS = onp.array(  # cam0 -> body (IMU)
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0.0, 0.0, 0.0, 1.0],
    ]
)


@functools.lru_cache(maxsize=4)
def euroc_rectify_maps(width: int = 752, height: int = 480) -> tuple[onp.ndarray, onp.ndarray]:
    """Left-camera rectification maps (computed once per size, returned read-only).

    Returns:
        map_x, map_y: (height, width) float32 raw-image coordinates sampled per rectified pixel.
    """
    maps = cv2.initUndistortRectifyMap(
        EUROC_K, EUROC_DIST, EUROC_R_RECT, EUROC_K_RECT, (width, height), cv2.CV_32FC1
    )
    for m in maps:
        m.flags.writeable = False  # shared by every caller through the cache
    return maps


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def natural_sorted(paths: list[Path]) -> list[Path]:
    """Sort file paths by name with digit runs compared as numbers (frame2 < frame10)."""
    return sorted(paths, key=_natural_key)


def require_dir(path: Path, what: str) -> Path:
    """`path` if it is a folder, else a UserError naming it."""
    if not path.is_dir():
        raise UserError(f"{path}: {what} folder not found")
    return path


def require_file(path: Path, what: str) -> Path:
    """`path` if it is a file, else a UserError naming it."""
    if not path.is_file():
        raise UserError(f"{path}: {what} not found")
    return path


def read_rgb(path: Path) -> onp.ndarray:
    """Read a colour or grayscale image file as RGB uint8.

    Returns:
        (H, W, 3) uint8 RGB; grayscale files are replicated to three channels.
    """
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise UserError(f"{path}: cannot read image (missing, unreadable or corrupt)")
    if img.dtype != onp.uint8:
        raise UserError(f"{path}: expected an 8-bit image, got {img.dtype}")
    return to_rgb(img)


def to_rgb(img: onp.ndarray) -> onp.ndarray:
    """OpenCV channel order -> RGB: (H, W) gray, (H, W, 3) BGR or (H, W, 4) BGRA -> (H, W, 3)."""
    if img.ndim == 2:
        return onp.repeat(img[:, :, None], 3, axis=2)
    if img.shape[2] == 4:
        return cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_depth(path: Path, scale: float) -> onp.ndarray:
    """Read a 16-bit depth PNG and divide by `scale` (e.g. png_depth_scale) -> (H, W) float32 m."""
    d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if d is None:
        raise UserError(f"{path}: cannot read depth image (missing, unreadable or corrupt)")
    if d.ndim != 2 or d.dtype.kind not in "uif":
        raise UserError(f"{path}: expected a single-channel depth image, got {d.shape} {d.dtype}")
    return (d.astype(onp.float64) / scale).astype(onp.float32)


def check_size(img: onp.ndarray, expect_hw: tuple[int, int], name: str, what: str) -> None:
    """Raise a UserError naming `name` when img's (H, W) differs from `expect_hw`."""
    h, w = img.shape[:2]
    if (h, w) != tuple(expect_hw):
        raise UserError(
            f"{name}: image size differs: {w}x{h}, expected {expect_hw[1]}x{expect_hw[0]} ({what})"
        )


def _resize_crop(img: onp.ndarray, cam: CameraConfig, interpolation: int) -> onp.ndarray:
    size = (cam.W_out + 2 * cam.W_edge, cam.H_out + 2 * cam.H_edge)  # (width, height)
    if img.shape[1] != size[0] or img.shape[0] != size[1]:
        img = cv2.resize(img, size, interpolation=interpolation)
    return img[cam.H_edge : cam.H_edge + cam.H_out, cam.W_edge : cam.W_edge + cam.W_out]


def prepare_image(
    rgb: onp.ndarray,
    cam: CameraConfig,
    *,
    name: str = "image",
    expect_hw: tuple[int, int] | None = None,
    remap: tuple[onp.ndarray, onp.ndarray] | None = None,
) -> onp.ndarray:
    """Raw colour -> working colour (undistort or remap, bilinear resize, crop, / 255).

    Args:
        rgb: (H, W, 3) uint8 RGB raw image.
        cam: camera; `distortion` (if any) undistorts with the raw K (fx, fy, cx, cy).
        name: source file, for error messages.
        expect_hw: raw (H, W) the image must have; default (cam.H, cam.W).
        remap: (map_x, map_y) each (H, W) float32, applied instead of `cam.distortion`
            (EuRoC rectification, `euroc_rectify_maps`).

    Returns:
        (H_out, W_out, 3) float32 RGB in [0, 1].
    """
    if expect_hw is None:
        check_size(rgb, (cam.H, cam.W), name, "camera.H x camera.W")
    else:
        check_size(rgb, expect_hw, name, "the first frame's size")
    if remap is not None:
        rgb = cv2.remap(rgb, remap[0], remap[1], cv2.INTER_LINEAR)
    elif cam.distortion:
        K = onp.array([[cam.fx, 0.0, cam.cx], [0.0, cam.fy, cam.cy], [0.0, 0.0, 1.0]])
        rgb = cv2.undistort(rgb, K, onp.asarray(cam.distortion, onp.float64))
    out = _resize_crop(rgb, cam, cv2.INTER_LINEAR)
    return (out.astype(onp.float32) / 255.0).astype(onp.float32)


def prepare_depth(depth_m: onp.ndarray, cam: CameraConfig, *, name: str = "depth") -> onp.ndarray:
    """Raw depth (metres) -> working depth: NaN/inf -> 0, nearest resize, crop.

    Args:
        depth_m: (cam.H, cam.W) depth in metres, 0 = missing.
        cam: camera.
        name: source file, for error messages.

    Returns:
        (H_out, W_out) float32 metres, 0 = missing.
    """
    check_size(depth_m, (cam.H, cam.W), name, "camera.H x camera.W")
    d = onp.where(onp.isfinite(depth_m), depth_m, 0.0).astype(onp.float32)
    return onp.ascontiguousarray(_resize_crop(d, cam, cv2.INTER_NEAREST))


def select_indices(n: int, data: DataConfig, what: str) -> onp.ndarray:
    """Positions kept by `data.start_idx`, `data.stride`, `data.max_frames` out of `n` frames.

    Args:
        n: frames in the (associated) sequence.
        data: the data config.
        what: the sequence (folder/file), for error messages.

    Returns:
        (M,) int64 positions, M >= 1.
    """
    if n == 0:
        raise UserError(f"{what}: no frames found")
    if data.start_idx >= n:
        raise UserError(
            f"config key 'data.start_idx': {data.start_idx} but {what} has only {n} frames"
        )
    idx = onp.arange(data.start_idx, n, data.stride)
    return idx[: data.max_frames] if data.max_frames else idx


def nearest(t_ref: onp.ndarray, t_query: onp.ndarray) -> tuple[onp.ndarray, onp.ndarray]:
    """Nearest reference time for each query time.

    Args:
        t_ref: (M,) reference times, any order, M >= 1.
        t_query: (N,) query times.

    Returns:
        (N,) int64 positions into t_ref and (N,) float64 absolute time differences.
    """
    t_ref = onp.asarray(t_ref, onp.float64)
    t_query = onp.asarray(t_query, onp.float64)
    order = onp.argsort(t_ref, kind="stable")
    ts = t_ref[order]
    hi = onp.clip(onp.searchsorted(ts, t_query), 1, len(ts) - 1) if len(ts) > 1 else None
    if hi is None:
        pos = onp.zeros(len(t_query), onp.int64)
    else:
        lo = hi - 1
        pos = onp.where(onp.abs(ts[lo] - t_query) <= onp.abs(ts[hi] - t_query), lo, hi)
    return order[pos], onp.abs(ts[pos] - t_query)


def pose_or_none(pose: onp.ndarray | None) -> onp.ndarray | None:
    """A (4, 4) pose, or None when it is absent or not finite (invalid ground truth)."""
    if pose is None or not onp.all(onp.isfinite(pose)):
        return None
    return pose.copy()


class ImageSequence(FrameList):
    """A clipped, lazily loaded list of colour files with optional depth files and GT poses.

    Readers collect the full (associated) lists, then this class applies start_idx / stride /
    max_frames and loads one frame per `__getitem__`. GT poses that are invalid (NaN/inf) are
    kept as NaN rows in `gt_poses` and yield `Frame.gt_pose = None`. A depth file that cannot
    be used raises `DepthUnreadable`, which carries the frame without its depth. A working size of 0 in the
    camera is chosen from its raw size (`igslam_jax.data.working_size`).

    Shapes:
        timestamps: (N,) float64 seconds; gt_poses: (N, 4, 4) float64 camera-to-world or None
    """

    def __init__(
        self,
        cfg: SlamConfig,
        *,
        name: str,
        colors: list[Path],
        timestamps: onp.ndarray,  # (N_all,)
        gt_poses: onp.ndarray | None = None,  # (N_all, 4, 4)
        depths: list[Path] | None = None,
        camera: CameraConfig | None = None,
        color_hw: tuple[int, int] | None = None,
        remap: tuple[onp.ndarray, onp.ndarray] | None = None,
    ):
        keep = select_indices(len(colors), cfg.data, name)
        gt = None
        if gt_poses is not None:
            gt = onp.array(gt_poses, onp.float64)[keep]
            gt[~onp.isfinite(gt).all(axis=(1, 2))] = onp.nan  # one marker for invalid poses
        super().__init__(name, onp.asarray(timestamps, onp.float64)[keep], gt)
        self.camera = with_working_size(camera or cfg.camera)
        self._colors = [colors[i] for i in keep]
        self._depths = [depths[i] for i in keep] if depths is not None else None
        self._color_hw = color_hw
        self._remap = remap
        self._intrinsics = onp.asarray(self.camera.intrinsics_out(), onp.float64)

    def read_color(self, path: Path) -> onp.ndarray:
        """Raw (H, W, 3) uint8 RGB of one colour file (readers may override)."""
        return read_rgb(path)

    def __getitem__(self, i: int) -> Frame:
        self.check_index(i)
        path = self._colors[i]
        image = prepare_image(
            self.read_color(path),
            self.camera,
            name=str(path),
            expect_hw=self._color_hw,
            remap=self._remap,
        )
        frame = Frame(
            index=i,
            timestamp=float(self._timestamps[i]),
            image=image,
            intrinsics=self._intrinsics.copy(),
            gt_pose=pose_or_none(None if self._gt is None else self._gt[i]),
            name=str(path),
        )
        if self._depths is not None:
            dpath = self._depths[i]
            try:
                raw = read_depth(dpath, self.camera.png_depth_scale)
                frame.gt_depth = prepare_depth(raw, self.camera, name=str(dpath))
            except UserError as e:
                raise DepthUnreadable(str(e), frame) from None
        return frame
