"""Run directories: refusal rules, atomic writes, metrics keys, config round trip, plots."""

from __future__ import annotations

import json

import numpy as onp
import pytest
import skimage.io

from igslam_jax.config import load_config
from igslam_jax.errors import UserError
from igslam_jax.io.plots import plot_per_frame, plot_trajectory
from igslam_jax.io.rundir import prepare_run_dir, write_config, write_metrics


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
