"""Differentiating through the pipeline: two gradients of a final rendering loss, checked
against central finite differences.

1. Decay hyperparameters -> unrolled mapping iterations -> rendering loss. A map of the
   synthetic scene (one mapper cycle on ground-truth keyframes) is refined by `--iters` Adam
   iterations over the keyframe views with the position learning rate of the IG-SLAM decay
   schedule `lr(n) = exp((1 - n/tau) ln lr_i + (n/tau) ln lr_f)`; the loss of the final map is
   differentiated w.r.t. (lr_i, lr_f, tau).
2. Flow targets -> dense BA (Schur Gauss-Newton) -> rendering loss: the BA-refined pose of a
   keyframe renders a fixed Gaussian map, compared with an image rendered at a reference pose;
   the loss is differentiated w.r.t. every flow target (E, h, w, 2) and checked along random
   directions.

The unrolled Adam here uses sqrt(nu + 1e-30): the mapper's own step takes sqrt(nu) with
nu = 0 for Gaussians no view touches, whose derivative is infinite (0 * inf = NaN) when
differentiated.

    python experiments/grad_through_pipeline.py [--x64] [--iters 4] [--out experiments/results]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as onp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402

B1, B2, EPS = 0.9, 0.999, 1e-15
COLUMNS = [
    ("quantity", "quantity", ""),
    ("autodiff", "autodiff", ".6e"),
    ("finite diff", "fd", ".6e"),
    ("rel. error", "rel", ".2e"),
]

TINY = [
    "camera.H=24", "camera.W=32", "camera.fx=24", "camera.fy=24", "camera.cx=15.5",
    "camera.cy=11.5", "camera.H_out=24", "camera.W_out=32", "data.synthetic.trajectory=",
    "data.synthetic.num_frames=12", "data.synthetic.fps=6", "mapping.g_max=600", "mapping.iters_per_level=2",
    "mapping.pyramid_scales=[1.0]", "mapping.k_tile=64", "mapping.mask_kernel=8",
    "mapping.window_size=3",
]  # fmt: skip


def _f(dtype, tree):
    return jax.tree_util.tree_map(
        lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, tree
    )


def decay_problem(dtype=jnp.float32):
    """A small map and its keyframe views. Returns (cfg, gaussians, views, intrinsics, hyper)."""
    from igslam_jax.config import load_config
    from igslam_jax.data.synthetic import SyntheticDataset
    from igslam_jax.mapping.mapper import init_mapper, map_keyframe
    from igslam_jax.mapping.sequence import ground_truth_keyframes

    cfg = load_config(None, TINY)
    ds = SyntheticDataset(cfg, cache_dir=None)
    frames = [ds[i] for i in (0, 4, 8)]
    kfs = ground_truth_keyframes(frames)
    with jax.enable_x64(False):  # the mapper cycle itself runs in float32
        hyper = cfg.hyper.to_hyper()
        state = init_mapper(cfg.mapping, 3, jax.random.PRNGKey(0))
        cycle = jax.jit(lambda s, d, k, h: map_keyframe(s, d, k, h, cfg=cfg.mapping)[0])
        for k in range(3):
            state = cycle(state, kfs, jnp.int32(k), hyper)
    views = (kfs.viewmats, kfs.images, kfs.depths)
    return cfg, _f(dtype, state.gaussians), _f(dtype, views), _f(dtype, kfs.intrinsics), hyper


def _views_loss(g, views, intr, alpha, cfg):
    from igslam_jax.mapping.losses import mapping_loss
    from igslam_jax.mapping.render import render

    m = cfg.mapping
    h, w = views[1].shape[1:3]
    total = 0.0
    for vm, img, dep in zip(*views, strict=True):
        out = render(g, vm, intr, width=w, height=h, near=m.near, k_tile=m.k_tile, tile=m.tile)
        total = total + mapping_loss(
            out.colors, out.depths, img, dep, jnp.ones_like(dep), alpha,
            depth_weight=m.depth_weight, rgb_threshold=m.rgb_boundary_threshold,
        )  # fmt: skip
    return total


def decay_loss(x, g0, views, intr, hyper, cfg, iters: int, step0: int = 0):
    """Final rendering loss after `iters` unrolled Adam iterations; x = (lr_i, lr_f, tau)."""
    from igslam_jax.mapping.optimizer import TRAINABLE, params_of, with_params
    from igslam_jax.mapping.schedule import group_lrs

    dtype = x.dtype
    hyper = dataclasses.replace(
        _f(dtype, hyper), lr_means_init=x[0], lr_means_final=x[1], lr_tau=x[2]
    )
    p = params_of(g0)
    mu = jax.tree_util.tree_map(jnp.zeros_like, p)
    nu = jax.tree_util.tree_map(jnp.zeros_like, p)
    valid = g0.valid

    def loss_of(q):
        return _views_loss(with_params(g0, q), views, intr, hyper.alpha, cfg)

    for k in range(iters):
        grads = jax.grad(loss_of)(p)
        lrs = group_lrs(jnp.asarray(step0 + k, dtype), hyper)
        for name in TRAINABLE:
            gr = grads[name]
            mu[name] = B1 * mu[name] + (1 - B1) * gr
            nu[name] = B2 * nu[name] + (1 - B2) * gr * gr
            mhat, vhat = mu[name] / (1 - B1 ** (k + 1)), nu[name] / (1 - B2 ** (k + 1))
            upd = lrs[name] * mhat / (jnp.sqrt(vhat + 1e-30) + EPS)
            mask = valid.reshape(valid.shape + (1,) * (upd.ndim - 1))
            p[name] = jnp.where(mask, p[name] - upd, p[name])
    return loss_of(p)


def ba_problem(dtype=jnp.float32, seed: int = 0):
    """A 3-keyframe BA problem plus a fixed Gaussian map and a reference image."""
    from igslam_jax.geometry import lie
    from igslam_jax.mapping.gaussians import GaussianBuffer
    from igslam_jax.mapping.render import render

    rng = onp.random.default_rng(seed)
    n, h, w = 3, 6, 8
    intr = jnp.asarray([0.9 * w, 0.9 * w, (w - 1) / 2, (h - 1) / 2], dtype)
    xi = onp.zeros((n, 6))
    xi[:, 0] = 0.1 * onp.arange(n)
    xi[1:, 3:] = 0.02 * rng.standard_normal((n - 1, 3))
    poses = lie.exp(jnp.asarray(xi, dtype))
    disps = jnp.asarray(0.4 + 0.05 * rng.standard_normal((n, h, w)), dtype)
    pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    ii = jnp.asarray([a for a, _ in pairs], jnp.int32)
    jj = jnp.asarray([b for _, b in pairs], jnp.int32)
    v, u = onp.meshgrid(onp.arange(h), onp.arange(w), indexing="ij")
    grid = onp.stack([u, v], -1)[None].astype(float)
    shift = 0.9 * 0.1 * 0.4 * (onp.asarray([b for _, b in pairs]) - onp.asarray(ii))
    target = grid + shift[:, None, None, None] * onp.asarray([1.0, 0.0])
    target = jnp.asarray(target + 0.05 * rng.standard_normal(target.shape), dtype)
    weight = jnp.asarray(rng.uniform(0.3, 1.0, target.shape), dtype)
    eta = jnp.full((n, h, w), 1e-3, dtype)

    G = 40
    means = onp.stack(
        [rng.uniform(-0.8, 0.8, G), rng.uniform(-0.6, 0.6, G), rng.uniform(2.0, 3.0, G)], -1
    )
    gauss = GaussianBuffer(
        means=jnp.asarray(means, dtype),
        log_scales=jnp.full((G, 3), onp.log(0.15), dtype),
        quats=jnp.asarray(onp.tile([1.0, 0, 0, 0], (G, 1)), dtype),
        logit_opacities=jnp.full((G,), 1.0, dtype),
        colors=jnp.asarray(rng.uniform(0.1, 0.9, (G, 3)), dtype),
        valid=jnp.ones((G,), bool),
        kf_id=jnp.zeros((G,), jnp.int32),
    )
    rintr = jnp.asarray([28.0, 28.0, 15.5, 11.5], dtype)
    ref_pose = lie.exp(jnp.asarray([0.15, 0.01, 0.0, 0.0, 0.02, 0.0], dtype))
    ref = render(gauss, lie.as_matrix(ref_pose), rintr, width=32, height=24, k_tile=64).colors
    prob = dict(poses=poses, disps=disps, intr=intr, ii=ii, jj=jj, weight=weight, eta=eta)
    return prob, target, gauss, rintr, ref


def ba_loss(target, prob, gauss, rintr, ref, iters: int = 3):
    """Rendering loss of the BA-refined pose of keyframe 2 against the reference image."""
    from igslam_jax.geometry import lie
    from igslam_jax.mapping.render import render
    from igslam_jax.tracking.ba import Problem, ba, gauge_mask

    n = prob["poses"].shape[0]
    lm = jnp.asarray(1e-4, target.dtype)
    ep = jnp.asarray(0.1, target.dtype)
    problem = Problem(
        poses=prob["poses"],
        disps=prob["disps"],
        intrinsics=prob["intr"],
        ii=prob["ii"],
        jj=prob["jj"],
        target=target,
        weight=prob["weight"],
        eta=prob["eta"],
        valid=jnp.ones(prob["ii"].shape, bool),
        fixed=gauge_mask(n, 1),
    )
    poses, _, _ = ba(problem, lm, ep, iters=iters)
    img = render(gauss, lie.as_matrix(poses[2]), rintr, width=32, height=24, k_tile=64).colors
    return jnp.mean((img - ref) ** 2)


def rel_err(a, b) -> float:
    a, b = onp.asarray(a, onp.float64), onp.asarray(b, onp.float64)
    return float(onp.max(onp.abs(a - b)) / max(onp.max(onp.abs(b)), 1e-30))


def check_decay(dtype, iters: int, rel_step: float):
    """(autodiff gradient, finite-difference gradient) w.r.t. (lr_i, lr_f, tau)."""
    cfg, g0, views, intr, hyper = decay_problem(dtype)
    # tau small enough that the schedule moves inside the unrolled window
    x0 = jnp.asarray([9.6e-4, 9.6e-6, 3.0 * iters], dtype)

    # the data go in as arguments: closed-over constants would be constant-folded by XLA
    def loss(x, g0, views, intr, hyper):
        return decay_loss(x, g0, views, intr, hyper, cfg, iters)

    # one compiled program for the gradient and the finite differences (compilation dominates)
    value_and_grad = jax.jit(jax.value_and_grad(loss))
    grad = value_and_grad(x0, g0, views, intr, hyper)[1]

    def f(x):
        return value_and_grad(x, g0, views, intr, hyper)[0]

    fd = []
    for k in range(3):
        e = jnp.zeros(3, dtype).at[k].set(rel_step * x0[k])
        fd.append((f(x0 + e) - f(x0 - e)) / (2 * e[k]))
    return onp.asarray(grad), onp.asarray(fd)


def check_ba(dtype, rel_step: float, directions: int = 3):
    """(autodiff directional derivatives, finite differences) along random target directions."""
    prob, target, gauss, rintr, ref = ba_problem(dtype)
    data = (prob, gauss, rintr, ref)
    value_and_grad = jax.jit(jax.value_and_grad(ba_loss))  # one program for AD and FD
    grad = value_and_grad(target, *data)[1]

    def f(t):
        return value_and_grad(t, *data)[0]

    rng = onp.random.default_rng(1)
    ad, fd = [], []
    for _ in range(directions):
        d = jnp.asarray(rng.standard_normal(target.shape), dtype)
        ad.append(float(jnp.sum(grad * d)))
        fp, fm = f(target + rel_step * d), f(target - rel_step * d)
        fd.append(float((fp - fm) / (2 * rel_step)))
    return onp.asarray(ad), onp.asarray(fd), float(jnp.linalg.norm(grad))


def _row(quantity: str, autodiff: float, fd: float) -> dict:
    """One table row: both derivatives and their relative error."""
    rel = abs(autodiff - fd) / max(abs(fd), 1e-30)
    return {"quantity": quantity, "autodiff": autodiff, "fd": fd, "rel": rel}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--x64", action="store_true", help="float64 (tighter finite differences)")
    ap.add_argument("--iters", type=int, default=4, help="unrolled mapping iterations")
    ap.add_argument("--out", default="experiments/results")
    args = ap.parse_args()
    if args.x64:
        jax.config.update("jax_enable_x64", True)
    dtype = jnp.float64 if args.x64 else jnp.float32
    step = 1e-5 if args.x64 else 1e-2
    g, fd = check_decay(dtype, args.iters, step)
    ad, fdb, gnorm = check_ba(dtype, 1e-6 if args.x64 else 1e-2)
    names = ("lr_means_init", "lr_means_final", "lr_tau")
    rows = [
        _row(f"d loss / d {name} ({args.iters} mapping its)", g[k], fd[k])
        for k, name in enumerate(names)
    ] + [_row(f"d loss / d targets . v{k} (through BA)", ad[k], fdb[k]) for k in range(len(ad))]
    title = (
        f"Gradients of a final rendering loss ({'float64' if args.x64 else 'float32'}), "
        "autodiff vs central finite differences"
    )
    record = {
        "decay": [g.tolist(), fd.tolist()],
        "ba": [ad.tolist(), fdb.tolist()],
        "ba_grad_norm": gnorm,
    }
    publish(args.out, "grad_through_pipeline", title, rows, COLUMNS, record)


if __name__ == "__main__":
    main()
