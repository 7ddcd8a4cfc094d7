"""Mapping-cycle time against live Gaussians: capacity buckets vs a buffer of g_max slots.

    python experiments/bench_capacity.py [--live 5000,20000,80000] [--g-max 200000]
                                         [--iters 1] [--window 2] [--runs 3]

One mapping cycle (`mapper.map_keyframe`: insertion at each of the 3 official pyramid levels,
`--iters` iterations per level over `--window` keyframes, no random views, the occlusion pass)
at 320x240 on the built-in synthetic room (ground-truth depth and poses), from a map of N live
Gaussians sampled on the keyframes' visible surfaces (1-2 cm, opacity 0.5, the pixel colours).
Each N runs in three buffers:

- bucket: the capacity bucket `capacity.fit_mapper` gives N (g_start 16384, doubling to g_max);
- fixed: g_max slots from the start (the cost before capacity buckets);
- 16k: the g_max-16384 config (only where N and the cycle's insertions fit).

The cycles of one N alternate between the buffers (ABC ABC ...; the machine is shared and
noisy) and the table gives each buffer's median and the ratios of those medians.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as onp
from _report import publish

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.mapping import gaussians as gs
from igslam_jax.mapping.capacity import bucket, grow_mapper, slots_needed
from igslam_jax.mapping.mapper import init_mapper, map_keyframe
from igslam_jax.mapping.sequence import ground_truth_keyframes

CAMERA = [
    "camera.H=240", "camera.W=320", "camera.fx=240.0", "camera.fy=240.0", "camera.cx=159.5",
    "camera.cy=119.5", "camera.H_out=240", "camera.W_out=320",
]  # fmt: skip
OFFICIAL_MAPPING = [  # base.yaml's insertion and pyramid (the synthetic config tunes them)
    "mapping.pyramid_scales=[0.64,0.8,1.0]", "mapping.thetas=[]", "mapping.init_scale=knn",
    "mapping.init_opacity=0.5", "mapping.insert_mask=all", "mapping.random_views=0",
    "mapping.mask_kernel=32", "mapping.k_tile=256",
]  # fmt: skip
SMALL = 16384
COLUMNS = [
    ("live Gaussians", "live", "d"),
    ("bucket", "bucket", "d"),
    ("cycle, bucket (s)", "t_bucket", ".2f"),
    ("cycle, fixed g_max (s)", "t_fixed", ".2f"),
    (f"cycle, g_max {SMALL} (s)", "t_small", ".2f"),
    ("bucket / fixed", "r_fixed", ".2f"),
    (f"bucket / g_max {SMALL}", "r_small", ".2f"),
]


def live_gaussians(kfs, n: int, seed: int = 0) -> gs.GaussianBuffer:
    """n Gaussians on the keyframes' surfaces: random pixels back-projected with their depth."""
    rng = onp.random.default_rng(seed)
    depths, images = onp.asarray(kfs.depths), onp.asarray(kfs.images)
    viewmats, (fx, fy, cx, cy) = onp.asarray(kfs.viewmats), onp.asarray(kfs.intrinsics)
    k = rng.integers(0, depths.shape[0], n)
    v, u = rng.integers(0, depths.shape[1], n), rng.integers(0, depths.shape[2], n)
    z = depths[k, v, u]
    cam = onp.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], -1)
    rot, t = viewmats[k, :3, :3], viewmats[k, :3, 3]
    means = onp.einsum("nji,nj->ni", rot, cam - t)  # R^T (x - t)
    return gs.GaussianBuffer(
        means=jnp.asarray(means, jnp.float32),
        log_scales=jnp.asarray(onp.log(rng.uniform(0.01, 0.02, (n, 3))), jnp.float32),
        quats=jnp.zeros((n, 4), jnp.float32).at[:, 0].set(1.0),
        logit_opacities=jnp.zeros((n,), jnp.float32),
        colors=jnp.asarray(images[k, v, u], jnp.float32),
        valid=jnp.ones((n,), bool),
        kf_id=jnp.asarray(k, jnp.int32),
    )


def cycle_state(cfg, kfs, g: gs.GaussianBuffer, capacity: int, window: int):
    """A mapper state holding `g` in `capacity` slots, keyframes 0..window-1 in the window."""
    state = init_mapper(
        dataclasses.replace(cfg, g_start=g.capacity), kfs.valid.shape[0], jax.random.PRNGKey(0)
    )
    state = dataclasses.replace(
        state,
        gaussians=g,
        window=jnp.arange(window, dtype=jnp.int32),
        window_valid=jnp.ones((window,), bool),
        mapped=jnp.arange(kfs.valid.shape[0]) < window,
    )
    return grow_mapper(state, capacity)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--live", default="5000,20000,80000")
    ap.add_argument("--g-max", type=int, default=200_000)
    ap.add_argument("--iters", type=int, default=1, help="iterations per pyramid level")
    ap.add_argument("--window", type=int, default=2, help="window keyframes per iteration")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()
    sets = [*CAMERA, *OFFICIAL_MAPPING, f"mapping.g_max={args.g_max}", f"mapping.g_start={SMALL}"]
    sets += [f"mapping.iters_per_level={args.iters}", f"mapping.window_size={args.window}"]
    cfg = load_config(None, sets + ["data.synthetic.num_frames=40"])
    ds = SyntheticDataset(cfg, cache_dir=None)
    frames = [ds[i] for i in range(0, 40, 40 // (args.window + 1))][: args.window + 1]
    kfs = ground_truth_keyframes(frames)
    m = cfg.mapping
    small = dataclasses.replace(m, g_max=SMALL)
    hyper, kf = cfg.hyper.to_hyper(), jnp.int32(args.window)  # the cycle maps the next slot

    @functools.lru_cache
    def compiled(mcfg):
        return jax.jit(functools.partial(map_keyframe, cfg=mcfg))

    rows = []
    h, w = kfs.shape
    for n in (int(x) for x in args.live.split(",")):
        g = live_gaussians(kfs, n)
        cap = bucket(m, slots_needed(m, n, 0, h, w))
        runs = {"bucket": (m, cap), "fixed": (m, m.g_max)}
        if slots_needed(m, n, 0, h, w) <= SMALL:
            runs["small"] = (small, SMALL)
        states = {
            k: cycle_state(c, kfs, g, capacity, args.window) for k, (c, capacity) in runs.items()
        }
        times = {k: [] for k in runs}
        for rep in range(args.runs + 1):  # the first round compiles
            for k, (c, _) in runs.items():
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(c)(states[k], kfs, kf, hyper))
                if rep:
                    times[k].append(time.perf_counter() - t0)
        med = {k: float(onp.median(v)) for k, v in times.items()}
        row = {"live": n, "bucket": cap, "t_bucket": med["bucket"], "t_fixed": med["fixed"]}
        row["r_fixed"] = med["bucket"] / med["fixed"]
        if "small" in med:
            row["t_small"], row["r_small"] = med["small"], med["bucket"] / med["small"]
        row["times"] = times
        rows.append(row)
        print(row, flush=True)
    title = (
        f"Mapping cycle vs live Gaussians at 320x240, g_max {args.g_max} (3 levels x {args.iters} "
        f"iterations x {args.window} views + occlusion pass; medians of {args.runs})"
    )
    record = {"args": vars(args), "devices": str(jax.devices()), "rows": rows}
    publish(Path(args.out), "bench_capacity", title, rows, COLUMNS, record)


if __name__ == "__main__":
    main()
