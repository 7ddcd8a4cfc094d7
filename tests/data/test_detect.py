"""Dataset type detection from a `--data` path, on layouts written in the exact formats."""

from __future__ import annotations

import numpy as onp
import pytest
from fixtures import (
    random_depth,
    random_poses,
    random_rgb,
    write_calib,
    write_euroc,
    write_folder,
    write_replica,
    write_scannet,
    write_tum,
    write_video,
)

from igslam_jax.data.detect import detect_dataset
from igslam_jax.errors import UserError

N, H, W = 3, 16, 24


def _rgb_depth_poses():
    return random_rgb(N, H, W), random_depth(N, H, W, 1000.0), random_poses(N)


@pytest.fixture
def layouts(tmp_path):
    """name -> path of one tiny sequence per layout."""
    rgb, depth, c2w = _rgb_depth_poses()
    t = onp.arange(N) * 0.1
    paths = {
        "tum": write_tum(tmp_path / "tum", rgb, depth, t, t, t, c2w),
        "replica": write_replica(tmp_path / "replica", rgb, depth, c2w),
        "scannet": write_scannet(tmp_path / "scannet", rgb, depth, c2w),
        "scannet_flat": write_scannet(tmp_path / "scannet_flat", rgb, depth, c2w, frames=False),
        "folder": tmp_path / "walk",
        "video": write_video(tmp_path / "walk.avi", rgb, 10.0),
    }
    write_folder(paths["folder"], rgb, suffix=".jpg")
    write_calib(paths["folder"] / "calib.txt", [20.0, 20.0, 12.0, 8.0])
    t_ns = (onp.arange(N) * 5e7).astype(onp.int64) + 10**18
    euroc = write_euroc(tmp_path / "euroc", rgb[..., 0], t_ns, t_ns, random_poses(N))
    paths["euroc"], paths["euroc_mav0"] = euroc, euroc / "mav0"
    return paths


def test_each_layout_is_detected(layouts):
    for name, path in layouts.items():
        assert detect_dataset(path) == name.split("_")[0], name


def test_a_video_by_content_whatever_its_extension(layouts, tmp_path):
    odd = tmp_path / "clip.bin"
    odd.write_bytes(layouts["video"].read_bytes())
    assert detect_dataset(odd) == "video"


@pytest.mark.parametrize("what", ["missing", "empty folder", "text file", "single image"])
def test_unknown_path_is_one_line_naming_it(tmp_path, what):
    path = {
        "missing": tmp_path / "nope",
        "empty folder": tmp_path / "empty",
        "text file": tmp_path / "notes.txt",
        "single image": tmp_path / "walk" / "img_0.png",
    }[what]
    if what == "empty folder":
        path.mkdir()
    elif what == "text file":
        path.write_text("hello\n")
    elif what == "single image":
        write_folder(path.parent, random_rgb(1, H, W))
    with pytest.raises(UserError) as err:
        detect_dataset(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and "\n" not in msg
    assert "rgb.txt (tum)" in msg and "images (folder)" in msg  # lists what is expected


def test_ambiguous_folder_names_the_candidates_and_the_key(layouts):
    root = layouts["folder"]
    (root / "rgb.txt").write_text("# timestamp filename\n0.0 img_0.jpg\n")
    with pytest.raises(UserError) as err:
        detect_dataset(root)
    msg = str(err.value)
    assert msg.startswith(str(root)) and "tum and folder" in msg and "data.dataset" in msg
