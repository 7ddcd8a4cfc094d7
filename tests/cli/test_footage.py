"""A user's own footage with one flag: `igslam track --data clip.avi --set data.calib=calib.txt`
runs with configs/own.yaml, the dataset type detected from the path and the working size taken
from the frames; the config each `--data` path gets by default; unknown paths are one line."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as onp
import pytest
import yaml

from igslam_jax import cli
from igslam_jax.commands import track as track_cmd
from igslam_jax.commands.common import config_from_args
from igslam_jax.config import config_to_dict, load_config
from igslam_jax.io.rundir import METRIC_KEYS

H, W, N = 48, 64, 10
SYNTH = ["camera.H=48", "camera.W=64", "camera.fx=48", "camera.fy=48", "camera.cx=31.5",
         "camera.cy=23.5"]  # fmt: skip


@pytest.fixture(scope="module")
def footage(tmp_path_factory):
    """A TUM layout written by `igslam synth` at 64x48 and its frames as a lossless .avi with a
    calib.txt next to it (the synthetic camera's intrinsics)."""
    root = tmp_path_factory.mktemp("footage")
    tum = root / "tum"
    sets = [a for k in SYNTH for a in ("--set", k)]
    assert cli.main(["synth", str(tum), "--format", "tum", "--frames", str(N), *sets]) == 0
    clip = root / "clip.avi"
    writer = cv2.VideoWriter(str(clip), cv2.VideoWriter_fourcc(*"FFV1"), 10.0, (W, H))
    for png in sorted((tum / "rgb").glob("*.png")):
        writer.write(cv2.imread(str(png)))
    writer.release()
    (root / "calib.txt").write_text("48 48 31.5 23.5\n")
    return root


def _config(*argv):
    return config_from_args(cli.build_parser().parse_args(list(argv)))


def _same(a, b):
    return config_to_dict(a) == config_to_dict(b)


def test_default_config_follows_the_data(footage):
    clip, tum = str(footage / "clip.avi"), str(footage / "tum")
    # a video: configs/own.yaml with the detected type, nothing of the synthetic scene's tuning
    cfg = _config("track", "--data", clip)
    assert _same(cfg, load_config("own.yaml", [f"data.path={clip}", "data.dataset=video"]))
    base = load_config("base.yaml")
    for section in ("tracking", "mapping", "eval", "hyper"):
        assert getattr(cfg, section) == getattr(base, section), section
    assert (cfg.camera.H_out, cfg.camera.W_out) == (0, 0)
    # a TUM folder: configs/tum.yaml; an explicit data.dataset wins over the detection
    assert _same(_config("run", "--data", tum), load_config("tum.yaml", [f"data.path={tum}"]))
    cfg = _config("inspect", "--data", tum, "--set", "data.dataset=folder")
    assert cfg.data.dataset == "folder" and cfg.camera.H_out == 0  # own.yaml
    # --config wins; the type is still detected when that file does not name one
    cfg = _config("track", "--data", clip, "--config", "base.yaml")
    assert cfg.data.dataset == "video" and _same(
        dataclasses.replace(cfg, data=load_config("base.yaml").data), load_config("base.yaml")
    )
    # no --data: the built-in scene's configs, as before
    assert _same(_config("run"), load_config("synthetic.yaml"))
    assert _same(_config("map"), load_config("synthetic_map.yaml"))


@pytest.mark.parametrize("layout", ["unknown", "ambiguous", "missing"])
def test_undetectable_data_is_one_line_naming_the_path(footage, tmp_path, capsys, layout):
    path = tmp_path / layout
    if layout != "missing":
        path.mkdir()
        (path / "notes.txt").write_text("nothing to read\n")
    if layout == "ambiguous":  # an image folder that also holds a TUM list
        cv2.imwrite(str(path / "0.png"), onp.zeros((H, W, 3), onp.uint8))
        (path / "rgb.txt").write_text("0.0 0.png\n")
    capsys.readouterr()
    assert cli.main(["track", "--data", str(path), "--out", str(tmp_path / "o")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0], lines
    assert ("data.dataset" if layout == "ambiguous" else "mav0/cam0/data.csv") in lines[0]
    assert not (tmp_path / "o").exists()


def test_video_without_calibration_names_the_key(footage, tmp_path, capsys):
    clip = tmp_path / "clip.avi"
    clip.write_bytes((footage / "clip.avi").read_bytes())  # no calib.txt next to this one
    capsys.readouterr()
    assert cli.main(["inspect", "--data", str(clip), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'data.calib'" in err[0]


def test_first_frame_reaches_the_tracker_at_the_frames_size(footage, monkeypatch):
    """What `igslam track` hands the tracker, without tracking: the working size and the
    intrinsics come from the video and calib.txt (no camera key set)."""
    seen = {}

    def stop(cfg, hyper, dataset, params, progress=True):
        seen.update(cfg=cfg, frame=dataset[0])
        raise KeyboardInterrupt

    monkeypatch.setattr(track_cmd, "track_sequence", stop)
    monkeypatch.chdir(footage)
    args = ["track", "--data", "clip.avi", "--set", "data.calib=calib.txt", "--out", "o1"]
    assert cli.main(args) == 130
    cam = seen["cfg"].camera
    assert (cam.H, cam.W, cam.H_out, cam.W_out) == (H, W, H, W)
    assert seen["frame"].image.shape == (H, W, 3)
    onp.testing.assert_allclose(seen["frame"].intrinsics, [48.0, 48.0, 31.5, 23.5])
    written = yaml.safe_load((footage / "o1" / "config.yaml").read_text())
    assert written["camera"]["H_out"] == H and written["data"]["dataset"] == "video"


def test_track_own_video_with_one_flag(footage, monkeypatch):
    """The user's command, nothing else set: it runs to the end (tracking quality is not the
    point here: the official motion threshold admits no second keyframe at 64x48)."""
    monkeypatch.chdir(footage)
    argv = ["track", "--data", "clip.avi", "--set", "data.calib=calib.txt", "--out", "run"]
    assert cli.main([*argv, "--no-progress"]) == 0
    m = json.loads((footage / "run" / "metrics.json").read_text())
    assert m["num_frames"] == N and m["ate_rmse_m"] is None  # a video has no ground truth
    assert tuple(m)[: len(METRIC_KEYS)] == METRIC_KEYS  # the common keys of every command
    nothing_mapped = ("psnr", "ssim", "lpips", "depth_l1_cm", "num_gaussians")
    assert all(m[k] is None for k in nothing_mapped) and m["overflow"]["kf_overflow"] == 0
    t = onp.loadtxt(footage / "run" / "trajectory.txt", ndmin=2)
    assert t.shape == (N, 8) and onp.all(onp.isfinite(t))
    onp.testing.assert_allclose(t[:, 0], onp.arange(N) / 10.0)
