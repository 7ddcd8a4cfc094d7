"""Run directories: refusal rules and reuse, atomic writes and their mode, read-only folders,
metrics keys, config round trip, plots."""

from __future__ import annotations

import errno
import json
import os
import stat

import numpy as onp
import pytest
import skimage.io

from igslam_jax.config import load_config
from igslam_jax.errors import UserError
from igslam_jax.io.plots import plot_per_frame, plot_trajectory
from igslam_jax.io.rundir import holds_results, prepare_run_dir, write_config, write_metrics
from igslam_jax.io.trajectory import write_tum_trajectory


def test_existing_output_dir_is_refused_without_resume(tmp_path):
    out = tmp_path / "run"
    prepare_run_dir(out)
    (out / "metrics.json").write_text("{}")
    with pytest.raises(UserError, match="--resume"):
        prepare_run_dir(out)
    assert prepare_run_dir(out, resume=True) == out
    with pytest.raises(UserError, match="nothing to resume"):
        prepare_run_dir(tmp_path / "missing", resume=True)


def test_metrics_written_atomically_with_nonfinite_as_null(tmp_path):
    record = {"psnr": onp.float32(31.5), "fps": float("nan"), "extra": 3}
    assert write_metrics(tmp_path, record) is record
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk == {"psnr": pytest.approx(31.5), "fps": None, "extra": 3}
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary files left behind


def test_resolved_config_reloads_identically(tmp_path):
    cfg = load_config(None, ["mapping.window_size=3", "camera.fx=101.5"])
    write_config(tmp_path, cfg)
    assert load_config(tmp_path / "config.yaml") == cfg


def test_plots_are_pngs(tmp_path):
    t = onp.linspace(0, 1, 20)
    xyz = onp.stack([t, 0 * t, t**2], -1)
    plot_trajectory(tmp_path / "traj.png", xyz, xyz + 0.01, xyz[::5])
    plot_per_frame(
        tmp_path / "psnr.png", list(range(0, 20, 5)), [30.0, 31.0, 29.5, 32.0], "PSNR [dB]"
    )
    for name in ("traj.png", "psnr.png"):
        img = skimage.io.imread(tmp_path / name)
        assert img.ndim == 3 and img.shape[0] > 100 and img.std() > 1  # a non-blank picture


def test_a_folder_left_by_a_failed_start_is_reused(tmp_path):
    """A run that failed after writing its config.yaml (and nothing else) leaves no folder that
    blocks the rerun; a folder with a config.yaml of the user's own, or any result, is kept."""
    out = prepare_run_dir(tmp_path / "run")
    write_config(out, load_config(None))
    (out / ".metrics.json.tmp123").write_text("{")  # a write cut short
    assert not holds_results(out)
    assert prepare_run_dir(out) == out
    (out / "trajectory.txt").write_text("")
    assert holds_results(out)
    with pytest.raises(UserError, match="output directory exists"):
        prepare_run_dir(out)
    own = tmp_path / "own"
    own.mkdir()
    (own / "config.yaml").write_text("mapping:\n  window_size: 3\n")  # not written by igslam
    with pytest.raises(UserError, match="output directory exists"):
        prepare_run_dir(own)


def test_outputs_share_one_mode(tmp_path):
    """Every output is written with the mode of the user's other files (0666 less the umask),
    the trajectories too (they were 0600)."""
    umask = os.umask(0o022)
    try:
        write_tum_trajectory(
            tmp_path / "trajectory.txt", onp.zeros(2), onp.tile(onp.eye(4), (2, 1, 1))
        )
        write_metrics(tmp_path, {"psnr": 1.0})
        write_config(tmp_path, load_config(None))
    finally:
        os.umask(umask)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == dict.fromkeys(("trajectory.txt", "metrics.json", "config.yaml"), 0o644)


def _refuse_writes_under(monkeypatch, folder):
    """Make the system refuse every new file or folder under `folder` (as a read-only folder
    does, whoever runs the test: root ignores the permission bits)."""
    folder = os.path.abspath(folder)
    real_open, real_mkdir = os.open, os.mkdir

    def inside(path) -> bool:
        return os.path.abspath(path).startswith(folder + os.sep)

    def refusing_open(path, flags, *a, **k):
        if flags & os.O_CREAT and inside(path):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(path, flags, *a, **k)

    def refusing_mkdir(path, *a, **k):
        if inside(path):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_mkdir(path, *a, **k)

    monkeypatch.setattr(os, "open", refusing_open)
    monkeypatch.setattr(os, "mkdir", refusing_mkdir)


def test_read_only_folders_are_one_line_errors(tmp_path, monkeypatch):
    parent = tmp_path / "ro"
    parent.mkdir()
    _refuse_writes_under(monkeypatch, parent)
    with pytest.raises(UserError, match="cannot create the output directory .Permission denied"):
        prepare_run_dir(parent / "run")
    with pytest.raises(UserError, match=r"ro/metrics.json: cannot write \(Permission denied\)"):
        write_metrics(parent, {"psnr": 1.0})
    assert list(parent.iterdir()) == []  # no temporary file left
