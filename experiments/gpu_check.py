"""GPU check: one prepared run for a machine with one GPU (sized for about 8 minutes on an H100).

    python experiments/gpu_check.py [--out experiments/results] [--frames 150]
    python experiments/gpu_check.py --smoke    # tiny sizes, any machine (CPU: interpret mode)

Writes OUT/gpu_check.md (the table) and OUT/gpu_check.json, rows in this order:

1. render: the `pallas` backend next to the `reference` backend on the same device and scene
   (`bench_render.make_scene`: a room of Gaussians), forward and forward+backward median wall
   time, at 640x320/200k and 1200x680/500k Gaussians (W x H / N);
2. run: `igslam run` with configs/replica.yaml (640x320 working size, the official mapping
   settings, `mapping.backend=auto`: pallas on a GPU) on a Replica-size sequence, the built-in
   room written at 1200x680 in the Replica layout along 5 s of the real TUM fr1/xyz camera path
   (`igslam synth --format replica --traj fr1_xyz`, 150 frames): fps over
   every frame (with the first step's compilation) and after the first step, keyframes,
   Gaussians, PSNR;
3. equal: pallas = reference on that run's map, rendered from the ground-truth poses of every
   10th frame: max |colour difference|, the PSNR of one against the other, and the relative L2
   difference of the gradients of a photometric loss w.r.t. the Gaussians' means and colours
   (the reference with K_TILE 1024 so that it cuts no candidates; its overflow is reported);
4. memory: the device's peak bytes in use (`Device.memory_stats`, none on CPU) and the peak
   resident memory of this process.

The GPU figures of the README and docs/benchmarks.md stay unmeasured until this has run on one.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as onp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from bench_render import bench  # noqa: E402

from igslam_jax import cli  # noqa: E402
from igslam_jax.commands.eval import gaussians_from_ply  # noqa: E402
from igslam_jax.config import load_config  # noqa: E402
from igslam_jax.data.registry import open_dataset, resolve_camera  # noqa: E402
from igslam_jax.mapping.render import render  # noqa: E402

FULL_SIZES = ((640, 320, 200_000), (1200, 680, 500_000))
SMOKE_SIZES = ((64, 48, 2_000), (96, 64, 4_000))
EXACT_K_TILE = 1024  # reference candidates per block in the equality check
SMOKE_FRAMES, SMOKE_SPEED = 30, 3  # the smoke run's clip: 3 s of the fr1_xyz path
# The smoke run: a 120x68 raw camera (the Replica aspect), 64x32 working size, small budgets.
SMOKE_CAMERA = [
    "camera.H=68", "camera.W=120", "camera.fx=60", "camera.fy=60", "camera.cx=59.5",
    "camera.cy=33.5",
]  # fmt: skip
SMOKE_RUN = [
    *SMOKE_CAMERA, "camera.H_out=32", "camera.W_out=64", "tracking.kf_max=24",
    "tracking.frontend_window=8", "tracking.warmup=4", "tracking.max_factors=24",
    "tracking.global_e_max=48", "tracking.global_iters=1", "hyper.motion_thresh=0.4",
    "mapping.g_max=4000", "mapping.iters_per_level=1", "mapping.post_process_iters=20",
    "mapping.mask_kernel=8",
]  # fmt: skip
COLUMNS = [
    ("check", "check", ""),
    ("setting", "setting", ""),
    ("pallas", "pallas", ""),
    ("reference", "reference", ""),
    ("note", "note", ""),
]


def _row(check: str, setting: str, pallas: str, reference: str = "", note: str = "") -> dict:
    """One table row (printed as it is made: the run may be cut short)."""
    row = dict(check=check, setting=setting, pallas=pallas, reference=reference, note=note)
    print(row, flush=True)
    return row


def render_rows(sizes, runs: int) -> list[dict]:
    """Forward and forward+backward ms of both backends at each (W, H, N)."""
    rows = []
    for width, height, n in sizes:
        r = {be: bench(n, width, height, 256, be, runs) for be in ("pallas", "reference")}
        for key, what in (("t_fwd", "forward"), ("t_bwd", "forward+backward")):
            p, ref = r["pallas"][key] * 1e3, r["reference"][key] * 1e3
            note = (
                f"reference / pallas {ref / p:.1f}x; pallas overflow {r['pallas']['overflow']}, "
                f"reference {r['reference']['overflow']}"
            )
            setting = f"{what} {width}x{height}/{n // 1000}k"
            rows.append(_row("render", setting, f"{p:.2f} ms", f"{ref:.2f} ms", note))
    return rows


def igslam(*argv: str) -> None:
    """`igslam argv` in this process (its programs stay compiled for what follows)."""
    code = cli.main(list(argv))
    if code != 0:
        raise SystemExit(f"igslam {' '.join(argv)}: exit code {code}")


def run_rows(work: Path, frames: int, smoke: bool) -> tuple[list[dict], Path]:
    """`igslam synth` a Replica-layout sequence, `igslam run` it; the row and the run folder."""
    data, out = work / "replica_room", work / "run"
    cam = SMOKE_CAMERA if smoke else []
    synth = ["synth", str(data), "--format", "replica", "--config", "replica.yaml"]
    path = ["--traj", "fr1_xyz", "--speed", str(SMOKE_SPEED if smoke else 1)]
    igslam(*synth, "--frames", str(frames), *path, *(["--set", *cam] if cam else []))
    extra = ["--set", *SMOKE_RUN] if smoke else []
    t0 = time.perf_counter()
    igslam("run", "--data", str(data), "--out", str(out), "--no-progress", *extra)
    wall = time.perf_counter() - t0
    m = json.loads((out / "metrics.json").read_text())
    sec = m["seconds"]
    steady = (m["num_frames"] - 1) / max(sec["track_map"] - sec["first_step"], 1e-9)
    finish = {k: sec.get(k) for k in ("global_ba", "map_remaining", "filler", "post_processing")}
    size = "64x32" if smoke else "640x320"
    note = (
        f"{m['num_keyframes']} keyframes, {m['num_gaussians']} Gaussians, PSNR "
        f"{m['psnr'] if m['psnr'] is None else round(m['psnr'], 2)} dB; first step "
        f"{sec['first_step']:.0f} s, finish "
        + ", ".join(f"{k} {v:.1f} s" for k, v in finish.items() if v is not None)
        + f", evaluation {sec['evaluation']:.1f} s, wall {wall:.0f} s"
    )
    row = _row(
        "run",
        f"igslam run, replica.yaml, {m['num_frames']} frames {size}",
        f"{m['fps']:.2f} fps ({steady:.2f} after the first step)",
        note=note,
    )
    return [row], out


def equal_rows(run: Path, every: int = 10) -> list[dict]:
    """Both backends on the run's map from the ground-truth poses of every 10th frame."""
    cfg = load_config(run / "config.yaml")
    dataset = open_dataset(cfg)
    cfg = resolve_camera(cfg, dataset)
    g = gaussians_from_ply(run / "map.ply")
    w, h = cfg.camera.W_out, cfg.camera.H_out
    kw = dict(width=w, height=h, near=cfg.mapping.near, tile=cfg.mapping.tile)
    backends = {"pallas": dict(backend="pallas"), "reference": dict(k_tile=EXACT_K_TILE)}

    def loss(params, viewmat, intr, gt, be):
        buf = dataclasses.replace(g, means=params[0], colors=params[1])
        out = render(buf, viewmat, intr, **kw, **backends[be])
        return jnp.mean((out.colors - gt) ** 2), out

    grad = {
        be: jax.jit(
            jax.value_and_grad(lambda p, v, k, t, be=be: loss(p, v, k, t, be), has_aux=True)
        )
        for be in backends
    }
    worst = dict(color=0.0, grad=0.0, psnr=onp.inf, overflow_ref=0, overflow_pal=0)
    views = range(0, len(dataset), every)
    for i in views:
        frame = dataset[i]
        viewmat = jnp.asarray(onp.linalg.inv(dataset.gt_poses[i]), jnp.float32)
        intr = jnp.asarray(frame.intrinsics, jnp.float32)
        gt = jnp.asarray(frame.image, jnp.float32)
        params = (g.means, g.colors)
        (_, out_p), g_p = grad["pallas"](params, viewmat, intr, gt)
        (_, out_r), g_r = grad["reference"](params, viewmat, intr, gt)
        diff = float(jnp.max(jnp.abs(out_p.colors - out_r.colors)))
        mse = float(jnp.mean((jnp.clip(out_p.colors, 0, 1) - jnp.clip(out_r.colors, 0, 1)) ** 2))
        rel = max(
            float(jnp.linalg.norm(a - b) / jnp.maximum(jnp.linalg.norm(b), 1e-30))
            for a, b in zip(g_p, g_r, strict=True)
        )
        worst.update(
            color=max(worst["color"], diff),
            grad=max(worst["grad"], rel),
            psnr=min(worst["psnr"], 10 * onp.log10(1.0 / max(mse, 1e-30))),
            overflow_ref=max(worst["overflow_ref"], int(out_r.overflow)),
            overflow_pal=max(worst["overflow_pal"], int(out_p.overflow)),
        )
    ok = worst["color"] <= 1e-3 and worst["grad"] <= 1e-2 and bool(g.valid.any())
    row = _row(
        "equal",
        f"the run's map ({int(g.valid.sum())} Gaussians), {len(views)} views {w}x{h}",
        f"max abs colour diff {worst['color']:.2e}, PSNR vs reference {worst['psnr']:.1f} dB",
        f"K_TILE {EXACT_K_TILE}, overflow {worst['overflow_ref']} blocks",
        f"{'PASS' if ok else 'FAIL'} (colour <= 1e-3, gradients <= 1e-2): gradient rel. L2 "
        f"diff {worst['grad']:.2e}; pallas overflow {worst['overflow_pal']} tiles",
    )
    return [row]


