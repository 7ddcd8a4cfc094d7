"""Dense bundle adjustment: Schur-complement Gauss-Newton over poses and inverse depths.

Problem layout (static shapes, N keyframe slots, E edge slots, P = h·w pixels; see `Problem`):

* poses (N, 7) world→camera `wxyz_xyz`, optimised where `fixed` is False (the gauge poses are
  held exactly: their rows and columns of the reduced system are replaced by the identity);
* inverse depths `disps` (N, h, w), one variable per pixel of every slot (frames that are the
  source of no edge get `delta = 0`);
* edges (i → j): `target` (E, h, w, 2) 1/8-res pixel coordinates in frame j, `weight`
  (E, h, w, 2) confidences; the BA weight is `0.001 · weight`, zero where the point is closer
  than MIN_DEPTH in either frame and on invalid edges.

The pose-depth coupling is stored per source frame k as D+1 blocks of shape (6, P): block 0 is
`Ei_k` (pose k) and block 1 + s is `Eij` of the s-th valid edge with source k (pose `jj`), with
`D = max_degree` static. The Schur complement is a batch of per-source Gram matrices
((D+1)·6)² scattered into the dense (6N, 6N) reduced camera matrix; no matrix over depth
variables is ever formed. Edges beyond `max_degree` for one source are dropped from the whole
problem (weight 0) and counted in `metrics["edge_overflow"]`.

Invalid edges are inert: their slots are routed to an out-of-range index (`mode="drop"`), so their
contents (even NaN) never enter a sum, and the outputs are bit-identical whatever they hold.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from igslam_jax.geometry import lie, projective
from igslam_jax.geometry.camera import pixel_grid, unproject

MIN_DEPTH = 0.25  # validity depth of DROID's CUDA BA; the GRU-side reprojection uses 0.2
WEIGHT_SCALE = 1e-3  # W_e(p) = 0.001 · diag(w)
MIN_DISP = 1e-3  # clamp after every GN step
RCOND_TOL = 1e-10  # diagonal ratio of the undamped reduced system below which we flag


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Problem:
    """One dense BA problem: the current estimate, the edges and their targets, the gauge.

    Shapes (N keyframe slots, E edge slots, BA grid h × w):
        poses: (N, 7) world→camera `wxyz_xyz`.
        disps: (N, h, w) inverse depths.
        intrinsics: (4,) fx, fy, cx, cy at (h, w).
        ii, jj: (E,) int32 edge source / target slots; out-of-range slots make an edge invalid.
        target: (E, h, w, 2) target pixel coordinates in frame jj.
        weight: (E, h, w, 2) confidences in [0, 1] (BA uses 0.001·weight).
        eta: (N, h, w) depth damping added to the depth diagonal (GO/IG-SLAM:
            0.2·damping + 1e-7).
        valid: (E,) bool edge mask; invalid edges are inert.
        fixed: (N,) bool gauge poses (never move); see `gauge_mask`.
    """

    poses: jax.Array
    disps: jax.Array
    intrinsics: jax.Array
    ii: jax.Array
    jj: jax.Array
    target: jax.Array
    weight: jax.Array
    eta: jax.Array
    valid: jax.Array
    fixed: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Linearization:
    """Normal equations of one GN iteration, in the per-source block layout.

    Shapes (N slots, D = max_degree, P = h·w):
        A: (N, N, 6, 6) pose-pose blocks (A[a, b] couples pose a with pose b).
        v: (N, 6) pose gradient Jᵀ W r.
        B: (N, D + 1, 6, P) pose-depth coupling per source frame (see module docstring).
        pid: (N, D + 1) int32 pose index of each block of B (0 where the block is empty).
        C: (N, P) depth diagonal, including eta.
        w: (N, P) depth gradient.
        cost: () Σ rᵀ W r over valid residuals.
        n_obs: () number of residual coordinates with nonzero weight.
        depth_info: () largest data term of C (0 when no depth is observable, e.g. zero baseline).
        edge_overflow: () int32 valid edges dropped because their source exceeded max_degree.
    """

    A: jax.Array
    v: jax.Array
    B: jax.Array
    pid: jax.Array
    C: jax.Array
    w: jax.Array
    cost: jax.Array
    n_obs: jax.Array
    depth_info: jax.Array
    edge_overflow: jax.Array


def gauge_mask(n: int, count: int = 1) -> jax.Array:
    """Fixed-pose mask holding the first `count` of `n` slots. Returns (n,) bool."""
    return jnp.arange(n) < count


def _edge_slots(ii: jax.Array, valid: jax.Array, max_degree: int) -> tuple[jax.Array, jax.Array]:
    """Rank of every valid edge among the valid edges with the same source (E,), and the mask of
    edges that fit in `max_degree` slots (E,)."""
    e = ii.shape[0]
    order = jnp.arange(e)
    earlier = (ii[:, None] == ii[None, :]) & valid[None, :] & (order[None, :] < order[:, None])
    slot = jnp.sum(earlier, axis=1, dtype=jnp.int32)
    return slot, valid & (slot < max_degree)


def linearize(problem: Problem, *, max_degree: int = 8) -> Linearization:
    """Assemble the BA normal equations at the current estimate: residuals, weights and the
    analytic Jacobians of every valid edge, summed into the per-source block layout.

    Args:
        problem: the BA problem (`fixed` is not read: the gauge enters in `reduced_system`).
        max_degree: static number of edge blocks per source frame.
    """
    poses, disps, intrinsics = problem.poses, problem.disps, problem.intrinsics
    ii, jj, target, weight = problem.ii, problem.jj, problem.target, problem.weight
    eta, valid = problem.eta, problem.valid
    n, h, w_ = disps.shape
    p = h * w_
    e = ii.shape[0]
    dtype = disps.dtype
    in_range = valid & (ii >= 0) & (ii < n) & (jj >= 0) & (jj < n)
    slot, valid = _edge_slots(ii, in_range, max_degree)
    edge_overflow = jnp.sum(in_range & ~valid, dtype=jnp.int32)
    ii_c = jnp.clip(ii, 0, n - 1)
    jj_c = jnp.clip(jj, 0, n - 1)

    # pixel-level work only for the target-pose Jacobian, planar (E, ., P) layout
    rel = projective.relative_pose(poses, ii_c, jj_c)
    Jj, Jz, coords, keep = _planar_jacobians(rel, disps, intrinsics, ii_c)
    keep = valid[:, None] & keep  # (E, P)
    r = jnp.where(keep[:, None], target.reshape(e, p, 2).transpose(0, 2, 1) - coords, 0.0)
    W = jnp.where(keep[:, None], WEIGHT_SCALE * weight.reshape(e, p, 2).transpose(0, 2, 1), 0.0)
    Jj = jnp.where(keep[:, None, None], Jj, 0.0)  # (E, 6, 2, P)
    Jz = jnp.where(keep[:, None], Jz, 0.0)  # (E, 2, P)
    WJ = W[:, None] * Jj  # (E, 6, 2, P)
    M = jnp.concatenate([Jj, r[:, None]], axis=1).reshape(e, 7, 2 * p)
    Hg = jnp.einsum("ekq,elq->ekl", WJ.reshape(e, 6, 2 * p), M)  # (E, 6, 7)
    Hjj, gj = Hg[..., :6], Hg[..., 6]
    Ezj = WJ[:, :, 0] * Jz[:, None, 0] + WJ[:, :, 1] * Jz[:, None, 1]  # (E, 6, P)
    Cz = W[:, 0] * Jz[:, 0] ** 2 + W[:, 1] * Jz[:, 1] ** 2  # (E, P)
    wz = W[:, 0] * Jz[:, 0] * r[:, 0] + W[:, 1] * Jz[:, 1] * r[:, 1]  # (E, P)

    # source-pose terms from Ji = -Jj·Ad(G_ij) (exact: Ad maps target-pose tangents to source)
    Ad = lie.adjoint(rel)  # (E, 6, 6)
    AdT = Ad.transpose(0, 2, 1)
    HjjAd = jnp.matmul(Hjj, Ad)
    Hii = jnp.matmul(AdT, HjjAd)
    gi = -jnp.matmul(AdT, gj[..., None])[..., 0]

    src = jnp.where(valid, ii_c, n)  # out-of-range: dropped by every scatter below
    dst = jnp.where(valid, jj_c, n)
    A = jnp.zeros((n, n, 6, 6), dtype)
    A = A.at[src, src].add(Hii, mode="drop")
    A = A.at[src, dst].add(-HjjAd.transpose(0, 2, 1), mode="drop")
    A = A.at[dst, src].add(-HjjAd, mode="drop")
    A = A.at[dst, dst].add(Hjj, mode="drop")
    v = jnp.zeros((n, 6), dtype).at[src].add(gi, mode="drop").at[dst].add(gj, mode="drop")
    # per-pixel sums by source frame as gathers over the (N, D) edge table (row copies; XLA:CPU
    # scatters of (E, 6, P) rows are slow); empty slots gather zeros
    edge_of = (
        jnp.full((n, max_degree), e, jnp.int32)
        .at[src, slot]
        .set(jnp.arange(e, dtype=jnp.int32), mode="drop")
    )

    def gather(x: jax.Array) -> jax.Array:  # (E, ...) -> (N, D, ...)
        return jnp.take(x, edge_of, axis=0, mode="fill", fill_value=0)

    C = jnp.sum(gather(Cz), axis=1) + eta.reshape(n, p)
    wd = jnp.sum(gather(wz), axis=1)
    Eij = gather(Ezj)  # (N, D, 6, P)
    AdTk = gather(AdT).transpose(0, 2, 1, 3).reshape(n, 6, max_degree * 6)
    Ei = -jnp.matmul(AdTk, Eij.reshape(n, max_degree * 6, p))  # (N, 6, P)
    B = jnp.concatenate([Ei[:, None], Eij], axis=1)  # (N, D+1, 6, P)
    pid = jnp.concatenate(
        [jnp.arange(n, dtype=jnp.int32)[:, None], gather(jj_c.astype(jnp.int32))], 1
    )
    return Linearization(
        A=A,
        v=v,
        B=B,
        pid=pid,
        C=C,
        w=wd,
        cost=jnp.sum(W * r * r),
        n_obs=jnp.sum(W > 0, dtype=jnp.int32),
        depth_info=jnp.max(C - eta.reshape(n, p)),
        edge_overflow=edge_overflow,
    )


def _planar_jacobians(
    rel: jax.Array, disps: jax.Array, intrinsics: jax.Array, ii: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """`projective.reproject` with Jj and Jz only, in a pixel-last layout (same formulas).

    Args:
        rel: (E, 7) relative poses G_ij.
        disps: (N, h, w) inverse depths.
        intrinsics: (4,) fx, fy, cx, cy.
        ii: (E,) in-range source slots.

    Returns:
        Jj (E, 6, 2, P) d coords / d ξ_j, Jz (E, 2, P), coords (E, 2, P), valid (E, P) bool.
    """
    n, h, w_ = disps.shape
    fx, fy = intrinsics[0], intrinsics[1]
    X0 = unproject(pixel_grid(h, w_, disps.dtype), jnp.zeros((h, w_), disps.dtype), intrinsics)
    xb, yb, zb = (X0[..., k].reshape(1, h * w_) for k in range(3))  # (1, P)
    d = disps.reshape(n, h * w_)[ii]  # (E, P)
    M = lie.as_matrix(rel)  # (E, 4, 4)
    R, t = M[:, :3, :3, None], M[:, :3, 3, None]  # (E, 3, 3, 1), (E, 3, 1)
    X, Y, Z = (R[:, k, 0] * xb + R[:, k, 1] * yb + R[:, k, 2] * zb + d * t[:, k] for k in range(3))
    clamped = Z < projective._Z_CLAMP
    inv_z = 1.0 / jnp.where(clamped, 1.0, Z)
    coords = jnp.stack([fx * X * inv_z + intrinsics[2], fy * Y * inv_z + intrinsics[3]], 1)
    valid = (zb > MIN_DEPTH) & (Z > MIN_DEPTH)
    a = fx * inv_z
    c = fy * inv_z
    b = jnp.where(clamped, 0.0, -a * X * inv_z)
    e = jnp.where(clamped, 0.0, -c * Y * inv_z)
    zero = jnp.zeros_like(a)
    Ju = jnp.stack([a * d, zero, b * d, b * Y, a * Z - b * X, -a * Y], 1)
    Jv = jnp.stack([zero, c * d, e * d, e * Y - c * Z, -e * X, c * X], 1)
    Jz = jnp.stack([a * t[:, 0] + b * t[:, 2], c * t[:, 1] + e * t[:, 2]], 1)
    return jnp.stack([Ju, Jv], 2), Jz, coords, valid


def _safe_inverse(C: jax.Array) -> jax.Array:
    """Q = 1/C where C > 0, else 0 (a depth with no information and no damping stays put)."""
    pos = C > 0
    return jnp.where(pos, 1.0 / jnp.where(pos, C, 1.0), 0.0)


def _dense(blocks: jax.Array) -> jax.Array:
    """(N, N, 6, 6) blocks -> (6N, 6N) matrix."""
    n = blocks.shape[0]
    return blocks.transpose(0, 2, 1, 3).reshape(6 * n, 6 * n)


def reduced_system(
    lin: Linearization, free: jax.Array, *, motion_only: bool = False
) -> tuple[jax.Array, jax.Array]:
    """Reduced camera system S ξ = b with the depths eliminated (Schur complement on C).

    Rows and columns of fixed poses are zero (the caller puts the identity there).

    Args:
        lin: normal equations from `linearize`.
        free: (N,) bool, poses being optimised.
        motion_only: static; skip the depth elimination (S = A, b = v).

    Returns:
        S (6N, 6N) and b (6N,), undamped.
    """
    n = free.shape[0]
    fpair = free[:, None] & free[None, :]
    A = jnp.where(fpair[..., None, None], lin.A, 0.0)
    v = jnp.where(free[:, None], lin.v, 0.0)
    if motion_only:
        return _dense(A), v.reshape(-1)
    q = _safe_inverse(lin.C)  # (N, P)
    Bf = jnp.where(free[lin.pid][..., None, None], lin.B, 0.0)  # (N, D+1, 6, P)
    k, d1, _, p = Bf.shape
    Bm = Bf.reshape(k, d1 * 6, p)
    G = jnp.matmul(Bm * q[:, None, :], Bm.transpose(0, 2, 1)).reshape(k, d1, 6, d1, 6)
    G = G.transpose(0, 1, 3, 2, 4)  # (N, D+1, D+1, 6, 6)
    S = A.at[lin.pid[:, :, None], lin.pid[:, None, :]].add(-G)
    bq = jnp.matmul(Bm, (q * lin.w)[..., None]).reshape(k, d1, 6)
    b = v.at[lin.pid].add(-bq)
    del n
    return _dense(S), b.reshape(-1)


def solve_step(
    lin: Linearization,
    free: jax.Array,
    lm: jax.Array,
    ep: jax.Array,
    *,
    motion_only: bool = False,
    backsub_quirk: bool = False,
) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    """One damped GN step: Cholesky solve of the reduced system, depth back-substitution.

    Levenberg–Marquardt on both blocks: every depth's diagonal C (data term plus η) is scaled by
    1 + lm before the Schur complement, and the reduced pose system gets ep + lm·S on its
    diagonal. The depth term is relative to each depth's own information, so it damps by the
    same share of the Newton step whatever the scale of the weights, the baseline or the grid.

    Args:
        lin: normal equations.
        free: (N,) bool optimised poses.
        lm, ep: () traced damping: `C *= 1 + lm`, then `S_dd += ep + lm·S_dd` on the reduced
            system's diagonal.
        motion_only: static; poses only, depths untouched.
        backsub_quirk: static; DROID's back-substitution skips the coupling to the first free pose.

    Returns:
        xi (N, 6) pose update (0 on fixed poses and when the factorisation fails), delta (N, P)
        depth update, and metrics: `chol_ok`, `rcond` (min/max diagonal of the undamped reduced
        system over free poses), `ill_conditioned`.
    """
    n = free.shape[0]
    if not motion_only:
        lin = dataclasses.replace(lin, C=lin.C * (1.0 + lm))
    S, b = reduced_system(lin, free, motion_only=motion_only)
    free6 = jnp.repeat(free, 6)
    diag = jnp.diagonal(S)
    dmax = jnp.max(jnp.where(free6, diag, 0.0))
    dmin = jnp.min(jnp.where(free6, diag, jnp.inf))
    rcond = jax.lax.stop_gradient(jnp.where(dmax > 0, dmin / jnp.where(dmax > 0, dmax, 1.0), 0.0))
    S = S + jnp.diag(jnp.where(free6, ep + lm * diag, 1.0))
    L = jnp.linalg.cholesky(S)
    chol_ok = jnp.all(jnp.isfinite(L))
    L = jnp.where(chol_ok, L, jnp.eye(6 * n, dtype=S.dtype))
    y = jax.scipy.linalg.solve_triangular(L, b, lower=True)
    x = jax.scipy.linalg.solve_triangular(L, y, lower=True, trans="T")
    ok = chol_ok & jnp.all(jnp.isfinite(x))
    xi = jnp.where(ok & free6, x, 0.0).reshape(n, 6)
    ill = ~ok | (rcond < RCOND_TOL) | (lin.n_obs == 0)
    if not motion_only:
        pose_info = jnp.max(jnp.abs(jnp.diagonal(lin.A, axis1=2, axis2=3)))
        ill = ill | (lin.depth_info <= RCOND_TOL * pose_info)
    metrics = dict(chol_ok=ok, rcond=rcond, ill_conditioned=jax.lax.stop_gradient(ill))
    if motion_only:
        return xi, jnp.zeros_like(lin.w), metrics
    xb = xi
    if backsub_quirk:
        first_free = jnp.argmax(free)
        xb = jnp.where((jnp.arange(n) == first_free)[:, None], 0.0, xi)
    q = _safe_inverse(lin.C)
    xk = jnp.where(free[lin.pid][..., None], xb[lin.pid], 0.0)  # (N, D+1, 6)
    k, d1, _, p = lin.B.shape
    Exi = jnp.matmul(xk.reshape(k, 1, d1 * 6), lin.B.reshape(k, d1 * 6, p))[:, 0]  # (N, P)
    delta = q * (lin.w - Exi)
    return xi, delta, metrics


def ba_step(
    problem: Problem,
    lm: jax.Array,
    ep: jax.Array,
    *,
    max_degree: int = 8,
    motion_only: bool = False,
    backsub_quirk: bool = False,
) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    """One Gauss-Newton iteration: linearise, Schur solve, left retraction, clamp.

    Arguments as in `ba`. Returns updated poses (N, 7), disps (N, h, w) and metrics
    (`cost` before the step, `chol_ok`, `rcond`, `ill_conditioned`, `edge_overflow`).
    """
    poses, disps = problem.poses, problem.disps
    n, h, w_ = disps.shape
    lin = linearize(problem, max_degree=max_degree)
    free = ~problem.fixed
    xi, delta, metrics = solve_step(
        lin, free, lm, ep, motion_only=motion_only, backsub_quirk=backsub_quirk
    )
    new_poses = jnp.where(free[:, None], lie.retract_left(poses, xi), poses)
    new_disps = disps if motion_only else jnp.maximum(disps + delta.reshape(n, h, w_), MIN_DISP)
    metrics = dict(metrics, cost=lin.cost, edge_overflow=lin.edge_overflow)
    return new_poses, new_disps, metrics


@functools.partial(jax.jit, static_argnames=("iters", "max_degree", "motion_only", "backsub_quirk"))
def ba(
    problem: Problem,
    lm: jax.Array,
    ep: jax.Array,
    *,
    iters: int = 2,
    max_degree: int = 8,
    motion_only: bool = False,
    backsub_quirk: bool = False,
    active: jax.Array | None = None,
) -> tuple[jax.Array, jax.Array, dict[str, jax.Array]]:
    """Dense BA: `iters` Gauss-Newton iterations in a `lax.scan`, starting at `problem.poses`
    and `problem.disps` (edges, targets, weights and damping stay fixed).

    Args:
        problem: the BA problem (shapes in `Problem`).
        lm, ep: () traced damping (`Hyper.ba_lm`, `Hyper.ba_ep`).
        iters: static GN iterations.
        max_degree: static edge blocks per source frame (overflow counted, see module doc).
        motion_only: static; optimise poses only.
        backsub_quirk: static; reproduce DROID's t0 back-substitution guard (off = correct).
        active: () int32 traced number of iterations to run (<= iters; None = iters): the
            later ones are skipped (`lax.cond`, so they cost nothing and stay differentiable).

    Returns:
        poses (N, 7), disps (N, h, w), metrics: `cost` (iters,) weighted squared error before
        each iteration, `rcond` (iters,), `chol_ok` (iters,), `ill_conditioned` () any iteration,
        `edge_overflow` () int32 (skipped iterations repeat the last run one's values).
    """
    step = functools.partial(
        ba_step, lm=lm, ep=ep, max_degree=max_degree, motion_only=motion_only,
        backsub_quirk=backsub_quirk,
    )  # fmt: skip

    def body(carry, k):
        p, d, last = carry
        prob = dataclasses.replace(problem, poses=p, disps=d)
        if active is None:
            p, d, m = step(prob)
        else:
            p, d, m = jax.lax.cond(k < active, step, lambda _: (p, d, last), prob)
        return (p, d, m), m

    # metrics of one iteration, as the skip branch's placeholder before any iteration ran
    shapes = jax.eval_shape(step, problem)[2]
    zeros = jax.tree_util.tree_map(lambda a: jnp.zeros(a.shape, a.dtype), shapes)
    (poses, disps, _), m = jax.lax.scan(
        body, (problem.poses, problem.disps, zeros), jnp.arange(iters)
    )
    metrics = dict(
        cost=m["cost"],
        rcond=m["rcond"],
        chol_ok=m["chol_ok"],
        ill_conditioned=jnp.any(m["ill_conditioned"]),
        edge_overflow=jnp.max(m["edge_overflow"]),
    )
    return poses, disps, metrics
