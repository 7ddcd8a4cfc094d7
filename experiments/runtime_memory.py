"""Runtime and memory of the full pipeline (paper's runtime table): fps, per-stage time, peak
memory and map size for `igslam run`'s pipeline on the synthetic scene.

Runs `slam.init_state` -> `slam_step` per frame -> `finish` -> `evaluate` in this process,
timing the compile (first frame), the steady-state frames (split into frames with and without a
mapping cycle), `finish` and the evaluation; peak RSS from the OS; map size = valid Gaussians
and the PLY bytes. Writes a markdown table and a per-frame time plot.

    python experiments/runtime_memory.py [--config configs/synthetic.yaml] [--set ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import jax
import matplotlib
import numpy as onp

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from igslam_jax import slam  # noqa: E402
from igslam_jax.config import load_config  # noqa: E402
from igslam_jax.data.registry import open_dataset  # noqa: E402
from igslam_jax.io.ply import write_ply  # noqa: E402
from igslam_jax.io.rundir import peak_rss_mb  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], help="config override key=value")
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    ds = open_dataset(cfg)
    n = len(ds)
    state = slam.init_state(cfg, cfg.hyper.to_hyper(), ds[0])
    step = slam.make_step()
    times, mapped = [], []
    t_all = time.perf_counter()
    for i in range(n):
        t0 = time.perf_counter()
        state, out = step(state, slam.frame_input(ds[i], ds.timestamps[0]))
        mapped.append(bool(out["mapped"]))  # blocks: the frame is done
        times.append(time.perf_counter() - t0)
    t_loop = time.perf_counter() - t_all
    t0 = time.perf_counter()
    res = slam.finish(state, ds)
    jax.block_until_ready(res.mapper)
    t_finish = time.perf_counter() - t0
    t0 = time.perf_counter()
    ev = slam.evaluate(res, ds)
    t_eval = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as d:
        num_g = write_ply(Path(d) / "map.ply", jax.device_get(res.mapper.gaussians))
        ply_mb = (Path(d) / "map.ply").stat().st_size / 2**20
    steady = onp.asarray(times[1:])
    mp = onp.asarray(mapped[1:])
    row = {
        "frames": n,
        "keyframes": len(res.kf_frames),
        "first_frame_s (compile)": times[0],
        "frame_ms_tracking_only": 1e3 * float(onp.mean(steady[~mp])) if (~mp).any() else None,
        "frame_ms_with_mapping": 1e3 * float(onp.mean(steady[mp])) if mp.any() else None,
        "loop_s": t_loop,
        "finish_s": t_finish,
        "eval_s": t_eval,
        "fps_steady": float(len(steady) / steady.sum()),
        "fps_total": n / (t_loop + t_finish),
        "peak_rss_mb": peak_rss_mb(),
        "num_gaussians": num_g,
        "ply_mb": ply_mb,
        "ate_rmse_m": ev["ate_rmse_m"],
        "psnr": ev["psnr"],
    }
    dev = jax.devices()[0]
    lines = [
        f"Runtime and memory: {ds.name}, {cfg.camera.W_out}x{cfg.camera.H_out}, "
        f"{dev.platform} ({dev.device_kind}), 1 process",
        "",
        "| quantity | value |",
        "|---|---|",
    ]
    for k, v in row.items():
        lines.append(
            f"| {k} | {'n/a' if v is None else (f'{v:.3f}' if isinstance(v, float) else v)} |"
        )
    table = "\n".join(lines)
    print(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "runtime_memory.md").write_text(table + "\n")
    (out / "runtime_memory.json").write_text(json.dumps(row, indent=2))
    fig, ax = plt.subplots(figsize=(7, 3.5))
    idx = onp.arange(1, n)
    ax.plot(idx[~mp], 1e3 * steady[~mp], ".", label="tracking only")
    ax.plot(idx[mp], 1e3 * steady[mp], "o", ms=3, label="with a mapping cycle")
    ax.set_xlabel("frame")
    ax.set_ylabel("ms per frame")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "runtime_memory.png", dpi=120)


if __name__ == "__main__":
    main()
