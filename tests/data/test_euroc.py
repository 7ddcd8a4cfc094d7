"""EuRoC reader: rectification with the real constants, cam0 ground truth, clipping, bad input."""

from __future__ import annotations

import cv2
import numpy as onp
import pytest
from fixtures import bilinear_downscale, random_poses, smooth_rgb, write_euroc

from igslam_jax.config import load_config
from igslam_jax.data.euroc import EurocDataset
from igslam_jax.data.preprocess import (
    EUROC_DIST,
    EUROC_K,
    EUROC_K_RECT,
    EUROC_R_RECT,
    euroc_rectify_maps,
)
from igslam_jax.data.registry import open_dataset
from igslam_jax.errors import UserError

# cam0 -> body, typed from EuRoC's mav0/cam0/sensor.yaml `T_BS` (checks the built-in constant too)
SPEC_T_BS = onp.array(
    [
        [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975],
        [0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768],
        [-0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949],
        [0, 0, 0, 1],
    ]
)
SHRINK = ["camera.H_out=240", "camera.W_out=376"]  # exact 2x downscale of the rectified image
T0 = 1403636579763555584  # MH_01 first image (ns)


def _sample(m: onp.ndarray, q: onp.ndarray) -> onp.ndarray:
    """Bilinear sample of a (H, W) map at (N, 2) pixel positions (x, y)."""
    x0, y0 = onp.floor(q[:, 0]).astype(int), onp.floor(q[:, 1]).astype(int)
    ax, ay = q[:, 0] - x0, q[:, 1] - y0
    m = m.astype(onp.float64)
    return (
        m[y0, x0] * (1 - ax) * (1 - ay)
        + m[y0, x0 + 1] * ax * (1 - ay)
        + m[y0 + 1, x0] * (1 - ax) * ay
        + m[y0 + 1, x0 + 1] * ax * ay
    )


def _forward_maps(w: int = 752, h: int = 480) -> tuple[onp.ndarray, onp.ndarray]:
    """Rectified pixel -> raw pixel by the forward model: ray K_rect^-1 q, rotate by R_l^T,
    project with the raw K and distortion (cv2.projectPoints, not initUndistortRectifyMap)."""
    y, x = onp.mgrid[0:h, 0:w].astype(onp.float64)
    q = onp.stack([x.ravel(), y.ravel(), onp.ones(x.size)], axis=1)
    rays = q @ onp.linalg.inv(EUROC_K_RECT).T @ EUROC_R_RECT  # rows: R_l^T K_rect^-1 q
    p, _ = cv2.projectPoints(rays, onp.zeros(3), onp.zeros(3), EUROC_K, EUROC_DIST)
    p = p.reshape(h, w, 2).astype(onp.float32)
    return p[..., 0], p[..., 1]


def test_rectify_map_agrees_with_undistort_points():
    map_x, map_y = euroc_rectify_maps(752, 480)
    assert map_x.shape == (480, 752) and map_x.dtype == onp.float32
    u, v = onp.meshgrid(onp.linspace(100, 650, 8), onp.linspace(70, 410, 6))
    raw = onp.stack([u.ravel(), v.ravel()], axis=1)
    # cv2.undistortPoints' default 5 iterations leave ~0.1 px near the corners: iterate to 1e-12
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rect = cv2.undistortPoints(
        raw[:, None], EUROC_K, EUROC_DIST, R=EUROC_R_RECT, P=EUROC_K_RECT, criteria=crit
    )
    rect = rect[:, 0].astype(onp.float64)
    assert (rect >= 0).all() and (rect[:, 0] < 751).all() and (rect[:, 1] < 479).all()
    back = onp.stack([_sample(map_x, rect), _sample(map_y, rect)], axis=1)
    # float32 map + bilinear interpolation of a smooth warp: far below a hundredth of a pixel
    assert onp.abs(back - raw).max() < 1e-2


def test_rectify_map_agrees_with_forward_projection():
    map_x, map_y = euroc_rectify_maps(752, 480)
    ref_x, ref_y = _forward_maps()
    assert max(onp.abs(map_x - ref_x).max(), onp.abs(map_y - ref_y).max()) < 1e-2


def _sequence(tmp_path, sensor_T_bs):
    """10 images at 20 Hz; GT (200 Hz) spans images 2..8, with no sample within 85 ms of image 5."""
    t_ns = T0 + onp.arange(10, dtype=onp.int64) * 50_000_000
    gray = smooth_rgb(10, 480, 752, seed=0)[..., 1]
    t_gt = onp.arange(t_ns[2] - 2_000_000, t_ns[8] + 5_000_000, 5_000_000, dtype=onp.int64)
    t_gt = t_gt[onp.abs(t_gt - t_ns[5]) > 85_000_000]
    T_wb = random_poses(len(t_gt), seed=3)
    root = write_euroc(tmp_path / "MH_01_easy", gray, t_ns, t_gt, T_wb, T_bs=sensor_T_bs)
    return root, gray, t_ns, t_gt, T_wb


