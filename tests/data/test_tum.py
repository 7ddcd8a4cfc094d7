"""TUM RGB-D reader: association, read-back of images/depth/poses/intrinsics, bad input."""

from __future__ import annotations

import cv2
import numpy as onp
import pytest
from fixtures import bilinear_downscale, random_depth, random_poses, random_rgb, write_tum

from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.data.tum import TumDataset
from igslam_jax.errors import UserError

SHRINK = ["camera.H=48", "camera.W=64", "camera.H_out=24", "camera.W_out=32"]

# RGB at 30 Hz then sparse; frame 3's nearest depth is 0.09 s away (> 0.08, dropped); frame 5
# is 0.02 s after frame 4 (< 1/32 s, thinned). Expected association: 0, 1, 2, 4.
T_RGB = 100.0 + onp.array([0.0, 1 / 30, 2 / 30, 0.3, 0.5, 0.52])
T_DEPTH = onp.concatenate([T_RGB[:3] + 0.005, [T_RGB[3] + 0.09, T_RGB[4] + 0.002]])
T_GT = 99.9 + 0.01 * onp.arange(111)
KEPT = [0, 1, 2, 4]


@pytest.fixture
def seq(tmp_path):
    rgb = random_rgb(len(T_RGB), 48, 64, seed=0)
    depth = random_depth(len(T_DEPTH), 48, 64, 5000.0, seed=1)
    gt = random_poses(len(T_GT), seed=2)
    root = write_tum(tmp_path / "rgbd_dataset_fixture", rgb, depth, T_RGB, T_DEPTH, T_GT, gt)
    return root, rgb, depth, gt


def _cfg(root, *extra):
    return load_config("tum.yaml", [f"data.path={root}", *SHRINK, *extra])


def test_reads_back_association_images_depth_poses(seq):
    root, rgb, depth, gt = seq
    ds = open_dataset(_cfg(root))
    assert isinstance(ds, TumDataset) and ds.name == "rgbd_dataset_fixture"
    assert len(ds) == len(KEPT)
    onp.testing.assert_array_equal(ds.timestamps, onp.round(T_RGB[KEPT], 6))
    for i, k in enumerate(KEPT):
        f = ds[i]
        assert f.index == i and f.name.endswith(f"rgb/{T_RGB[k]:.6f}.png")
        ref = bilinear_downscale(rgb[k], 2) / 255.0  # 64x48 -> 32x24, PNG lossless
        assert onp.abs(f.image - ref).max() <= 0.5 / 255 + 1e-6
        jd = int(onp.argmin(onp.abs(T_DEPTH - T_RGB[k])))
        onp.testing.assert_allclose(f.gt_depth, depth[jd][::2, ::2], rtol=1e-6, atol=0)
        jg = int(onp.argmin(onp.abs(T_GT - T_RGB[k])))
        onp.testing.assert_allclose(f.gt_pose, gt[jg], atol=1e-9)
        onp.testing.assert_allclose(ds.gt_poses[i], gt[jg], atol=1e-9)
        # intrinsics per axis: fx, cx by 32/64, fy, cy by 24/48 (tum.yaml raw values)
        onp.testing.assert_allclose(f.intrinsics, [517.3 / 2, 516.5 / 2, 318.6 / 2, 255.3 / 2])


def test_stride_and_max_frames_apply_after_association(seq):
    root = seq[0]
    ds = open_dataset(_cfg(root, "data.stride=2"))
    onp.testing.assert_array_equal(ds.timestamps, onp.round(T_RGB[[0, 2]], 6))
    ds = open_dataset(_cfg(root, "data.start_idx=1", "data.max_frames=2"))
    onp.testing.assert_array_equal(ds.timestamps, onp.round(T_RGB[[1, 2]], 6))


def test_no_thinning_with_frame_rate_zero(seq):
    ds = open_dataset(_cfg(seq[0], "data.frame_rate=0"))
    assert len(ds) == 5  # frame 5 comes back; frame 3 still lacks depth


def test_missing_folder(tmp_path):
    with pytest.raises(UserError, match="nowhere: TUM sequence folder not found"):
        open_dataset(_cfg(tmp_path / "nowhere"))


def test_malformed_groundtruth_line_names_file_and_line(seq):
    root = seq[0]
    lines = (root / "groundtruth.txt").read_text().splitlines()
    lines[4] = "100.01 1.0 2.0 3.0 0 0 x 1"  # line 5 (3 comment lines + 2 poses)
    (root / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"groundtruth\.txt:5: "):
        open_dataset(_cfg(root))


def test_malformed_rgb_list_line(seq):
    root = seq[0]
    with (root / "rgb.txt").open("a") as fh:
        fh.write("abc rgb/abc.png\n")
    with pytest.raises(UserError, match=r"rgb\.txt:10: timestamp is not a number"):
        open_dataset(_cfg(root))


def test_unreadable_image_names_file(seq):
    root = seq[0]
    bad = root / f"rgb/{T_RGB[1]:.6f}.png"
    bad.write_bytes(b"garbage")
    ds = open_dataset(_cfg(root))
    ds[0]
    with pytest.raises(UserError, match=f"{bad.name}: cannot read image"):
        ds[1]


def test_image_size_mismatch_names_file(seq):
    root, rgb = seq[0], seq[1]
    bad = root / f"rgb/{T_RGB[2]:.6f}.png"
    cv2.imwrite(str(bad), rgb[2][:, :60])
    with pytest.raises(UserError, match=f"{bad.name}: image size differs: 60x48, expected 64x48"):
        open_dataset(_cfg(root))[2]


def test_missing_rgb_list(seq):
    (seq[0] / "rgb.txt").unlink()
    with pytest.raises(UserError, match=r"rgb\.txt: file list not found"):
        open_dataset(_cfg(seq[0]))


def test_without_depth_and_groundtruth(seq):
    root = seq[0]
    (root / "depth.txt").unlink()
    (root / "groundtruth.txt").unlink()
    ds = open_dataset(_cfg(root))
    assert len(ds) == 5 and ds.gt_poses is None  # only thinning applies
    f = ds[0]
    assert f.gt_depth is None and f.gt_pose is None
