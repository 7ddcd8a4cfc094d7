"""`igslam map` on a tiny synthetic setting: run directory contents, metrics consistent with an
independent recomputation (scikit-image PSNR of the saved render PNGs, plyfile count), noisy
depth with its matching variance, refusal of an existing run directory; `igslam eval` of the
map's run directory scores it again."""

from __future__ import annotations

import json
import shutil

import cv2
import numpy as onp
import pytest
from plyfile import PlyData
from skimage.metrics import peak_signal_noise_ratio
from slam_tiny import OFFICIAL_INSERTION

from igslam_jax import cli
from igslam_jax.commands.map import noisy_depth
from igslam_jax.io.rundir import METRIC_KEYS

TINY = [
    "camera.H=48", "camera.W=64", "camera.fx=48", "camera.fy=48", "camera.cx=31.5",
    "camera.cy=23.5", "camera.H_out=48", "camera.W_out=64",
    "data.synthetic.trajectory=", "data.synthetic.num_frames=12", "data.synthetic.fps=6",
    "mapping.g_max=3000", "mapping.iters_per_level=3", "mapping.window_size=3",
    "mapping.post_process_iters=30", "mapping.k_tile=64", "mapping.mask_kernel=8",
    *OFFICIAL_INSERTION,
]  # fmt: skip


def _args(out, *extra):
    sets = [a for k in TINY for a in ("--set", k)]
    return ["map", "--out", str(out), "--kf-every", "3", "--no-progress", *sets, *extra]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("map") / "run"
    assert cli.main(_args(out, "--depth-noise", "0.005")) == 0
    return out


def test_outputs_and_metrics(run_dir):
    m = json.loads((run_dir / "metrics.json").read_text())
    assert tuple(m)[: len(METRIC_KEYS)] == METRIC_KEYS  # the common keys of every command
    assert m["ate_rmse_m"] is None  # the poses are the ground truth's
    assert m["num_frames"] == 12 and m["num_keyframes"] == 4
    assert [r["frame"] for r in m["per_frame"]] == [5, 10]  # every 5th, keyframes 0,3,6,9 out
    assert m["num_gaussians"] > 0
    assert m["psnr"] > 12.0 and m["no_post"]["psnr"] > 10.0
    assert m["depth_l1_cm"] is not None and onp.isfinite(m["depth_l1_cm"])
    ply = PlyData.read(str(run_dir / "map.ply"))
    assert ply["vertex"].count == m["num_gaussians"]
    assert (run_dir / "psnr_per_frame.png").stat().st_size > 0
    assert (run_dir / "config.yaml").is_file()


def test_render_png_matches_reported_psnr(run_dir):
    m = json.loads((run_dir / "metrics.json").read_text())
    for row in m["per_frame"]:
        pair = cv2.imread(str(run_dir / "renders" / f"frame{row['frame']:06d}.png"))[..., ::-1]
        w = pair.shape[1] // 2
        ref = peak_signal_noise_ratio(pair[:, w:], pair[:, :w], data_range=255)
        assert abs(ref - row["psnr"]) < 0.5  # 8-bit quantisation of both images


def test_noisy_depth_has_matching_variance():
    rng = onp.random.default_rng(0)
    z = onp.full((200, 200), 2.0, onp.float32)
    z[:, :100] = 4.0
    noisy, var = noisy_depth(z, 0.01, rng)
    for sl, zz in ((slice(0, 100), 4.0), (slice(100, 200), 2.0)):
        expected = (0.01 * zz**2) ** 2
        onp.testing.assert_allclose(var[:, sl], expected, rtol=1e-5)
        onp.testing.assert_allclose(onp.var(noisy[:, sl] - zz), expected, rtol=0.05)
    clean, ones = noisy_depth(z, 0.0, rng)
    onp.testing.assert_array_equal(clean, z)
    onp.testing.assert_array_equal(ones, 1.0)


def test_eval_scores_the_map_again(run_dir, tmp_path):
    """`igslam eval` of a copy of the map's run directory: the common keys, the same frames
    and image metrics from the PLY, the map run's other keys kept."""
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    before = json.loads((copy / "metrics.json").read_text())
    assert cli.main(["eval", str(copy)]) == 0
    m = json.loads((copy / "metrics.json").read_text())
    assert tuple(m)[: len(METRIC_KEYS)] == METRIC_KEYS
    assert m["ate_rmse_m"] is None  # no trajectory.txt: the ground-truth poses
    assert [r["frame"] for r in m["per_frame"]] == [r["frame"] for r in before["per_frame"]]
    for k in ("num_frames", "num_keyframes", "num_gaussians", "fps", "overflow", "kf_every"):
        assert m[k] == before[k], k
    for k in ("psnr", "ssim", "depth_l1_cm"):
        assert abs(m[k] - before[k]) < 1e-3 * abs(before[k]), k


def test_existing_out_dir_is_refused(run_dir, capsys):
    assert cli.main(_args(run_dir)) == 2
    assert "exists" in capsys.readouterr().err
