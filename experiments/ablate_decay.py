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

import os
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _mapping_ablation import (  # noqa: E402
    BEFORE_AFTER,
    ablation_parser,
    before_after_bars,
    synthetic_frames,
    with_post_iters,
)
from _report import publish  # noqa: E402

from igslam_jax.config import load_config, stack_hypers  # noqa: E402
from igslam_jax.evaluation import evaluate_map  # noqa: E402
from igslam_jax.mapping.sequence import keyframe_data, map_sequence_batched  # noqa: E402

SPATIAL = 6.0
SCHEDULES = {
    "const_1.6e-6": (1.6e-6, 1.6e-6),
    "const_5e-5": (5e-5, 5e-5),
    "const_1.6e-4": (1.6e-4, 1.6e-4),
    "decay_1.6e-4_to_1.6e-6": (1.6e-4, 1.6e-6),
}
COLUMNS = [
    ("position lr (x6)", "schedule", ""),
    *BEFORE_AFTER,
    ("#Gaussians", "num_gaussians", ""),
]


def main() -> None:
    ap = ablation_parser(__doc__)
    ap.add_argument("--post-iters", type=int, default=-1, help="-1 = mapping.post_process_iters")
    ap.add_argument("--schedules", default=",".join(SCHEDULES))
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()

    cache = os.environ.get("IGSLAM_JAX_CACHE", os.path.expanduser("~/.cache/igslam_jax/xla"))
    jax.config.update("jax_compilation_cache_dir", cache)
    cfg = with_post_iters(load_config(args.config, args.set), args.post_iters)
    fr = synthetic_frames(cfg, args.frames, args.kf_every)
    n, kf_idx, ev_idx = fr.n, fr.kf_idx, fr.ev_idx
    if not ev_idx:
        raise SystemExit("no evaluation frame: choose --kf-every that is not a divisor of 5")
    kfs = keyframe_data(fr.imgs[kf_idx], fr.deps[kf_idx], fr.w2c[kf_idx], fr.intr)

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
        ev = (*fr.eval_arrays(), cfg.mapping)
        before, after = (
            evaluate_map(pick(mapped).gaussians, *ev),
            evaluate_map(pick(post).gaussians, *ev),
        )
        ng = int(pick(post).gaussians.valid.sum())
        rows.append({"schedule": name, "before": before, "after": after, "num_gaussians": ng})

    m = cfg.mapping
    title = (
        f"Decay ablation: synthetic seed {cfg.data.synthetic.seed}, {n} frames, "
        f"{len(kf_idx)} keyframes (every {args.kf_every}), {len(ev_idx)} eval frames, "
        f"window {m.window_size}, {m.iters_per_level} it/level, post {m.post_process_iters} it, "
        f"{len(names)} schedules in one vmapped run: {wall:.0f} s on {jax.devices()[0].platform}"
    )
    report(Path(args.out), title, rows, wall)


def report(out: Path, title: str, rows: list[dict], wall: float) -> None:
    """Print and write the table, the JSON record and the bar plot."""
    publish(out, "ablate_decay", title, rows, COLUMNS, {"rows": rows, "wall_s": wall})
    labels = [r["schedule"].replace("_to_", "\n→ ") for r in rows]
    before_after_bars(rows, labels, out / "ablate_decay.png")


if __name__ == "__main__":
    main()