def _cfg(root, *extra):
    return load_config("euroc.yaml", [f"data.path={root}", "data.start_idx=0", *SHRINK, *extra])


@pytest.mark.parametrize("sensor", [False, True], ids=["builtin_T_BS", "sensor_yaml"])
def test_reads_back_rectified_images_and_cam0_groundtruth(tmp_path, sensor):
    T_bs = SPEC_T_BS.copy()
    if sensor:  # a different extrinsic, to see that sensor.yaml is the one used
        T_bs[:3, 3] += [0.1, -0.2, 0.05]
    root, gray, t_ns, t_gt, T_wb = _sequence(tmp_path, T_bs if sensor else None)
    ds = open_dataset(_cfg(root))
    assert isinstance(ds, EurocDataset) and ds.name == "MH_01_easy"
    inside = [2, 3, 4, 5, 6, 7, 8]  # images 0, 1 before the GT span and 9 after it: dropped
    assert len(ds) == len(inside)
    onp.testing.assert_array_equal(ds.timestamps, t_ns[inside] / 1e9)
    ref_x, ref_y = _forward_maps()
    s = 376 / 752
    K = [435.2046959714599 * s, 435.2046959714599 * s, 367.4517211914062 * s, 252.2008514404297 * s]
    for i, k in enumerate(inside):
        f = ds[i]
        assert f.name.endswith(f"cam0/data/{t_ns[k]}.png") and f.gt_depth is None
        rect = cv2.remap(gray[k], ref_x, ref_y, cv2.INTER_LINEAR)
        ref = bilinear_downscale(rect, 2) / 255.0
        # two uint8 roundings (remap, resize) and a <1e-2 px map difference: within 2 grey levels
        assert onp.abs(f.image - ref[..., None]).max() <= 2 / 255
        onp.testing.assert_allclose(f.intrinsics, K)
        j = int(onp.argmin(onp.abs(t_gt - t_ns[k])))
        if k == 5:  # nearest GT sample 87 ms away > data.max_time_diff: no pose, frame kept
            assert f.gt_pose is None and onp.isnan(ds.gt_poses[i]).all()
        else:
            onp.testing.assert_allclose(f.gt_pose, T_wb[j] @ T_bs, atol=1e-9)


def test_start_idx_clips_the_associated_list(tmp_path):
    root, _, t_ns, _, _ = _sequence(tmp_path, None)
    ds = open_dataset(_cfg(root, "data.start_idx=2", "data.stride=2"))
    onp.testing.assert_array_equal(ds.timestamps, t_ns[[4, 6, 8]] / 1e9)
    with pytest.raises(UserError, match="data.start_idx.*300.*only 7 frames"):
        open_dataset(_cfg(root, "data.start_idx=300"))


def test_without_groundtruth_keeps_every_image(tmp_path):
    root = _sequence(tmp_path, None)[0]
    (root / "mav0" / "state_groundtruth_estimate0" / "data.csv").unlink()
    ds = open_dataset(_cfg(root))
    assert len(ds) == 10 and ds.gt_poses is None and ds[0].gt_pose is None


def test_path_may_be_mav0(tmp_path):
    root = _sequence(tmp_path, None)[0]
    assert len(open_dataset(_cfg(root / "mav0"))) == 7


def test_missing_folder(tmp_path):
    with pytest.raises(UserError, match="V1_01: EuRoC sequence folder not found"):
        open_dataset(_cfg(tmp_path / "V1_01"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="empty/mav0: EuRoC mav0 folder not found"):
        open_dataset(_cfg(tmp_path / "empty"))


def test_malformed_image_list_line(tmp_path):
    root = _sequence(tmp_path, None)[0]
    csv = root / "mav0" / "cam0" / "data.csv"
    lines = csv.read_text().splitlines()
    lines[2] = lines[2].replace(",", ";")
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"cam0/data\.csv:3: expected 'timestamp_ns,filename'"):
        open_dataset(_cfg(root))


def test_malformed_groundtruth_line(tmp_path):
    root = _sequence(tmp_path, None)[0]
    csv = root / "mav0" / "state_groundtruth_estimate0" / "data.csv"
    lines = csv.read_text().splitlines()
    lines[3] = ",".join(lines[3].split(",")[:10])
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"state_groundtruth_estimate0/data\.csv:4: "):
        open_dataset(_cfg(root))


def test_unreadable_image_and_size_mismatch(tmp_path):
    root, _, t_ns, _, _ = _sequence(tmp_path, None)
    data = root / "mav0" / "cam0" / "data"
    (data / f"{t_ns[3]}.png").write_bytes(b"junk")
    cv2.imwrite(str(data / f"{t_ns[4]}.png"), onp.zeros((480, 700), onp.uint8))
    ds = open_dataset(_cfg(root))
    with pytest.raises(UserError, match=f"{t_ns[3]}.png: cannot read image"):
        ds[1]
    with pytest.raises(UserError, match=f"{t_ns[4]}.png: image size differs: 700x480"):
        ds[2]
