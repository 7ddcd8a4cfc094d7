"""Small noise-free BA problems and an independent dense Gauss-Newton reference (numpy + autodiff).

The reference projects with `lie.act` (unproject to 3D, world, target camera) instead of the
homogeneous formula and the analytic Jacobians of `geometry.projective`, and differentiates with
`jax.jacfwd`; the full (6·N_free + N·h·w)² normal equations are solved densely.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as onp

from igslam_jax.geometry import lie


def make_problem(n=3, h=6, w=8, seed=0, all_pairs=True, baseline=1.0):
    """Ground-truth poses (n, 7), smooth disps (n, h, w), intrinsics (4,), edges, exact targets,
    random weights. float64 numpy / jax arrays (call under x64). `baseline` scales the camera
    path (0.25 m between neighbours at 1)."""
    rng = onp.random.default_rng(seed)
    intr = jnp.array([0.9 * w, 0.9 * w, (w - 1) / 2, (h - 1) / 2])
    c2w = []
    for k in range(n):
        ang = 0.04 * rng.standard_normal(3)
        pos = baseline * onp.array([0.25 * k, 0.05 * onp.sin(k), 0.03 * k])
        c2w.append(onp.concatenate([ang, pos]))
    poses = []
    for c in c2w:
        T = lie.exp(jnp.concatenate([jnp.asarray(c[3:]), jnp.asarray(c[:3])]))
        poses.append(lie.inverse(T))
    poses = jnp.stack(poses)
    v, u = onp.meshgrid(onp.arange(h), onp.arange(w), indexing="ij")
    disps = []
    for k in range(n):
        depth = 2.5 + 0.4 * onp.sin(0.7 * u / w * 6 + k) * onp.cos(0.5 * v / h * 6) + 0.1 * k
        disps.append(1.0 / depth)
    disps = jnp.asarray(onp.stack(disps))
    if all_pairs:
        pairs = [(i, j) for i in range(n) for j in range(n) if i != j]
    else:
        pairs = [(i, j) for i in range(n) for j in range(n) if 0 < abs(i - j) <= 2]
    ii = jnp.array([p[0] for p in pairs], jnp.int32)
    jj = jnp.array([p[1] for p in pairs], jnp.int32)
    target = project(poses, disps, intr, ii, jj)
    weight = jnp.asarray(rng.uniform(0.2, 1.0, size=target.shape))
    eta = jnp.asarray(rng.uniform(1e-4, 1e-3, size=disps.shape))
    return dict(
        poses=poses,
        disps=disps,
        intrinsics=intr,
        ii=ii,
        jj=jj,
        target=target,
        weight=weight,
        eta=eta,
    )


@jax.jit
def project(poses, disps, intr, ii, jj):
    """Independent reprojection via 3D points. Returns (E, h, w, 2)."""
    n, h, w = disps.shape
    fx, fy, cx, cy = intr
    v, u = jnp.meshgrid(
        jnp.arange(h, dtype=disps.dtype), jnp.arange(w, dtype=disps.dtype), indexing="ij"
    )
    ray = jnp.stack([(u - cx) / fx, (v - cy) / fy, jnp.ones_like(u)], -1)  # (h, w, 3)
    Xi = ray[None] / disps[ii][..., None]  # (E, h, w, 3) in camera i
    Xw = lie.act(lie.inverse(poses[ii])[:, None, None, :], Xi)
    Xj = lie.act(poses[jj][:, None, None, :], Xw)
    return jnp.stack([fx * Xj[..., 0] / Xj[..., 2] + cx, fy * Xj[..., 1] / Xj[..., 2] + cy], -1)


def perturb(prob, seed=1, rot=0.05, trans=0.05, disp=0.1, n_fixed=2):
    """Perturb free poses by `rot` rad / `trans` m and all disparities by `disp` (relative)."""
    rng = onp.random.default_rng(seed)
    n = prob["poses"].shape[0]
    xi = onp.zeros((n, 6))
    xi[n_fixed:, :3] = trans * rng.standard_normal((n - n_fixed, 3)) / onp.sqrt(3)
    xi[n_fixed:, 3:] = rot * rng.standard_normal((n - n_fixed, 3)) / onp.sqrt(3)
    poses = lie.retract_left(prob["poses"], jnp.asarray(xi))
    disps = prob["disps"] * (1 + disp * jnp.asarray(rng.uniform(-1, 1, prob["disps"].shape)))
    return poses, disps


def dense_normal_equations(poses, disps, intr, ii, jj, target, weight, eta, fixed):
    """Full normal equations over (free pose tangents, all disps) from autodiff Jacobians.

    Returns H (M, M) with eta on the depth diagonal, g (M,) = Jπᵀ W r, and the pose count 6F.
    """
    free = tuple(int(k) for k in onp.flatnonzero(~onp.asarray(fixed)))
    H, g = _dense(poses, disps, intr, ii, jj, target, weight, eta, free=free)
    return H, g, 6 * len(free)


@functools.partial(jax.jit, static_argnames="free")
def _dense(poses, disps, intr, ii, jj, target, weight, eta, *, free):
    n, h, w = disps.shape
    nf = len(free)
    free = jnp.asarray(free, jnp.int32)
    coords = project(poses, disps, intr, ii, jj)
    Xi = project_depth_j(poses, disps, intr, ii, jj)
    valid = (Xi * disps[ii] > 0.25)[..., None]  # homogeneous depth, as the CUDA BA
    W = jnp.where(valid, 1e-3 * weight, 0.0).reshape(-1)
    r0 = (target - coords).reshape(-1)

    def proj_of(x):
        xi = jnp.zeros((n, 6), x.dtype).at[free].set(x[: 6 * nf].reshape(nf, 6))
        d = disps + x[6 * nf :].reshape(n, h, w)
        return project(lie.retract_left(poses, xi), d, intr, ii, jj).reshape(-1)

    J = jax.jacfwd(proj_of)(jnp.zeros(6 * nf + n * h * w, disps.dtype))
    H = J.T @ (W[:, None] * J)
    H = H + jnp.diag(jnp.concatenate([jnp.zeros(6 * nf, H.dtype), eta.reshape(-1)]))
    g = J.T @ (W * r0)
    return H, g


@jax.jit
def project_depth_j(poses, disps, intr, ii, jj):
    """Depth of each source pixel in the target camera (E, h, w)."""
    n, h, w = disps.shape
    fx, fy, cx, cy = intr
    v, u = jnp.meshgrid(
        jnp.arange(h, dtype=disps.dtype), jnp.arange(w, dtype=disps.dtype), indexing="ij"
    )
    ray = jnp.stack([(u - cx) / fx, (v - cy) / fy, jnp.ones_like(u)], -1)
    Xw = lie.act(lie.inverse(poses[ii])[:, None, None, :], ray[None] / disps[ii][..., None])
    return lie.act(poses[jj][:, None, None, :], Xw)[..., 2]
