"""Video-file reader (lossless FFV1 fixtures)."""

from __future__ import annotations

import numpy as onp
import pytest
from fixtures import bilinear_downscale, random_rgb, write_calib, write_video

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.data.video import VideoDataset
from igslam_jax.errors import UserError

SHRINK = ["camera.H_out=24", "camera.W_out=32"]  # the raw size is the video's
N, FPS = 7, 12.5


@pytest.fixture
def video(tmp_path):
    rgb = random_rgb(N, 48, 64, seed=0)
    path = write_video(tmp_path / "walk.avi", rgb, FPS)
    calib = write_calib(tmp_path / "calib.txt", [50.0, 52.0, 32.0, 24.0])
    return path, calib, rgb


def _cfg(path, calib, *extra):
    return load_config(
        None, ["data.dataset=video", f"data.path={path}", f"data.calib={calib}", *SHRINK, *extra]
    )


def _close(image, raw):
    return onp.abs(image - bilinear_downscale(raw, 2) / 255.0).max() <= 0.5 / 255 + 1e-6


def test_reads_back_frames_timestamps_intrinsics(video):
    path, calib, rgb = video
    ds = open_dataset(_cfg(path, calib))
    assert isinstance(ds, VideoDataset) and ds.name == "walk" and len(ds) == N
    onp.testing.assert_allclose(ds.timestamps, onp.arange(N) / FPS)
    assert ds.gt_poses is None
    for i in range(N):
        f = ds[i]
        assert _close(f.image, rgb[i]) and f.gt_pose is None
        onp.testing.assert_allclose(f.intrinsics, [25.0, 26.0, 16.0, 12.0])


def test_clipping_and_random_access(video):
    path, calib, rgb = video
    ds = open_dataset(_cfg(path, calib, "data.start_idx=1", "data.stride=2"))
    onp.testing.assert_allclose(ds.timestamps, onp.array([1, 3, 5]) / FPS)
    for i, k in [(2, 5), (0, 1), (1, 3), (1, 3), (2, 5)]:  # backwards, repeated, forwards
        assert _close(ds[i].image, rgb[k])
    with pytest.raises(IndexError):
        ds[3]


def test_calib_required(video):
    video[1].unlink()  # no data.calib and no calib.txt next to the video
    with pytest.raises(UserError, match=r"'data.calib': a video needs a calibration file"):
        open_dataset(_cfg(video[0], ""))


def test_missing_and_unreadable_video(video, tmp_path):
    with pytest.raises(UserError, match="none.avi: video file not found"):
        open_dataset(_cfg(tmp_path / "none.avi", video[1]))
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"not a video")
    with pytest.raises(UserError, match="bad.avi: cannot open video"):
        open_dataset(_cfg(bad, video[1]))


def test_frame_of_another_size_names_video_and_frame(video, monkeypatch):
    path, calib, _ = video
    ds = open_dataset(_cfg(path, calib))
    raw = VideoDataset._raw
    monkeypatch.setattr(
        VideoDataset, "_raw", lambda self, k: raw(self, k)[:40] if k == 3 else raw(self, k)
    )
    ds[2]
    with pytest.raises(UserError, match=r"walk\.avi#3: image size differs: 64x40, expected 64x48"):
        ds[3]


def test_size_and_working_size_from_the_frames(video):
    """configs/own.yaml sets no camera size: the raw size is the video's (the config's 640x480
    default does not apply) and the working size is chosen from it (64x48 kept as is)."""
    path, calib, rgb = video
    cfg = load_config(
        "own.yaml", [f"data.path={path}", "data.dataset=video", f"data.calib={calib}"]
    )
    assert (cfg.camera.H, cfg.camera.W, cfg.camera.H_out, cfg.camera.W_out) == (480, 640, 0, 0)
    ds = open_dataset(cfg)
    cam = ds.camera
    assert (cam.H, cam.W, cam.H_out, cam.W_out) == (48, 64, 48, 64)
    f = ds[0]
    assert f.image.shape == (48, 64, 3) and _close_raw(f.image, rgb[0])
    onp.testing.assert_allclose(f.intrinsics, [50.0, 52.0, 32.0, 24.0])


def test_calib_txt_next_to_the_video_is_the_default(video):
    path, _, _ = video
    ds = open_dataset(_cfg(path, ""))
    onp.testing.assert_allclose(ds[0].intrinsics, [25.0, 26.0, 16.0, 12.0])


def _close_raw(image, raw):
    return onp.abs(image - raw / 255.0).max() <= 0.5 / 255 + 1e-6
