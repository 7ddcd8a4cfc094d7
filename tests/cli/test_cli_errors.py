"""User errors through the installed CLI: one line naming the file/key, exit code 2, no traceback."""

from __future__ import annotations

import subprocess
import sys

import pytest


def igslam(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "igslam_jax.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


def assert_user_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr  # exactly one line, no traceback
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_unknown_config_key(tmp_path):
    assert_user_error(
        igslam("synth", str(tmp_path / "o"), "--format", "tum", "--set", "mapping.bogus=1"),
        "mapping.bogus",
    )


def test_wrong_type_for_key(tmp_path):
    proc = igslam("synth", str(tmp_path / "o"), "--format", "tum", "--set", "camera.H_out=abc")
    assert_user_error(proc, "camera.H_out")


def test_missing_trajectory_file(tmp_path):
    gt = tmp_path / "gt.txt"
    gt.write_text("1.0 0 0 0 0 0 0 1\n")
    assert_user_error(igslam("ate", str(tmp_path / "nope.txt"), str(gt)), "nope.txt")


def test_malformed_trajectory_line_names_file_and_line(tmp_path):
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("# comment\n1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n")
    assert_user_error(igslam("ate", str(gt), str(gt)), "groundtruth.txt:3")


@pytest.mark.parametrize("argv", [["--help"], ["ate", "--help"], ["synth", "--help"]])
def test_help_works(argv):
    proc = igslam(*argv)
    assert proc.returncode == 0 and "usage" in proc.stdout


@pytest.fixture(scope="module")
def tum_dir(tmp_path_factory):
    """A 4-frame TUM-layout sequence written by `igslam synth` (with its read-back config)."""
    out = tmp_path_factory.mktemp("synth") / "tum"
    proc = igslam("synth", str(out), "--format", "tum", "--frames", "4")
    assert proc.returncode == 0, proc.stderr
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def inspect(root):
    return igslam(
        "inspect", "--data", str(root), "--config", str(root / "igslam.yaml"), "--no-progress"
    )


def test_dataset_reads_cleanly(tum_dir):
    proc = inspect(tum_dir)
    assert proc.returncode == 0, proc.stderr
    assert "frames        4" in proc.stdout and "poses 4/4, depth 4/4" in proc.stdout


def test_missing_dataset_folder(tum_dir, tmp_path):
    proc = igslam(
        "inspect", "--data", str(tmp_path / "gone"), "--config", str(tum_dir / "igslam.yaml")
    )
    assert_user_error(proc, "gone")


def test_malformed_groundtruth_line(tum_dir, tmp_path):
    root = _copy(tum_dir, tmp_path / "seq")
    lines = (root / "groundtruth.txt").read_text().splitlines(keepends=True)
    lines[4] = lines[4].replace(" ", " x", 1)  # second data line (file line 5)
    (root / "groundtruth.txt").write_text("".join(lines))
    assert_user_error(inspect(root), "groundtruth.txt:5")


def test_unreadable_image(tum_dir, tmp_path):
    root = _copy(tum_dir, tmp_path / "seq")
    bad = sorted((root / "rgb").iterdir())[2]
    bad.write_bytes(b"not an image")
    assert_user_error(inspect(root), bad.name)


def test_image_of_another_size(tum_dir, tmp_path):
    import cv2
    import numpy as onp

    root = _copy(tum_dir, tmp_path / "seq")
    bad = sorted((root / "rgb").iterdir())[1]
    cv2.imwrite(str(bad), onp.zeros((60, 80, 3), onp.uint8))
    assert_user_error(inspect(root), bad.name)
