"""ScanNet (SensReader export) reader: read-back, numeric order, invalid poses, bad input."""

from __future__ import annotations

import cv2
import numpy as onp
import pytest
from fixtures import (
    assert_jpeg_close,
    bilinear_downscale,
    random_depth,
    random_poses,
    smooth_rgb,
    write_scannet,
)

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.data.scannet import ScanNetDataset
from igslam_jax.errors import UserError

# depth camera 64x48 (camera.W x camera.H), native colour 128x96: resize to 32x24, crop 4 px
SHRINK = [
    "camera.H=48",
    "camera.W=64",
    "camera.H_out=16",
    "camera.W_out=24",
    "camera.H_edge=4",
    "camera.W_edge=4",
]
N = 11  # 0..10: numeric order differs from lexicographic (10 after 9, not after 1)


@pytest.fixture(params=[True, False], ids=["frames", "flat"])
def scene(tmp_path, request):
    rgb = smooth_rgb(N, 96, 128, seed=0)
    depth = random_depth(N, 48, 64, 1000.0, seed=1)
    c2w = random_poses(N, seed=2)
    root = write_scannet(tmp_path / "scene0000_00", rgb, depth, c2w, frames=request.param)
    return root, rgb, depth, c2w


def _cfg(root, *extra):
    return load_config("scannet.yaml", [f"data.path={root}", *SHRINK, *extra])


def _base(root):
    return root / "frames" if (root / "frames").is_dir() else root


def test_reads_back_in_numeric_order(scene):
    root, rgb, depth, c2w = scene
    ds = open_dataset(_cfg(root))
    assert isinstance(ds, ScanNetDataset) and ds.name == "scene0000_00" and len(ds) == N
    onp.testing.assert_array_equal(ds.timestamps, onp.arange(N))
    onp.testing.assert_allclose(ds.gt_poses, c2w, atol=1e-9)
    fx, fy, cx, cy = 577.590698, 578.729797, 318.905426, 242.683609  # scannet.yaml
    for i in (0, 1, 2, 10):
        f = ds[i]
        assert f.name.endswith(f"color/{i}.jpg")
        assert_jpeg_close(f.image, bilinear_downscale(rgb[i], 4)[4:20, 4:28] / 255.0)
        onp.testing.assert_allclose(f.gt_depth, depth[i][::2, ::2][4:20, 4:28], rtol=1e-6, atol=0)
        onp.testing.assert_allclose(f.gt_pose, c2w[i], atol=1e-9)
        onp.testing.assert_allclose(f.intrinsics, [fx / 2, fy / 2, cx / 2 - 4, cy / 2 - 4])


def test_invalid_pose_gives_none_and_frame_is_kept(scene):
    root, c2w = scene[0], scene[3]
    (_base(root) / "pose" / "4.txt").write_text(
        "-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n-inf -inf -inf -inf\n"
    )
    (_base(root) / "pose" / "5.txt").write_text("nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n")
    ds = open_dataset(_cfg(root))
    assert len(ds) == N and ds[4].gt_pose is None and ds[5].gt_pose is None
    assert onp.isnan(ds.gt_poses[4]).all() and onp.isnan(ds.gt_poses[5]).all()
    onp.testing.assert_allclose(ds[6].gt_pose, c2w[6], atol=1e-9)
    assert ds[4].image.shape == (16, 24, 3)


def test_missing_folder(tmp_path):
    with pytest.raises(UserError, match="gone: ScanNet scene folder not found"):
        open_dataset(_cfg(tmp_path / "gone"))


def test_malformed_pose_names_file_and_line(scene):
    root = scene[0]
    (_base(root) / "pose" / "3.txt").write_text("1 0 0 0\n0 1 0\n0 0 1 0\n0 0 0 1\n")
    with pytest.raises(UserError, match=r"pose/3\.txt:2: expected 4 numbers, found 3"):
        open_dataset(_cfg(root))


def test_missing_depth_names_file(scene):
    root = scene[0]
    (_base(root) / "depth" / "7.png").unlink()
    with pytest.raises(UserError, match=r"depth/7\.png: depth image not found"):
        open_dataset(_cfg(root))


def test_colour_size_differs_from_first(scene):
    root, rgb = scene[0], scene[1]
    bad = _base(root) / "color" / "2.jpg"
    cv2.imwrite(str(bad), rgb[2][:90, :, ::-1].copy())
    with pytest.raises(
        UserError, match=r"color/2\.jpg: image size differs: 128x90, expected 128x96"
    ):
        open_dataset(_cfg(root))[2]


def test_depth_size_differs_from_config(scene):
    root = scene[0]
    bad = _base(root) / "depth" / "1.png"
    cv2.imwrite(str(bad), onp.zeros((40, 64), onp.uint16))
    with pytest.raises(UserError, match=r"depth/1\.png: image size differs: 64x40, expected 64x48"):
        open_dataset(_cfg(root))[1]
