"""Post-processing ablation (paper's beta table): 0 / 500 / 1000 / 2000 refinement iterations
on the same mapped synthetic scene (ground-truth poses and depth, optional depth noise).

The map is built once; each beta post-processes a copy of it (`mapping.postprocess`, random
single keyframes, the schedule's last 2000 steps for the position lr) with the same PRNG key.
Writes a markdown table (PSNR, SSIM, depth L1 on every-5th non-keyframe frames, wall time)
and a plot of PSNR and depth L1 against beta.

    python experiments/ablate_postprocess.py [--frames 60 --kf-every 4 --betas 0,500,1000,2000]
        [--depth-noise 0] [--set ...] [--out DIR]
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _mapping_ablation import ablation_parser, load_keyframes  # noqa: E402
from _report import publish, save_figure  # noqa: E402

from igslam_jax.config import load_config  # noqa: E402
from igslam_jax.evaluation import evaluate_map  # noqa: E402
from igslam_jax.mapping.postprocess import postprocess  # noqa: E402
from igslam_jax.mapping.sequence import map_sequence  # noqa: E402

COLUMNS = [
    ("beta (iterations)", "beta", ""),
    ("PSNR", "psnr", ".2f"),
    ("depth L1 cm", "depth_l1_cm", ".3f"),
    ("post-processing s", "wall_s", ".0f"),
]


def main() -> None:
    ap = ablation_parser(__doc__)
    ap.add_argument("--betas", default="0,500,1000,2000")
    ap.add_argument("--depth-noise", type=float, default=0.0)
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()

    cfg = load_config(args.config, args.set)
    kfs, ev, n, kf_idx = load_keyframes(cfg, args.frames, args.kf_every, args.depth_noise)
    hyper = cfg.hyper.to_hyper()
    t0 = time.time()
    mapped, _ = map_sequence(
        cfg.mapping, hyper, kfs, jax.random.PRNGKey(cfg.run.seed), post_processing=False
    )
    jax.block_until_ready(mapped)
    t_map = time.time() - t0
    rows = []
    for beta in [int(b) for b in args.betas.split(",")]:
        t0 = time.time()
        state = mapped
        if beta > 0:
            post = jax.jit(functools.partial(postprocess, cfg=cfg.mapping, iters=beta))
            state = post(jax.tree_util.tree_map(jnp.copy, mapped), kfs, hyper)
            jax.block_until_ready(state)
        wall = time.time() - t0
        r = evaluate_map(state.gaussians, *ev, cfg.mapping)
        rows.append({"beta": beta, **r, "wall_s": wall})
        print(rows[-1], flush=True)

    m = cfg.mapping
    title = (
        f"Post-processing ablation: synthetic seed {cfg.data.synthetic.seed}, {n} frames, "
        f"{len(kf_idx)} keyframes (every {args.kf_every}), {ev[0].shape[0]} eval frames, "
        f"depth noise {args.depth_noise}, window {m.window_size}, {m.iters_per_level} it/level; "
        f"mapping {t_map:.0f} s on {jax.devices()[0].platform}"
    )
    report(Path(args.out), title, rows)


def report(out: Path, title: str, rows: list[dict]) -> None:
    """Print and write the table, the JSON record and the plot against beta."""
    publish(out, "ablate_postprocess", title, rows, COLUMNS, rows)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    b = [r["beta"] for r in rows]
    ax.plot(b, [r["psnr"] for r in rows], "o-", color="tab:blue")
    ax.set_xlabel("post-processing iterations")
    ax.set_ylabel("PSNR [dB]", color="tab:blue")
    ax2 = ax.twinx()
    ax2.plot(b, [r["depth_l1_cm"] for r in rows], "s--", color="tab:red")
    ax2.set_ylabel("depth L1 [cm]", color="tab:red")
    ax.grid(alpha=0.3)
    save_figure(fig, out / "ablate_postprocess.png")


if __name__ == "__main__":
    main()