def memory_row() -> dict:
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    return _row(
        "memory",
        "the whole check",
        "n/a (no device statistics)" if peak is None else f"{peak / 2**30:.2f} GiB",
        note=f"device peak bytes in use; process peak RSS {rss:.2f} GiB",
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="experiments/results", help="folder for the table")
    parser.add_argument("--frames", type=int, default=150, help="frames of the igslam run")
    parser.add_argument("--runs", type=int, default=5, help="timed calls per render figure")
    parser.add_argument("--smoke", action="store_true", help="tiny sizes (CPU: a few minutes)")
    args = parser.parse_args()
    device = jax.devices()[0]
    title = (
        f"GPU check on {device.platform} ({device.device_kind}), jax {jax.__version__}"
        f"{', smoke sizes' if args.smoke else ''}"
    )
    print(title, flush=True)
    t0 = time.perf_counter()
    rows = render_rows(SMOKE_SIZES if args.smoke else FULL_SIZES, 2 if args.smoke else args.runs)
    with tempfile.TemporaryDirectory() as tmp:
        frames = SMOKE_FRAMES if args.smoke else args.frames
        run, run_dir = run_rows(Path(tmp), frames, args.smoke)
        rows += run + equal_rows(run_dir)
    rows.append(memory_row())
    elapsed = time.perf_counter() - t0
    stem = "gpu_check_smoke" if args.smoke else "gpu_check"
    record = dict(device=str(device.device_kind), platform=device.platform, rows=rows)
    publish(args.out, stem, f"{title}; {elapsed / 60:.1f} min", rows, COLUMNS, record)


if __name__ == "__main__":
    main()
