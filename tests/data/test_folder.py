"""Image-folder reader and DROID calibration files."""

from __future__ import annotations

import cv2
import numpy as onp
import pytest
from fixtures import bilinear_downscale, random_rgb, write_calib, write_folder

from igslam_jax.config import load_config
from igslam_jax.data.folder import FolderDataset, read_calib
from igslam_jax.data.registry import open_dataset
from igslam_jax.errors import UserError

SHRINK = ["camera.H_out=24", "camera.W_out=32"]  # the raw size is the images'
N = 11  # img_0 .. img_10: natural order puts img_10 last (lexicographic would put it third)


def _cfg(root, *extra):
    return load_config(None, ["data.dataset=folder", f"data.path={root}", *SHRINK, *extra])


@pytest.fixture
def folder(tmp_path):
    rgb = random_rgb(N, 48, 64, seed=0)
    write_folder(tmp_path / "walk", rgb)
    return tmp_path / "walk", rgb


def test_reads_back_in_natural_order_with_calib_txt(folder):
    root, rgb = folder
    write_calib(root / "calib.txt", [60.0, 62.0, 31.0, 24.0])
    ds = open_dataset(_cfg(root))
    assert isinstance(ds, FolderDataset) and ds.name == "walk" and len(ds) == N
    onp.testing.assert_array_equal(ds.timestamps, onp.arange(N))
    assert ds.gt_poses is None
    for i in (0, 2, 10):
        f = ds[i]
        assert f.name.endswith(f"img_{i}.png") and f.gt_pose is None and f.gt_depth is None
        assert onp.abs(f.image - bilinear_downscale(rgb[i], 2) / 255.0).max() <= 0.5 / 255 + 1e-6
        onp.testing.assert_allclose(f.intrinsics, [30.0, 31.0, 15.5, 12.0])  # calib x 1/2


def test_without_calib_uses_config_intrinsics(folder):
    ds = open_dataset(
        _cfg(folder[0], "camera.fx=40", "camera.fy=42", "camera.cx=30", "camera.cy=20")
    )
    onp.testing.assert_allclose(ds[0].intrinsics, [20.0, 21.0, 15.0, 10.0])


def test_data_calib_overrides_folder_calib(folder, tmp_path):
    root = folder[0]
    write_calib(root / "calib.txt", [60.0, 62.0, 31.0, 24.0])
    other = write_calib(tmp_path / "mine.txt", [80.0, 80.0, 32.0, 22.0, 0.1, -0.05, 0.001, 0.002])
    ds = open_dataset(_cfg(root, f"data.calib={other}"))
    assert ds.camera.distortion == (0.1, -0.05, 0.001, 0.002)
    onp.testing.assert_allclose(ds[0].intrinsics, [40.0, 40.0, 16.0, 11.0])
    # distortion set -> the colour is undistorted before resizing (cv2.undistort, raw K)
    K = onp.array([[80.0, 0, 32.0], [0, 80.0, 22.0], [0, 0, 1]])
    und = cv2.undistort(folder[1][0], K, onp.array([0.1, -0.05, 0.001, 0.002]))
    assert onp.abs(ds[0].image - bilinear_downscale(und, 2) / 255.0).max() <= 0.5 / 255 + 1e-6


@pytest.mark.parametrize(
    "text,match",
    [
        ("1 2 3\n", r"calib\.txt:1: expected 4, 8 or 9 finite numbers"),
        ("# fx fy cx cy\n\n1 2 3 4 5\n", r"calib\.txt:3: expected 4, 8 or 9"),
        ("1 2 3 x\n", r"calib\.txt:1: non-numeric"),
        ("1 2 3 4\n5 6 7 8\n", r"calib\.txt:2: expected one line"),
        ("\n", r"calib\.txt: empty calibration file"),
    ],
)
def test_malformed_calib_names_file_and_line(tmp_path, text, match):
    (tmp_path / "calib.txt").write_text(text)
    with pytest.raises(UserError, match=match):
        read_calib(tmp_path / "calib.txt")


def test_read_calib_values(tmp_path):
    p = write_calib(tmp_path / "c.txt", [1, 2, 3, 4, 0.1, 0.2, 0.3, 0.4, 0.5])
    assert read_calib(p) == (1.0, 2.0, 3.0, 4.0, (0.1, 0.2, 0.3, 0.4, 0.5))


def test_missing_calib_file(folder):
    with pytest.raises(UserError, match="nothere.txt: calibration file not found"):
        open_dataset(_cfg(folder[0], "data.calib=nothere.txt"))


def test_size_and_working_size_from_the_images(folder, tmp_path):
    """configs/own.yaml sets no camera size: the raw size is the first image's and the working
    size is chosen from it (here 656x492 -> 512x384, intrinsics scaled by 512 / 656)."""
    root = tmp_path / "big"
    rgb = random_rgb(2, 492, 656, seed=1)
    write_folder(root, rgb)
    write_calib(root / "calib.txt", [500.0, 510.0, 330.0, 245.0])
    cfg = load_config("own.yaml", ["data.dataset=folder", f"data.path={root}"])
    ds = open_dataset(cfg)
    assert (ds.camera.H, ds.camera.W, ds.camera.H_out, ds.camera.W_out) == (492, 656, 384, 512)
    f = ds[1]
    assert f.image.shape == (384, 512, 3)
    sx, sy = 512 / 656, 384 / 492
    onp.testing.assert_allclose(f.intrinsics, [500.0 * sx, 510.0 * sy, 330.0 * sx, 245.0 * sy])
    ref = cv2.resize(rgb[1], (512, 384), interpolation=cv2.INTER_LINEAR) / 255.0
    onp.testing.assert_allclose(f.image, ref, atol=1e-6)


def test_size_mismatch_with_the_first_image_names_file(folder):
    root, rgb = folder
    cv2.imwrite(str(root / "img_3.png"), rgb[3][:40, :, ::-1].copy())
    ds = open_dataset(_cfg(root))
    with pytest.raises(UserError, match=r"img_3\.png: image size differs: 64x40, expected 64x48"):
        ds[3]


def test_missing_and_empty_folder(tmp_path):
    with pytest.raises(UserError, match="nope: image folder not found"):
        open_dataset(_cfg(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "calib.txt").write_text("1 2 3 4\n")
    with pytest.raises(UserError, match="empty: no images"):
        open_dataset(_cfg(tmp_path / "empty"))


def test_unreadable_image(folder):
    root = folder[0]
    (root / "img_5.png").write_bytes(b"nope")
    with pytest.raises(UserError, match=r"img_5\.png: cannot read image"):
        open_dataset(_cfg(root))[5]
