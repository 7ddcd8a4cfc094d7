"""`igslam map --set mapping.backend=pallas` against the reference backend on one tiny synthetic
setting (the synthetic config's dense insertion, which renders the map to find uncovered pixels,
one pyramid level): the Pallas kernels (interpret mode on CPU) must give the same Gaussian count
and the same PSNR within 0.02 dB (they agree to about 1e-5 dB; docs/benchmarks.md).

k_tile 256 so that no block of the reference drops candidates (the Pallas backend composites
every pair; with k_tile 64 the reference drops candidates and the two maps differ). The
3-level pyramid of the official insertion would triple the compiled render programs (about
twice the mapping cycle's compile time) without testing anything backend-specific."""

from __future__ import annotations

import json

from igslam_jax import cli

TINY = [
    "camera.H=24", "camera.W=32", "camera.fx=24", "camera.fy=24", "camera.cx=15.5",
    "camera.cy=11.5", "camera.H_out=24", "camera.W_out=32",
    "data.synthetic.trajectory=", "data.synthetic.num_frames=6", "data.synthetic.fps=3",
    "mapping.g_max=2048", "mapping.iters_per_level=1", "mapping.window_size=2",
    "mapping.post_process_iters=3", "mapping.mask_kernel=4",
]  # fmt: skip


def _map(out, backend: str) -> dict:
    sets = [a for k in [*TINY, f"mapping.backend={backend}"] for a in ("--set", k)]
    assert cli.main(["map", "--out", str(out), "--kf-every", "2", "--no-progress", *sets]) == 0
    return json.loads((out / "metrics.json").read_text())


def test_pallas_map_psnr_equals_reference(tmp_path):
    ref = _map(tmp_path / "reference", "reference")
    pal = _map(tmp_path / "pallas", "pallas")
    assert ref["num_gaussians"] == pal["num_gaussians"] > 0
    assert abs(ref["psnr"] - pal["psnr"]) < 0.02
    assert abs(ref["no_post"]["psnr"] - pal["no_post"]["psnr"]) < 0.02
