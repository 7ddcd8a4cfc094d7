"""`igslam map --set mapping.backend=pallas` against the reference backend on one tiny synthetic
setting: the Pallas kernels (interpret mode on CPU) must give the same PSNR within 0.1 dB.

About 40 s here. Measured 2026-12-17 on the 2-core machine: 38 s for both runs (284 s before the
kernels' zero fill of the pair-buffer padding used wide stores: in interpret mode every store
copies the whole output)."""

from __future__ import annotations

import json

from slam_tiny import OFFICIAL_INSERTION

from igslam_jax import cli

TINY = [
    "camera.H=24", "camera.W=32", "camera.fx=24", "camera.fy=24", "camera.cx=15.5",
    "camera.cy=11.5", "camera.H_out=24", "camera.W_out=32",
    "data.synthetic.num_frames=6", "data.synthetic.fps=3",
    "mapping.g_max=1024", "mapping.iters_per_level=2", "mapping.window_size=2",
    "mapping.post_process_iters=6", "mapping.k_tile=64", "mapping.mask_kernel=4",
    *OFFICIAL_INSERTION,
]  # fmt: skip


def _map(out, backend: str) -> dict:
    sets = [a for k in [*TINY, f"mapping.backend={backend}"] for a in ("--set", k)]
    assert cli.main(["map", "--out", str(out), "--kf-every", "2", "--no-progress", *sets]) == 0
    return json.loads((out / "metrics.json").read_text())


def test_pallas_map_psnr_equals_reference(tmp_path):
    ref = _map(tmp_path / "reference", "reference")
    pal = _map(tmp_path / "pallas", "pallas")
    assert ref["num_gaussians"] == pal["num_gaussians"] > 0
    assert abs(ref["psnr"] - pal["psnr"]) < 0.1
    assert abs(ref["no_post"]["psnr"] - pal["no_post"]["psnr"]) < 0.1
