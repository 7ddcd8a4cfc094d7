"""Replica (NICE-SLAM layout) reader: read-back, clipping, bad input."""

from __future__ import annotations

import numpy as onp
import pytest
from fixtures import (
    assert_jpeg_close,
    bilinear_downscale,
    random_depth,
    random_poses,
    random_rgb,
    smooth_rgb,
    write_replica,
)

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.data.replica import ReplicaDataset
from igslam_jax.errors import UserError

SHRINK = ["camera.H=32", "camera.W=64", "camera.H_out=16", "camera.W_out=32"]
N = 5


@pytest.fixture
def scene(tmp_path):
    rgb = smooth_rgb(N, 32, 64, seed=0)
    depth = random_depth(N, 32, 64, 6553.5, seed=1)
    c2w = random_poses(N, seed=2)
    return write_replica(tmp_path / "room0", rgb, depth, c2w), rgb, depth, c2w


def _cfg(root, *extra):
    return load_config("replica.yaml", [f"data.path={root}", *SHRINK, *extra])


def test_reads_back_images_depth_poses_intrinsics(scene):
    root, rgb, depth, c2w = scene
    ds = open_dataset(_cfg(root))
    assert isinstance(ds, ReplicaDataset) and ds.name == "room0" and len(ds) == N
    onp.testing.assert_array_equal(ds.timestamps, onp.arange(N))
    onp.testing.assert_allclose(ds.gt_poses, c2w, atol=1e-9)
    for i in range(N):
        f = ds[i]
        assert f.name.endswith(f"results/frame{i:06d}.jpg")
        ref = bilinear_downscale(rgb[i], 2) / 255.0
        assert_jpeg_close(f.image, ref)
        onp.testing.assert_allclose(f.gt_depth, depth[i][::2, ::2], rtol=1e-6, atol=0)
        onp.testing.assert_allclose(f.gt_pose, c2w[i], atol=1e-9)
        # replica.yaml raw intrinsics scaled by 32/64 and 16/32
        onp.testing.assert_allclose(f.intrinsics, [300.0, 300.0, 299.75, 169.75])


def test_clipping_keeps_original_frame_numbers(scene):
    ds = open_dataset(_cfg(scene[0], "data.start_idx=1", "data.stride=2"))
    onp.testing.assert_array_equal(ds.timestamps, [1, 3])
    onp.testing.assert_allclose(ds[1].gt_pose, scene[3][3], atol=1e-9)


def test_png_frames_are_exact(tmp_path):
    rgb = random_rgb(2, 32, 64, seed=3)
    depth = random_depth(2, 32, 64, 6553.5, seed=4)
    root = write_replica(tmp_path / "s", rgb, depth, random_poses(2), color_suffix=".png")
    f = open_dataset(_cfg(root))[1]
    assert onp.abs(f.image - bilinear_downscale(rgb[1], 2) / 255.0).max() <= 0.5 / 255 + 1e-6


def test_missing_folder(tmp_path):
    with pytest.raises(UserError, match="nope: Replica scene folder not found"):
        open_dataset(_cfg(tmp_path / "nope"))
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="empty/results: Replica results folder not found"):
        open_dataset(_cfg(tmp_path / "empty"))


def test_pose_count_mismatch(scene):
    root = scene[0]
    lines = (root / "traj.txt").read_text().splitlines()
    (root / "traj.txt").write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(UserError, match=r"traj\.txt: 4 poses for 5 frames"):
        open_dataset(_cfg(root))


def test_malformed_traj_line_names_file_and_line(scene):
    root = scene[0]
    lines = (root / "traj.txt").read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:15])
    (root / "traj.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"traj\.txt:3: expected 16 numbers, found 15"):
        open_dataset(_cfg(root))


def test_missing_depth_names_file(scene):
    root = scene[0]
    (root / "results" / "depth000002.png").unlink()
    with pytest.raises(UserError, match=r"depth000002\.png: depth image not found"):
        open_dataset(_cfg(root))


def test_corrupt_jpeg_names_file(scene):
    root = scene[0]
    bad = root / "results" / "frame000003.jpg"
    bad.write_bytes(b"\xff\xd8\xff broken")
    with pytest.raises(UserError, match=r"frame000003\.jpg: cannot read image"):
        open_dataset(_cfg(root))[3]
