"""User errors through the CLI: one line naming the file/key, exit code 2, no traceback.

Two cases run the real process (`python -m igslam_jax.cli`: exit status, nothing else on stderr);
the others call `cli.main` in this process (~5 s of interpreter and JAX start-up saved each).
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from igslam_jax import cli


def igslam(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "igslam_jax.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


@pytest.fixture
def igslam_here(capsys):
    """`cli.main` in this process, returning what `igslam` would (exit code, stdout, stderr)."""

    def run(*args: str) -> subprocess.CompletedProcess:
        capsys.readouterr()
        code = cli.main(list(args))
        out = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out.out, out.err)

    return run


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


def test_wrong_type_for_key(tmp_path, igslam_here):
    proc = igslam_here("synth", str(tmp_path / "o"), "--format", "tum", "--set", "camera.H_out=abc")
    assert_user_error(proc, "camera.H_out")


def test_missing_trajectory_file(tmp_path, igslam_here):
    gt = tmp_path / "gt.txt"
    gt.write_text("1.0 0 0 0 0 0 0 1\n")
    assert_user_error(igslam_here("ate", str(tmp_path / "nope.txt"), str(gt)), "nope.txt")


def test_malformed_trajectory_line_names_file_and_line(tmp_path, igslam_here):
    gt = tmp_path / "groundtruth.txt"
    gt.write_text("# comment\n1.0 0 0 0 0 0 0 1\n2.0 0 0 zero 0 0 0 1\n")
    assert_user_error(igslam_here("ate", str(gt), str(gt)), "groundtruth.txt:3")


def test_help_works():
    proc = igslam("--help")
    assert proc.returncode == 0 and "usage" in proc.stdout


@pytest.mark.parametrize("argv", [["ate", "--help"], ["synth", "--help"]])
def test_command_help_works(argv, capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 0 and "usage" in capsys.readouterr().out


@pytest.fixture(scope="module")
def tum_dir(tmp_path_factory):
    """A 4-frame TUM-layout sequence written by `igslam synth` (with its read-back config)."""
    out = tmp_path_factory.mktemp("synth") / "tum"
    assert cli.main(["synth", str(out), "--format", "tum", "--frames", "4"]) == 0
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def inspect(run, root):
    return run(
        "inspect", "--data", str(root), "--config", str(root / "igslam.yaml"), "--no-progress"
    )


def test_dataset_reads_cleanly(tum_dir, igslam_here):
    proc = inspect(igslam_here, tum_dir)
    assert proc.returncode == 0, proc.stderr
    assert "frames        4" in proc.stdout and "poses 4/4, depth 4/4" in proc.stdout


def test_missing_dataset_folder(tum_dir, tmp_path, igslam_here):
    proc = igslam_here(
        "inspect", "--data", str(tmp_path / "gone"), "--config", str(tum_dir / "igslam.yaml")
    )
    assert_user_error(proc, "gone")


def test_malformed_groundtruth_line(tum_dir, tmp_path, igslam_here):
    root = _copy(tum_dir, tmp_path / "seq")
    lines = (root / "groundtruth.txt").read_text().splitlines(keepends=True)
    lines[4] = lines[4].replace(" ", " x", 1)  # second data line (file line 5)
    (root / "groundtruth.txt").write_text("".join(lines))
    assert_user_error(inspect(igslam_here, root), "groundtruth.txt:5")


def test_unreadable_image(tum_dir, tmp_path, igslam_here):
    root = _copy(tum_dir, tmp_path / "seq")
    bad = sorted((root / "rgb").iterdir())[2]
    bad.write_bytes(b"not an image")
    assert_user_error(inspect(igslam_here, root), bad.name)


def test_image_of_another_size(tum_dir, tmp_path, igslam_here):
    import cv2
    import numpy as onp

    root = _copy(tum_dir, tmp_path / "seq")
    bad = sorted((root / "rgb").iterdir())[1]
    cv2.imwrite(str(bad), onp.zeros((60, 80, 3), onp.uint8))
    assert_user_error(inspect(igslam_here, root), bad.name)
