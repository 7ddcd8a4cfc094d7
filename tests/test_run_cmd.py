"""`igslam run` on a tiny synthetic setting: the run directory (trajectory, keyframes, PLY,
renders, plots, metrics), Ctrl-C mid-run leaves a checkpoint and `--resume` ends with exactly
the trajectory and metrics of an uninterrupted run; an existing --out is refused; an unreadable
frame is skipped with a warning naming it."""

from __future__ import annotations

import json

import numpy as onp
import pytest
from plyfile import PlyData
from slam_tiny import TINY

from igslam_jax import cli
from igslam_jax.commands import run as run_cmd
from igslam_jax.errors import UserError
from igslam_jax.io.trajectory import read_tum_trajectory

SETS = [*TINY, "data.max_frames=30", "run.checkpoint_every=10"]


def _args(out, *extra):
    return ["run", "--out", str(out), "--no-progress", *[a for k in SETS for a in ("--set", k)],
            *extra]  # fmt: skip


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    full = root / "full"
    assert cli.main(_args(full)) == 0

    cut = root / "cut"
    orig = run_cmd.SafeFrames.track_input

    def interrupt(self, i, t0):
        if i == 15:
            raise KeyboardInterrupt
        return orig(self, i, t0)

    mp = pytest.MonkeyPatch()
    mp.setattr(run_cmd.SafeFrames, "track_input", interrupt)
    assert cli.main(_args(cut)) == 130
    mp.undo()
    assert (cut / "checkpoint.npz").is_file() and not (cut / "metrics.json").exists()
    assert cli.main(_args(cut, "--resume")) == 0
    return full, cut


def test_run_directory(runs):
    full, _ = runs
    m = json.loads((full / "metrics.json").read_text())
    for k in ("ate_rmse_m", "psnr", "ssim", "lpips", "depth_l1_cm", "fps", "num_frames",
              "num_keyframes", "num_gaussians", "peak_rss_mb", "overflow"):  # fmt: skip
        assert k in m
    assert m["num_frames"] == 30 and m["compilations"] == 1
    assert onp.isfinite(m["ate_rmse_m"]) and onp.isfinite(m["psnr"])
    t, c2w = read_tum_trajectory(full / "trajectory.txt")
    assert len(t) == 30 and onp.all(onp.isfinite(c2w))
    tk, _ = read_tum_trajectory(full / "keyframes.txt")
    assert len(tk) == m["num_keyframes"] and set(tk) <= set(t)
    assert PlyData.read(str(full / "map.ply"))["vertex"].count == m["num_gaussians"]
    renders = sorted(p.name for p in (full / "renders").glob("*.png"))
    assert renders == [f"frame{r['frame']:06d}.png" for r in m["per_frame"]]
    for name in ("trajectory.png", "psnr_per_frame.png", "config.yaml"):
        assert (full / name).stat().st_size > 0


def test_resume_equals_uninterrupted(runs):
    full, cut = runs
    assert (full / "trajectory.txt").read_text() == (cut / "trajectory.txt").read_text()
    assert (full / "keyframes.txt").read_text() == (cut / "keyframes.txt").read_text()
    a = json.loads((full / "metrics.json").read_text())
    b = json.loads((cut / "metrics.json").read_text())
    for k in ("ate_rmse_m", "psnr", "ssim", "depth_l1_cm", "num_keyframes", "num_gaussians"):
        assert a[k] == b[k], k
    assert (full / "map.ply").read_bytes() == (cut / "map.ply").read_bytes()


def test_existing_out_is_refused(runs, capsys):
    full, _ = runs
    assert cli.main(_args(full)) == 2
    assert "--resume" in capsys.readouterr().err


class _Flaky:
    name = "flaky"
    timestamps = onp.arange(4, dtype=float)
    gt_poses = None

    def __len__(self):
        return 4

    def __getitem__(self, i):
        from igslam_jax.data.frame import Frame

        if i == 2:
            raise UserError("/data/rgb/0002.png: cannot decode image")
        img = onp.full((6, 8, 3), 0.1 * (i + 1), onp.float32)
        return Frame(index=i, timestamp=float(i), image=img, intrinsics=onp.ones(4))


def test_unreadable_frame_is_skipped_with_a_warning(capsys):
    frames = run_cmd.SafeFrames(_Flaky(), (6, 8))
    inputs = [frames.track_input(i, 0.0) for i in range(4)]
    assert "0002.png" in capsys.readouterr().err
    assert frames.bad.keys() == {2}
    onp.testing.assert_array_equal(onp.asarray(inputs[2].image), 0.0)  # blank: tracker skips it
    onp.testing.assert_allclose(onp.asarray(inputs[3].image), 0.4)
    again = run_cmd.SafeFrames(_Flaky(), (6, 8))
    images = [again[i].image for i in range(4)]  # in order, as the trajectory filler reads
    onp.testing.assert_allclose(images[2], 0.2)  # the previous readable image stands in
