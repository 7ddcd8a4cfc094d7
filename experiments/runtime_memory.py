"""Runtime and memory of the full pipeline (paper's runtime table): fps, per-stage time, peak
memory and map size for `igslam run`'s pipeline on the synthetic scene.

Runs `slam.init_state` -> `slam_step` per frame -> `finish` -> `evaluate` in this process,
timing the compile (first frame), the steady-state frames (tracking only, keyframe, keyframe
with a mapping cycle, global BA), `finish` per phase and the evaluation; peak RSS from the OS;
map size = valid Gaussians and the PLY bytes. Writes a markdown table and a per-frame time plot.

    python experiments/runtime_memory.py [--config configs/synthetic.yaml] [--set ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import jax
import matplotlib
import numpy as onp

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish, save_figure  # noqa: E402

from igslam_jax import slam  # noqa: E402
from igslam_jax.config import load_config  # noqa: E402
from igslam_jax.data.registry import open_dataset, resolve_camera  # noqa: E402
from igslam_jax.io.ply import write_ply  # noqa: E402
from igslam_jax.io.rundir import peak_rss_mb  # noqa: E402

KINDS = ("tracking only", "keyframe", "keyframe + mapping cycle", "global BA")
COLUMNS = [
    ("quantity", "quantity", ""),
    ("value", "value", lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)),
]


def _kind(out: dict, global_ba: bool) -> str:
    if global_ba:
        return KINDS[3]
    if bool(out["mapped"]):
        return KINDS[2]
    return KINDS[1] if bool(out["is_keyframe"]) else KINDS[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], help="config override key=value")
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()
    cfg = load_config(args.config, args.set)
    ds = open_dataset(cfg)
    cfg = resolve_camera(cfg, ds)
    n = len(ds)
    state = slam.init_state(cfg, cfg.hyper.to_hyper(), ds[0])
    step = slam.make_step()
    times, kinds = [], []
    runs = 0
    t_all = time.perf_counter()
    for i in range(n):
        t0 = time.perf_counter()
        state, out = step(slam.fit_capacity(state), slam.frame_input(ds[i], ds.timestamps[0]))
        out = jax.device_get(out)  # blocks: the frame is done
        times.append(time.perf_counter() - t0)
        ran = int(state.tracker.metrics["global_ba_runs"])
        kinds.append(_kind(out, ran > runs))
        runs = ran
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
    kind = onp.asarray(kinds[1:])
    row = {
        "frames": n,
        "keyframes": len(res.kf_frames),
        "first_frame_s (compile)": times[0],
    }
    for k in KINDS:
        sel = kind == k
        row[f"{k}: frames"] = int(sel.sum())
        row[f"{k}: ms/frame"] = 1e3 * float(onp.mean(steady[sel])) if sel.any() else None
        row[f"{k}: total s"] = float(onp.sum(steady[sel]))
    row.update(
        {
            "loop_s": t_loop,
            "finish_s": t_finish,
            **{f"finish: {k}_s": v for k, v in res.metrics["finish_seconds"].items()},
            "eval_s": t_eval,
            "fps_steady": float(len(steady) / steady.sum()),
            "fps_total": n / (t_loop + t_finish),
            "peak_rss_mb": peak_rss_mb(),
            "num_gaussians": num_g,
            "ply_mb": ply_mb,
            "ate_rmse_m": ev["trajectory"]["ate_rmse_m"],
            "psnr": ev["images"]["psnr"],
        }
    )
    dev = jax.devices()[0]
    title = (
        f"Runtime and memory: {ds.name}, {cfg.camera.W_out}x{cfg.camera.H_out}, "
        f"{dev.platform} ({dev.device_kind}), 1 process"
    )
    report(Path(args.out), title, row, steady, kind)


def report(out: Path, title: str, row: dict, steady: onp.ndarray, kind: onp.ndarray) -> None:
    """Print and write the quantity / value table, the JSON record and the per-frame plot.

    Args:
        steady: (n - 1,) seconds of frames 1.. ; kind: (n - 1,) their `KINDS` entries.
    """
    table = [{"quantity": k, "value": v} for k, v in row.items()]
    publish(out, "runtime_memory", title, table, COLUMNS, row)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    idx = onp.arange(1, len(steady) + 1)
    for k, marker in zip(KINDS, ".osx", strict=True):
        sel = kind == k
        ax.plot(idx[sel], 1e3 * steady[sel], marker, ms=4, label=k)
    ax.set_xlabel("frame")
    ax.set_ylabel("ms per frame")
    ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, out / "runtime_memory.png")


if __name__ == "__main__":
    main()
