"""Measure design options of the weight-free matcher on the built-in synthetic scene.

Ground truth: each grid pixel (u, v) of frame i sits at full-resolution (8u, 8v), an integer pixel
centre, so its exact z-depth is the rendered depth there; unprojecting it, moving it by the
ground-truth poses and projecting it into frame j gives the true correspondence. It counts as
co-visible when it lands inside j and j's rendered depth there (nearest of the 2×2 neighbours)
agrees within 2 %.

For each frame gap, edges (i, i + gap) for i = 0, step, 2·step, ... are matched in one batch,
(a) from zero flow (coords1 = the grid) and (b) from ground truth plus a 1-grid-px perturbation
in a random direction. The table gives the end-point error (full-res px) on co-visible points,
the ms per edge batch (jitted, after warm-up, median of `--repeat` runs), the mean weight on
co-visible and not co-visible points, and the Spearman correlation of weight with EPE on
co-visible points. OpenCV DIS (preset MEDIUM, full resolution, gray uint8) is the host-side row.

    python experiments/matcher_options.py                 # 160×120 (grid 20×15)
    python experiments/matcher_options.py --size 512x384  # grid 64×48
"""

from __future__ import annotations

import argparse
import time

import cv2
import jax
import jax.numpy as jnp
import numpy as onp
from scipy.stats import spearmanr

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.tracking.matcher import matcher_features, matcher_update

GRID = 8
# name -> (matcher_features kwargs, matcher_update kwargs)
OPTIONS = {
    "lk r=5, 4 levels (default)": ({}, {}),
    "lk r=3": ({}, dict(radius=3)),
    "lk r=7": ({}, dict(radius=7)),
    "lk 2 iters": ({}, dict(iters=2)),
    "lk 8 iters": ({}, dict(iters=8)),
    "lk 2 levels": (dict(levels=2), {}),
    "lk 3 levels": (dict(levels=3), {}),
    "lk + search (3 lvl, keep better)": (dict(search_levels=3), dict(search=True)),
    "lk + fwd-bwd": ({}, dict(forward_backward=True)),
}


def gt_correspondences(fi, fj) -> tuple[onp.ndarray, onp.ndarray, onp.ndarray]:
    """True full-res targets (h, w, 2), co-visible and in-view masks (h, w) of grid pixels, i → j."""
    hgt, wid = fi.gt_depth.shape
    fx, fy, cx, cy = fi.intrinsics
    v, u = onp.mgrid[0:hgt:GRID, 0:wid:GRID].astype(onp.float64)
    z = fi.gt_depth[0:hgt:GRID, 0:wid:GRID].astype(onp.float64)
    pts = onp.stack([(u - cx) / fx * z, (v - cy) / fy * z, z, onp.ones_like(z)], -1)
    rel = onp.linalg.inv(fj.gt_pose) @ fi.gt_pose  # camera i -> camera j
    q = pts @ rel.T
    zj = q[..., 2]
    x, y = fx * q[..., 0] / zj + cx, fy * q[..., 1] / zj + cy
    in_view = (zj > 0.1) & (x >= 0) & (x <= wid - 1) & (y >= 0) & (y <= hgt - 1)
    x0 = onp.clip(onp.floor(x), 0, wid - 2).astype(int)
    y0 = onp.clip(onp.floor(y), 0, hgt - 2).astype(int)
    rel_err = onp.full(z.shape, onp.inf)
    for dy in (0, 1):
        for dx in (0, 1):
            d = fj.gt_depth[y0 + dy, x0 + dx]
            rel_err = onp.minimum(rel_err, onp.abs(d - zj) / onp.maximum(zj, 1e-6))
    return onp.stack([x, y], -1), in_view & (rel_err < 0.02), in_view


def _stats(err: onp.ndarray) -> str:
    return f"{onp.median(err):5.2f} / {err.mean():5.2f} / {onp.percentile(err, 90):5.2f}"


def _mean(x: onp.ndarray) -> float:
    return float(x.mean()) if x.size else float("nan")


