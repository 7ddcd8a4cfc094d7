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

import argparse
import dataclasses
import json
import time
from pathlib import Path

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as onp  # noqa: E402

from igslam_jax.commands.map import noisy_depth  # noqa: E402
from igslam_jax.config import load_config  # noqa: E402
from igslam_jax.data.synthetic import SyntheticDataset  # noqa: E402
from igslam_jax.eval.protocol import eval_frame_indices  # noqa: E402
from igslam_jax.evaluation import evaluate_map  # noqa: E402
from igslam_jax.mapping.sequence import keyframe_data, map_sequence  # noqa: E402


def before_after_bars(rows: list[dict], labels: list[str], path: Path) -> None:
    """Bar plot of PSNR and depth L1 per row (`before` / `after` post-processing dicts)."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    x = onp.arange(len(rows))
    for ax, key, label in (
        (axes[0], "psnr", "PSNR [dB]"),
        (axes[1], "depth_l1_cm", "depth L1 [cm]"),
    ):
        ax.bar(x - 0.2, [r["before"][key] for r in rows], 0.4, label="no post")
        ax.bar(x + 0.2, [r["after"][key] for r in rows], 0.4, label="post")
        ax.set_xticks(x, labels)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def load_keyframes(cfg, frames: int, kf_every: int, depth_noise: float, seed: int = 0):
    """Synthetic frames -> (KeyframeData, eval arrays (imgs, deps, w2c, intr), n, kf_idx)."""
    ds = SyntheticDataset(cfg)
    n = len(ds) if frames <= 0 else min(frames, len(ds))
    fr = [ds[i] for i in range(n)]
    kf_idx = list(range(0, n, kf_every))
    ev = eval_frame_indices(n, kf_idx, every=cfg.eval.every)
    w2c = onp.stack([onp.linalg.inv(f.gt_pose) for f in fr]).astype(onp.float32)
    imgs = onp.stack([f.image for f in fr]).astype(onp.float32)
    deps = onp.stack([f.gt_depth for f in fr]).astype(onp.float32)
    intr = fr[0].intrinsics.astype(onp.float32)
    rng = onp.random.default_rng(seed)
    noisy = [noisy_depth(deps[i], depth_noise, rng) for i in kf_idx]
    kfs = keyframe_data(
        imgs[kf_idx], onp.stack([d for d, _ in noisy]), w2c[kf_idx], intr,
        variances=onp.stack([v for _, v in noisy]),
    )  # fmt: skip
    return kfs, (imgs[ev], deps[ev], w2c[ev], intr), n, kf_idx


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], help="config override key=value")
    ap.add_argument("--frames", type=int, default=0, help="use the first N frames (0 = all)")
    ap.add_argument("--kf-every", type=int, default=4)
    ap.add_argument("--post-iters", type=int, default=-1, help="-1 = mapping.post_process_iters")
    ap.add_argument("--depth-noise", type=float, default=0.02, help="S in std = S z^2 (1/m)")
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()

    cfg = load_config(args.config, args.set)
    if args.post_iters >= 0:
        cfg = dataclasses.replace(
            cfg, mapping=dataclasses.replace(cfg.mapping, post_process_iters=args.post_iters)
        )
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
    lines = [
        f"Depth-loss ablation: synthetic seed {cfg.data.synthetic.seed}, {n} frames, "
        f"{len(kf_idx)} keyframes (every {args.kf_every}), {ev[0].shape[0]} eval frames, depth "
        f"noise std {args.depth_noise} z^2, window {m.window_size}, {m.iters_per_level} it/level, "
        f"post {m.post_process_iters} it, {jax.devices()[0].platform}",
        "",
        "| depth loss | PSNR no post | depth L1 cm no post | PSNR post | depth L1 cm post "
        "| #Gaussians | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        a, p = r["before"], r["after"]
        lines.append(
            f"| {r['variant']} | {a['psnr']:.2f} | {a['depth_l1_cm']:.3f} | {p['psnr']:.2f} "
            f"| {p['depth_l1_cm']:.3f} | {r['num_gaussians']} | {r['wall_s']:.0f} |"
        )
    table = "\n".join(lines)
    print(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablate_depth_loss.md").write_text(table + "\n")
    (out / "ablate_depth_loss.json").write_text(json.dumps(rows, indent=2))
    before_after_bars(
        rows, [r["variant"].split(" ")[0] for r in rows], out / "ablate_depth_loss.png"
    )


if __name__ == "__main__":
    main()
