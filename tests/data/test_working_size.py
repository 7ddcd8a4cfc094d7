"""The working size chosen from a raw frame size, and the intrinsics that follow it."""

from __future__ import annotations

import dataclasses

import numpy as onp
import pytest

from igslam_jax.config import CameraConfig
from igslam_jax.data.preprocess import prepare_image
from igslam_jax.data.working_size import camera_for_frames, with_working_size, working_size
from igslam_jax.errors import UserError


@pytest.mark.parametrize(
    "raw_hw,expect",
    [
        ((480, 640), (384, 512)),
        ((720, 1280), (288, 512)),
        ((240, 320), (240, 320)),  # never upscaled
        ((48, 64), (48, 64)),
        ((1080, 1920), (288, 512)),
        ((480, 752), (328, 512)),  # EuRoC: 480 * 512 / 752 = 326.8
        ((1920, 1080), (512, 288)),  # portrait: the longer side is capped
        ((250, 333), (248, 328)),  # odd, smaller than 512: rounded down, not up
        ((15, 100), (8, 96)),
    ],
)
def test_examples(raw_hw, expect):
    assert working_size(raw_hw) == expect


@pytest.mark.parametrize("raw_hw", [(h, w) for h in (8, 17, 99, 241, 481, 723, 1081)
                                    for w in (9, 63, 321, 641, 1279, 1921)])  # fmt: skip
def test_rule_on_many_sizes(raw_hw):
    h, w = raw_hw
    h_out, w_out = working_size(raw_hw)
    assert h_out % 8 == 0 and w_out % 8 == 0 and h_out >= 8 and w_out >= 8
    assert h_out <= h and w_out <= w  # never upscaled
    assert max(h_out, w_out) <= 512
    # the longer side is as large as allowed, the shorter one within rounding of the aspect
    long_raw, long_out = max(h, w), max(h_out, w_out)
    assert long_out == min(512, long_raw // 8 * 8)
    short_raw, short_out = min(h, w), min(h_out, w_out)
    exact = short_raw * long_out / long_raw
    assert abs(short_out - exact) <= 4 or short_out in (8, short_raw // 8 * 8)


def test_one_side_set_follows_the_aspect_and_set_sizes_win():
    cam = CameraConfig(H=720, W=1280, H_out=0, W_out=320)
    assert (with_working_size(cam).H_out, with_working_size(cam).W_out) == (176, 320)  # 180 -> 176
    cam = CameraConfig(H=720, W=1280, H_out=144, W_out=0)
    assert (with_working_size(cam).H_out, with_working_size(cam).W_out) == (144, 256)
    cam = CameraConfig(H=720, W=1280, H_out=96, W_out=200)
    assert with_working_size(cam) == cam  # both set: kept as is


def test_too_small_raw_size_names_the_keys():
    with pytest.raises(UserError, match="camera.H_out"):
        with_working_size(CameraConfig(H=6, W=100, H_out=0, W_out=0))


def test_intrinsics_scale_with_the_chosen_size():
    """fx.. at the working size against an independent computation: a point projected with
    the raw intrinsics, drawn as a smooth blob in the raw image, lands where the working
    intrinsics project it after `prepare_image`'s resize, up to the known offset between
    OpenCV's pixel-centre convention ((u + 0.5) s - 0.5) and the intrinsics' (c s)."""
    raw = dict(fx=900.0, fy=880.0, cx=641.3, cy=358.7)
    cam = camera_for_frames(CameraConfig(H=1, W=1, H_out=0, W_out=0, **raw), (720, 1280))
    assert (cam.H, cam.W, cam.H_out, cam.W_out) == (720, 1280, 288, 512)
    s = 512 / 1280  # == 288 / 720
    onp.testing.assert_allclose(
        cam.intrinsics_out(), [raw["fx"] * s, raw["fy"] * s, raw["cx"] * s, raw["cy"] * s]
    )
    p = onp.array([0.3, -0.2, 2.0])  # camera coordinates
    u = raw["fx"] * p[0] / p[2] + raw["cx"]
    v = raw["fy"] * p[1] / p[2] + raw["cy"]
    ys, xs = onp.mgrid[:720, :1280]
    blob = 255 * onp.exp(-((xs - u) ** 2 + (ys - v) ** 2) / (2 * 12.0**2))
    img = onp.repeat(onp.round(blob).astype(onp.uint8)[:, :, None], 3, axis=2)
    out = prepare_image(img, cam)[:, :, 0].astype(onp.float64)
    ys, xs = onp.mgrid[: out.shape[0], : out.shape[1]]
    fx, fy, cx, cy = cam.intrinsics_out()
    offset = 0.5 * s - 0.5
    assert abs((xs * out).sum() / out.sum() - (fx * p[0] / p[2] + cx + offset)) < 0.05
    assert abs((ys * out).sum() / out.sum() - (fy * p[1] / p[2] + cy + offset)) < 0.05


def test_the_raw_size_replaces_the_config_one():
    cam = camera_for_frames(CameraConfig(H=480, W=640, H_out=0, W_out=0), (240, 320))
    assert dataclasses.astuple(cam)[:2] == (240, 320) and (cam.H_out, cam.W_out) == (240, 320)
