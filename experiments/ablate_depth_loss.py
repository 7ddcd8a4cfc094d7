"""Depth-loss ablation (paper's depth-supervision table): covariance-weighted vs no vs raw
(unweighted) depth loss, mapping the synthetic scene from ground-truth poses and NOISY depth.

The keyframe depths get noise of standard deviation S z^2 (`--depth-noise`, inverse-depth
noise as a flow/stereo depth) with the matching variance as Sigma_d (igslam map's model):

* weighted: the depth term weighted by the covariance (`mapping.depth_weight`, code 1/sigma);
* raw: the same depth term unweighted (`depth_weight=none`);
* none: no depth term (alpha = 1, colour only).

Each variant is a separate mapping run with the same PRNG key; the table gives PSNR and depth
L1 on every-5th non-keyframe frames, before and after post-processing, and a bar plot.

    python experiments/ablate_depth_loss.py [--frames 60 --kf-every 4 --post-iters 500
        --depth-noise 0.02] [--set mapping.window_size=3 ...] [--out DIR]
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import jax

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _mapping_ablation import (  # noqa: E402
    BEFORE_AFTER,
    ablation_parser,
    before_after_bars,
    load_keyframes,
    with_post_iters,
)
from _report import publish  # noqa: E402

from igslam_jax.config import load_config  # noqa: E402
from igslam_jax.evaluation import evaluate_map  # noqa: E402
from igslam_jax.mapping.sequence import map_sequence  # noqa: E402

COLUMNS = [
    ("depth loss", "variant", ""),
    *BEFORE_AFTER,
    ("#Gaussians", "num_gaussians", ""),
    ("wall s", "wall_s", ".0f"),
]


def main() -> None:
    ap = ablation_parser(__doc__)
    ap.add_argument("--post-iters", type=int, default=-1, help="-1 = mapping.post_process_iters")
    ap.add_argument("--depth-noise", type=float, default=0.02, help="S in std = S z^2 (1/m)")
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()

    cfg = with_post_iters(load_config(args.config, args.set), args.post_iters)
    kfs, ev, n, kf_idx = load_keyframes(cfg, args.frames, args.kf_every, args.depth_noise)
    weighted = cfg.mapping.depth_weight if cfg.mapping.depth_weight != "none" else "inv_std"
    variants = {
        f"weighted ({weighted})": (weighted, {}),
        "raw (unweighted)": ("none", {}),
        "none (colour only)": ("none", {"alpha": 1.0}),
    }
    rows = []
    for name, (dw, hy) in variants.items():
        mcfg = dataclasses.replace(cfg.mapping, depth_weight=dw)
        t0 = time.time()
        mapped, post = map_sequence(
            mcfg, cfg.hyper.to_hyper(**hy), kfs, jax.random.PRNGKey(cfg.run.seed),
            post_processing=True,
        )  # fmt: skip
        jax.block_until_ready(post)
        wall = time.time() - t0
        before, after = (
            evaluate_map(mapped.gaussians, *ev, mcfg),
            evaluate_map(post.gaussians, *ev, mcfg),
        )
        rows.append({"variant": name, "before": before, "after": after, "wall_s": wall,
                     "num_gaussians": int(post.gaussians.valid.sum())})  # fmt: skip
        print(name, before, after, f"{wall:.0f} s", flush=True)

    m = cfg.mapping
    title = (
        f"Depth-loss ablation: synthetic seed {cfg.data.synthetic.seed}, {n} frames, "
        f"{len(kf_idx)} keyframes (every {args.kf_every}), {ev[0].shape[0]} eval frames, depth "
        f"noise std {args.depth_noise} z^2, window {m.window_size}, {m.iters_per_level} it/level, "
        f"post {m.post_process_iters} it, {jax.devices()[0].platform}"
    )
    report(Path(args.out), title, rows)


def report(out: Path, title: str, rows: list[dict]) -> None:
    """Print and write the table, the JSON record and the bar plot."""
    publish(out, "ablate_depth_loss", title, rows, COLUMNS, rows)
    labels = [r["variant"].split(" ")[0] for r in rows]
    before_after_bars(rows, labels, out / "ablate_depth_loss.png")


if __name__ == "__main__":
    main()
