"""Decay ablation (paper's learning-rate table): four position-lr schedules in ONE vmapped run.

Schedules (x6 spatial_lr_scale as the official code): constant 1.6e-6, constant 5e-5, constant
1.6e-4, and 1.6e-4 -> 1.6e-6 decaying over tau. All map the same keyframes of the synthetic scene
(GT poses + GT depth, a keyframe every --kf-every frames) with the same PRNG key; the table gives
PSNR and depth L1 on every-5th non-keyframe frame, before and after post-processing, and a bar
plot of both.

    python experiments/ablate_decay.py [--frames 60 --kf-every 4 --post-iters 500] \
        [--schedules const_1.6e-6,decay] [--set mapping.window_size=3 ...] [--out DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import jax
import numpy as onp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablate_depth_loss import before_after_bars  # noqa: E402

from igslam_jax.config import load_config, stack_hypers  # noqa: E402
from igslam_jax.data.synthetic import SyntheticDataset  # noqa: E402
from igslam_jax.eval.protocol import eval_frame_indices  # noqa: E402
from igslam_jax.evaluation import evaluate_map  # noqa: E402
from igslam_jax.mapping.sequence import keyframe_data, map_sequence_batched  # noqa: E402

SPATIAL = 6.0
SCHEDULES = {
    "const_1.6e-6": (1.6e-6, 1.6e-6),
    "const_5e-5": (5e-5, 5e-5),
    "const_1.6e-4": (1.6e-4, 1.6e-4),
    "decay_1.6e-4_to_1.6e-6": (1.6e-4, 1.6e-6),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], help="config override key=value")
    ap.add_argument("--frames", type=int, default=0, help="use the first N frames (0 = all)")
    ap.add_argument("--kf-every", type=int, default=4)
    ap.add_argument("--post-iters", type=int, default=-1, help="-1 = mapping.post_process_iters")
    ap.add_argument("--schedules", default=",".join(SCHEDULES))
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()

    cache = os.environ.get("IGSLAM_JAX_CACHE", os.path.expanduser("~/.cache/igslam_jax/xla"))
    jax.config.update("jax_compilation_cache_dir", cache)
    cfg = load_config(args.config, args.set)
    if args.post_iters >= 0:
        cfg = dataclasses.replace(
            cfg, mapping=dataclasses.replace(cfg.mapping, post_process_iters=args.post_iters)
        )
    ds = SyntheticDataset(cfg)
    n = len(ds) if args.frames <= 0 else min(args.frames, len(ds))
    frames = [ds[i] for i in range(n)]
    kf_idx = list(range(0, n, args.kf_every))
    ev_idx = eval_frame_indices(n, kf_idx, every=cfg.eval.every)
    if not ev_idx:
        raise SystemExit("no evaluation frame: choose --kf-every that is not a divisor of 5")
    w2c = onp.stack([onp.linalg.inv(f.gt_pose) for f in frames]).astype(onp.float32)
    imgs = onp.stack([f.image for f in frames]).astype(onp.float32)
    deps = onp.stack([f.gt_depth for f in frames]).astype(onp.float32)
    intr = frames[0].intrinsics.astype(onp.float32)
    kfs = keyframe_data(imgs[kf_idx], deps[kf_idx], w2c[kf_idx], intr)

    names = args.schedules.split(",")
    hypers = stack_hypers(
        [
            cfg.hyper.to_hyper(
                lr_means_init=SCHEDULES[k][0] * SPATIAL, lr_means_final=SCHEDULES[k][1] * SPATIAL
            )
            for k in names
        ]
    )
    t0 = time.time()

    def log(slot, m):
        print(
            f"keyframe {slot}: {time.time() - t0:.0f} s, Gaussians {m['num_gaussians']}", flush=True
        )

    mapped, post = map_sequence_batched(
        cfg.mapping, hypers, kfs, jax.random.PRNGKey(cfg.run.seed), on_cycle=log
    )
    jax.block_until_ready(post)
    wall = time.time() - t0

    rows = []
    for b, name in enumerate(names):
        pick = lambda s, b=b: jax.tree_util.tree_map(lambda x: x[b], s)  # noqa: E731
        ev = (imgs[ev_idx], deps[ev_idx], w2c[ev_idx], intr, cfg.mapping)
        before, after = (
            evaluate_map(pick(mapped).gaussians, *ev),
            evaluate_map(pick(post).gaussians, *ev),
        )
        ng = int(pick(post).gaussians.valid.sum())
        rows.append({"schedule": name, "before": before, "after": after, "num_gaussians": ng})

    m = cfg.mapping
    lines = [
        f"Decay ablation: synthetic seed {cfg.data.synthetic.seed}, {n} frames, "
        f"{len(kf_idx)} keyframes (every {args.kf_every}), {len(ev_idx)} eval frames, "
        f"window {m.window_size}, {m.iters_per_level} it/level, post {m.post_process_iters} it, "
        f"{len(names)} schedules in one vmapped run: {wall:.0f} s on {jax.devices()[0].platform}",
        "",
        "| position lr (x6) | PSNR no post | depth L1 cm no post | PSNR post | depth L1 cm post "
        "| #Gaussians |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, p = r["before"], r["after"]
        lines.append(
            f"| {r['schedule']} | {a['psnr']:.2f} | {a['depth_l1_cm']:.3f} | {p['psnr']:.2f} "
            f"| {p['depth_l1_cm']:.3f} | {r['num_gaussians']} |"
        )
    table = "\n".join(lines)
    print(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablate_decay.md").write_text(table + "\n")
    (out / "ablate_decay.json").write_text(json.dumps({"rows": rows, "wall_s": wall}, indent=2))
    labels = [r["schedule"].replace("_to_", "\n→ ") for r in rows]
    before_after_bars(rows, labels, out / "ablate_decay.png")


if __name__ == "__main__":
    main()
