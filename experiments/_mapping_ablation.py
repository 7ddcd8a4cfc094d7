"""What the mapping ablations share: the synthetic frames and keyframes they map, the
before / after post-processing columns of their tables and the bar plot of both.

ap = ablation_parser(__doc__)            # --config --set --frames --kf-every
frames = synthetic_frames(cfg, 60, 4)     # GT poses and depth, keyframe / eval indices
kfs, ev, n, kf_idx = load_keyframes(cfg, 60, 4, depth_noise=0.02)
COLUMNS = [("variant", "variant", ""), *BEFORE_AFTER]
before_after_bars(rows, labels, out / "ablate_x.png")
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as onp  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import Column, save_figure  # noqa: E402

from igslam_jax.commands.map import noisy_depth  # noqa: E402
from igslam_jax.config import SlamConfig  # noqa: E402
from igslam_jax.data.synthetic import SyntheticDataset  # noqa: E402
from igslam_jax.eval.protocol import eval_frame_indices  # noqa: E402
from igslam_jax.mapping.sequence import keyframe_data  # noqa: E402


@dataclasses.dataclass(frozen=True)
class SyntheticFrames:
    """The first n frames of the synthetic scene as float32 arrays, with the keyframe and
    evaluation indices.

    Shapes: imgs (n, H, W, 3), deps (n, H, W) GT depth, w2c (n, 4, 4) GT world-to-camera,
    intr (4,) fx, fy, cx, cy.
    """

    imgs: onp.ndarray
    deps: onp.ndarray
    w2c: onp.ndarray
    intr: onp.ndarray
    kf_idx: list[int]  # every kf_every-th frame
    ev_idx: list[int]  # the evaluation protocol's non-keyframe frames

    @property
    def n(self) -> int:
        return len(self.imgs)

    def eval_arrays(self) -> tuple[onp.ndarray, onp.ndarray, onp.ndarray, onp.ndarray]:
        """(imgs, deps, w2c, intr) of the evaluation frames (`evaluate_map`'s arguments)."""
        ev = self.ev_idx
        return self.imgs[ev], self.deps[ev], self.w2c[ev], self.intr


def ablation_parser(doc: str) -> argparse.ArgumentParser:
    """The arguments every ablation takes: --config, --set, --frames, --kf-every."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--config", default=None)
    # the scene's own rig unless --set data.synthetic.trajectory=... (measured on it)
    ap.add_argument(
        "--set",
        action="append",
        default=["data.synthetic.trajectory="],
        help="config override key=value",
    )
    ap.add_argument("--frames", type=int, default=0, help="use the first N frames (0 = all)")
    ap.add_argument("--kf-every", type=int, default=4)
    return ap


def with_post_iters(cfg: SlamConfig, iters: int) -> SlamConfig:
    """`cfg` with mapping.post_process_iters = iters; unchanged for iters < 0."""
    if iters < 0:
        return cfg
    return dataclasses.replace(
        cfg, mapping=dataclasses.replace(cfg.mapping, post_process_iters=iters)
    )


def synthetic_frames(cfg: SlamConfig, frames: int, kf_every: int) -> SyntheticFrames:
    """The first `frames` frames (0 = all) of the synthetic scene, a keyframe every kf_every."""
    ds = SyntheticDataset(cfg)
    n = len(ds) if frames <= 0 else min(frames, len(ds))
    fr = [ds[i] for i in range(n)]
    kf_idx = list(range(0, n, kf_every))
    return SyntheticFrames(
        imgs=onp.stack([f.image for f in fr]).astype(onp.float32),
        deps=onp.stack([f.gt_depth for f in fr]).astype(onp.float32),
        w2c=onp.stack([onp.linalg.inv(f.gt_pose) for f in fr]).astype(onp.float32),
        intr=fr[0].intrinsics.astype(onp.float32),
        kf_idx=kf_idx,
        ev_idx=eval_frame_indices(n, kf_idx, every=cfg.eval.every),
    )


def load_keyframes(cfg, frames: int, kf_every: int, depth_noise: float, seed: int = 0):
    """Synthetic frames -> (KeyframeData, eval arrays (imgs, deps, w2c, intr), n, kf_idx)."""
    fr = synthetic_frames(cfg, frames, kf_every)
    rng = onp.random.default_rng(seed)
    noisy = [noisy_depth(fr.deps[i], depth_noise, rng) for i in fr.kf_idx]
    kfs = keyframe_data(
        fr.imgs[fr.kf_idx], onp.stack([d for d, _ in noisy]), fr.w2c[fr.kf_idx], fr.intr,
        variances=onp.stack([v for _, v in noisy]),
    )  # fmt: skip
    return kfs, fr.eval_arrays(), fr.n, fr.kf_idx


def _metric(key: str, fmt: str):
    return lambda m: format(m[key], fmt)


BEFORE_AFTER: list[Column] = [  # rows hold `evaluate_map` dicts under "before" and "after"
    ("PSNR no post", "before", _metric("psnr", ".2f")),
    ("depth L1 cm no post", "before", _metric("depth_l1_cm", ".3f")),
    ("PSNR post", "after", _metric("psnr", ".2f")),
    ("depth L1 cm post", "after", _metric("depth_l1_cm", ".3f")),
]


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
    save_figure(fig, path)
