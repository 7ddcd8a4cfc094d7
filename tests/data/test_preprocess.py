"""Image/depth preparation, stream clipping and nearest-time association."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as onp
import pytest
from fixtures import bilinear_downscale, random_rgb

from igslam_jax.config import CameraConfig, DataConfig, load_config
from igslam_jax.data.preprocess import (
    nearest,
    prepare_depth,
    prepare_image,
    read_depth,
    read_rgb,
    select_indices,
)
from igslam_jax.errors import UserError

CAM = CameraConfig(
    H=48, W=64, fx=50.0, fy=51.0, cx=31.5, cy=23.5, H_out=16, W_out=24, H_edge=4, W_edge=4
)


def test_prepare_image_resize_and_crop_matches_block_formula():
    rgb = random_rgb(1, 48, 64, seed=1)[0]
    out = prepare_image(rgb, CAM)  # resize to 32x24, crop 4 px each side -> 24x16
    assert out.shape == (16, 24, 3) and out.dtype == onp.float32
    ref = bilinear_downscale(rgb, 2)[4:20, 4:28] / 255.0
    # cv2 rounds the uint8 resize result: at most half a grey level
    assert onp.abs(out - ref).max() <= 0.5 / 255 + 1e-6


def test_prepare_image_without_resize_is_exact():
    rgb = random_rgb(1, 48, 64, seed=2)[0]
    cam = dataclasses.replace(CAM, H_out=48, W_out=64, H_edge=0, W_edge=0)
    onp.testing.assert_array_equal(prepare_image(rgb, cam), rgb.astype(onp.float32) / 255.0)


def test_prepare_image_size_mismatch_names_file():
    with pytest.raises(UserError, match=r"a/b\.png: image size differs: 60x48, expected 64x48"):
        prepare_image(onp.zeros((48, 60, 3), onp.uint8), CAM, name="a/b.png")


def test_undistortion_moves_a_dot_where_undistort_points_says():
    K = onp.array([[300.0, 0, 160.0], [0, 300.0, 120.0], [0, 0, 1]])
    dist = (0.2, -0.5, 0.001, -0.002, 0.3)
    cam = CameraConfig(
        H=240, W=320, fx=300.0, fy=300.0, cx=160.0, cy=120.0, distortion=dist, H_out=240, W_out=320
    )
    p = onp.array([250.3, 60.7])  # raw (distorted) pixel
    y, x = onp.mgrid[0:240, 0:320]
    blob = 255 * onp.exp(-((x - p[0]) ** 2 + (y - p[1]) ** 2) / (2 * 1.5**2))
    rgb = onp.repeat(onp.round(blob).astype(onp.uint8)[:, :, None], 3, axis=2)
    out = prepare_image(rgb, cam)[:, :, 0].astype(onp.float64)
    win = out * (out > 0.05)
    centroid = onp.array([(win * x).sum(), (win * y).sum()]) / win.sum()
    expect = cv2.undistortPoints(p[None, None], K, onp.array(dist), P=K)[0, 0]
    assert onp.linalg.norm(centroid - expect) < 0.25  # blob centroid under a smooth warp


def test_prepare_depth_nearest_crop_and_nonfinite_to_zero():
    rng = onp.random.default_rng(3)
    d = rng.uniform(0.5, 5, (48, 64))
    d[0, 0], d[8, 10], d[10, 12] = onp.nan, onp.inf, -onp.inf
    out = prepare_depth(d, CAM)
    ref = onp.where(onp.isfinite(d), d, 0.0)[::2, ::2][4:20, 4:28]  # nearest at 1/2 = top-left
    assert out.shape == (16, 24) and out.dtype == onp.float32
    onp.testing.assert_array_equal(out, ref.astype(onp.float32))
    assert out[0, 1] == 0.0 and out[1, 2] == 0.0  # (8, 10), (10, 12) -> after crop


def test_prepare_depth_size_mismatch():
    with pytest.raises(UserError, match="d.png: image size differs"):
        prepare_depth(onp.zeros((40, 64)), CAM, name="d.png")


def test_read_rgb_and_depth(tmp_path):
    rgb = random_rgb(1, 8, 10, seed=4)[0]
    cv2.imwrite(str(tmp_path / "c.png"), rgb[:, :, ::-1])
    onp.testing.assert_array_equal(read_rgb(tmp_path / "c.png"), rgb)
    cv2.imwrite(str(tmp_path / "g.png"), rgb[:, :, 0])
    onp.testing.assert_array_equal(read_rgb(tmp_path / "g.png"), onp.repeat(rgb[:, :, :1], 3, 2))
    raw = onp.arange(80, dtype=onp.uint16).reshape(8, 10) * 700
    cv2.imwrite(str(tmp_path / "d.png"), raw)
    onp.testing.assert_allclose(read_depth(tmp_path / "d.png", 5000.0), raw / 5000.0, rtol=1e-7)


def test_read_rgb_corrupt_file(tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"\x89PNG not really")
    with pytest.raises(UserError, match="broken.png: cannot read image"):
        read_rgb(bad)
    with pytest.raises(UserError, match="nothere.png: cannot read depth"):
        read_depth(tmp_path / "nothere.png", 1.0)


@pytest.mark.parametrize("start,stride,maxf", [(0, 1, 0), (2, 3, 0), (1, 2, 3), (9, 1, 5)])
def test_select_indices_matches_slicing(start, stride, maxf):
    data = DataConfig(start_idx=start, stride=stride, max_frames=maxf)
    ref = list(range(10))[start::stride]
    ref = ref[:maxf] if maxf else ref
    assert select_indices(10, data, "seq").tolist() == ref


def test_select_indices_errors():
    with pytest.raises(UserError, match="data.start_idx.*300.*only 10"):
        select_indices(10, DataConfig(start_idx=300), "seq")
    with pytest.raises(UserError, match="data.stride"):
        load_config(None, ["data.stride=0"])  # a config error: refused when it is loaded
    with pytest.raises(UserError, match="seq: no frames"):
        select_indices(0, DataConfig(), "seq")


def test_nearest_matches_brute_force():
    rng = onp.random.default_rng(5)
    ref = rng.uniform(0, 10, 50)
    q = onp.concatenate([rng.uniform(-1, 11, 200), ref[:5]])
    pos, dt = nearest(ref, q)
    brute = onp.abs(ref[None, :] - q[:, None])
    onp.testing.assert_array_equal(dt, brute.min(axis=1))
    onp.testing.assert_array_equal(brute[onp.arange(len(q)), pos], brute.min(axis=1))
    pos1, dt1 = nearest(onp.array([3.0]), onp.array([1.0, 5.0]))
    assert pos1.tolist() == [0, 0] and dt1.tolist() == [2.0, 2.0]
