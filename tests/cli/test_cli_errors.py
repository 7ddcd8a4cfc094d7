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