def _dis(fi, fj) -> onp.ndarray:
    """OpenCV DIS flow at the grid pixels, as full-res targets (h, w, 2)."""
    gray = [
        cv2.cvtColor((f.image * 255).round().astype(onp.uint8), cv2.COLOR_RGB2GRAY)
        for f in (fi, fj)
    ]
    flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM).calc(*gray, None)
    g = flow[::GRID, ::GRID]
    v, u = onp.mgrid[0 : gray[0].shape[0] : GRID, 0 : gray[0].shape[1] : GRID]
    return onp.stack([u + g[..., 0], v + g[..., 1]], -1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="160x120", help="WxH working resolution")
    ap.add_argument("--gaps", default="1,3,5,8,16,32")
    ap.add_argument("--step", type=int, default=12, help="frames between edge sources")
    ap.add_argument("--frames", type=int, default=100, help="frames of the scene used")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--options", default="", help="comma-separated substrings of option names")
    args = ap.parse_args()

    wid, hgt = (int(s) for s in args.size.split("x"))
    f = 0.75 * wid
    cfg = load_config(
        None,
        [
            f"camera.W={wid}",
            f"camera.H={hgt}",
            f"camera.W_out={wid}",
            f"camera.H_out={hgt}",
            f"camera.fx={f}",
            f"camera.fy={f}",
            f"camera.cx={(wid - 1) / 2}",
            f"camera.cy={(hgt - 1) / 2}",
            f"data.synthetic.num_frames={args.frames}",
        ],
    )
    ds = SyntheticDataset(cfg)
    gaps = [int(g) for g in args.gaps.split(",")]
    wanted = [s.strip() for s in args.options.split(",") if s.strip()]
    options = {k: v for k, v in OPTIONS.items() if not wanted or any(s in k for s in wanted)}
    rng = onp.random.default_rng(0)
    h, w = hgt // GRID, wid // GRID
    grid = onp.stack(onp.meshgrid(onp.arange(w), onp.arange(h)), -1).astype(onp.float32)

    frames = {}

    def frame(k):
        if k not in frames:
            frames[k] = ds[k]
        return frames[k]

    feat_fns = {}

    def features(ks, fkw):
        key = tuple(sorted(fkw.items()))
        if key not in feat_fns:
            feat_fns[key] = jax.jit(lambda im: matcher_features(im, **fkw))
        fn = feat_fns[key]
        return jax.tree.map(lambda *a: jnp.stack(a), *(fn(jnp.asarray(frame(k).image)) for k in ks))

    print(
        "w-EPE: weight-averaged EPE of (a); w cov / occ / out: mean weight of (a) on co-visible, "
        "occluded (in view, depth disagrees) and out-of-view points"
    )
    print(
        f"synthetic seed {cfg.data.synthetic.seed}, {wid}x{hgt}, grid {w}x{h}; EPE full-res px "
        "median / mean / p90 on co-visible points; w = mean weight; rho = Spearman(w, EPE)"
    )
    header = (
        f"{'option':32s} {'gap':>3s} {'E':>3s} {'flow':>5s} | {'(a) zero-flow start':21s} "
        f"{'w-EPE':>5s} | {'(b) GT + 1 grid px':21s} | {'ms':>7s} | {'w cov':>5s} {'w occ':>5s} "
        f"{'w out':>5s} {'rho':>5s}"
    )
    print(header)
    print("-" * len(header))
    for gap in gaps:
        pairs = [(i, i + gap) for i in range(0, len(ds) - gap, args.step)]
        gts, covis, views = zip(
            *(gt_correspondences(frame(i), frame(j)) for i, j in pairs), strict=True
        )
        gt, covis, views = onp.stack(gts), onp.stack(covis), onp.stack(views)
        occl = views & ~covis
        e = len(pairs)
        valid = jnp.ones((e,), bool)
        zero = jnp.broadcast_to(grid, (e, h, w, 2))
        ang = rng.uniform(0, 2 * onp.pi, (e, h, w))
        noise = onp.stack([onp.cos(ang), onp.sin(ang)], -1)
        near = jnp.asarray(onp.where(covis[..., None], gt / GRID, grid) + noise, jnp.float32)
        mag = onp.linalg.norm(gt - GRID * grid, axis=-1)[covis].mean()
        for name, (fkw, kw) in options.items():
            fi = features([i for i, _ in pairs], fkw)
            fj = features([j for _, j in pairs], fkw)
            fn = jax.jit(lambda a, b, c, v, kw=kw: matcher_update(a, b, c, v, **kw))
            row = []
            for start in (zero, near):
                delta, weight = jax.block_until_ready(fn(fi, fj, start, valid))
                err = onp.linalg.norm(GRID * onp.asarray(start + delta) - gt, axis=-1)
                row.append((err, onp.asarray(weight)[..., 0]))
            ms = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                jax.block_until_ready(fn(fi, fj, zero, valid))
                ms.append(1e3 * (time.perf_counter() - t0))
            err_a, wt_a = row[0]
            rho = spearmanr(wt_a[covis], err_a[covis]).statistic
            wmean = (wt_a * err_a)[covis].sum() / max(wt_a[covis].sum(), 1e-9)
            print(
                f"{name:32s} {gap:3d} {e:3d} {mag:5.1f} | {_stats(err_a[covis]):21s} "
                f"{wmean:5.2f} | {_stats(row[1][0][covis]):21s} | {onp.median(ms):7.1f} | "
                f"{wt_a[covis].mean():5.3f} {_mean(wt_a[occl]):5.3f} {_mean(wt_a[~views]):5.3f} "
                f"{rho:5.2f}"
            )
        t0 = time.perf_counter()
        dis = onp.stack([_dis(frame(i), frame(j)) for i, j in pairs])
        ms = 1e3 * (time.perf_counter() - t0)
        err = onp.linalg.norm(dis - gt, axis=-1)
        print(
            f"{'OpenCV DIS medium (host)':32s} {gap:3d} {e:3d} {mag:5.1f} | "
            f"{_stats(err[covis]):21s} {'':5s} | {'(same as a)':21s} | {ms:7.1f} |"
        )


if __name__ == "__main__":
    main()
