"""Dense BA benchmark: ms per Gauss-Newton iteration of `tracking.ba` vs scipy least_squares.

Problem generator: N keyframes on a gentle trajectory, inverse depth 48×64 per keyframe, E
directed edges (temporal neighbours within ±2 first, then random pairs within ±8), targets =
reprojection at the true state + N(0, 0.5 px), weights U[0.2, 1], initial poses perturbed by
0.02 rad / 0.02 m, first two poses fixed, disparities perturbed 5 %.

Peer: scipy.optimize.least_squares(method="trf", tr_solver="lsmr", x_scale="jac") on the same
residuals, with the analytic Jacobian as a CSR matrix (13 nonzeros per row; left-retraction
tangents from the initial poses). GTSAM is not a dependency of this project.

Usage: python experiments/bench_ba.py [--sizes 8x30,16x60,200x1000] [--iters 8] [--peer-iters 3]
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as onp
import scipy.optimize
import scipy.sparse

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import markdown_table, table_row  # noqa: E402

from igslam_jax.geometry import lie, projective  # noqa: E402
from igslam_jax.tracking import ba  # noqa: E402

H, W = 48, 64


def make_problem(n: int, e: int, seed: int = 0) -> dict:
    rng = onp.random.default_rng(seed)
    intr = onp.array([0.9 * W, 0.9 * W, W / 2, H / 2])
    xi_c2w = onp.zeros((n, 6))
    xi_c2w[:, 0] = 0.05 * onp.arange(n) + 0.01 * rng.standard_normal(n)
    xi_c2w[:, 1] = 0.02 * onp.sin(0.3 * onp.arange(n))
    heading = 0.3 * onp.sin(0.05 * onp.arange(n))  # gentle: neighbours within ±8 keep overlap
    xi_c2w[:, 3:] = 0.02 * rng.standard_normal((n, 3)) + heading[:, None] * [0, 1, 0]
    poses = onp.asarray(lie.inverse(lie.exp(jnp.asarray(xi_c2w))))
    v, u = onp.meshgrid(onp.arange(H), onp.arange(W), indexing="ij")
    depth = 3.0 + 0.5 * onp.sin(u[None] / 9.0 + onp.arange(n)[:, None, None]) * onp.cos(v / 7.0)
    disps = 1.0 / depth
    pairs = [(i, j) for i in range(n) for j in range(n) if 0 < abs(i - j) <= 2]
    while len(pairs) < e:  # random pairs among nearby keyframes (|i - j| <= 8)
        i = int(rng.integers(0, n))
        j = i + int(rng.integers(-8, 9))
        if i != j and 0 <= j < n:
            pairs.append((int(i), int(j)))
    pairs = pairs[:e]
    ii = onp.array([p[0] for p in pairs], onp.int32)
    jj = onp.array([p[1] for p in pairs], onp.int32)
    coords = projective.reproject(
        jnp.asarray(poses, jnp.float32),
        jnp.asarray(disps, jnp.float32),
        jnp.asarray(intr, jnp.float32),
        ii,
        jj,
    ).coords
    target = onp.asarray(coords) + 0.5 * rng.standard_normal(coords.shape)
    weight = rng.uniform(0.2, 1.0, target.shape)
    pert = onp.zeros((n, 6))
    pert[2:] = 0.02 * rng.standard_normal((n - 2, 6))
    poses0 = onp.asarray(lie.retract_left(jnp.asarray(poses), jnp.asarray(pert)))
    disps0 = disps * (1 + 0.05 * rng.uniform(-1, 1, disps.shape))
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return dict(
        poses=f32(poses0),
        disps=f32(disps0),
        intrinsics=f32(intr),
        ii=jnp.asarray(ii),
        jj=jnp.asarray(jj),
        target=f32(target),
        weight=f32(weight),
        eta=jnp.full((n, H, W), 1e-7, jnp.float32),
        valid=jnp.ones(e, bool),
        fixed=ba.gauge_mask(n, 2),
    )


def bench_jax(prob: dict, iters: int, max_degree: int) -> tuple[float, float, float, float]:
    problem = ba.Problem(**prob)
    lm, ep = jnp.float32(1e-4), jnp.float32(1e-4)
    t0 = time.perf_counter()
    out = ba.ba(problem, lm, ep, iters=iters, max_degree=max_degree)
    jax.block_until_ready(out)
    compile_s = time.perf_counter() - t0
    best = onp.inf
    for _ in range(3):
        t0 = time.perf_counter()
        out = jax.block_until_ready(ba.ba(problem, lm, ep, iters=iters, max_degree=max_degree))
        best = min(best, time.perf_counter() - t0)
    cost = onp.asarray(out[2]["cost"])
    overflow = int(out[2]["edge_overflow"])
    return 1e3 * best / iters, compile_s, float(cost[0]), float(cost[-1]), overflow


def bench_scipy(prob: dict, iters: int) -> tuple[float, float, float]:
    n = prob["poses"].shape[0]
    e = prob["ii"].shape[0]
    p = H * W
    free = onp.flatnonzero(~onp.asarray(prob["fixed"]))
    col_of_pose = -onp.ones(n, int)
    col_of_pose[free] = onp.arange(len(free)) * 6
    nposes = 6 * len(free)
    ii, jj = onp.asarray(prob["ii"]), onp.asarray(prob["jj"])
    sw = onp.sqrt(1e-3 * onp.asarray(prob["weight"])).reshape(-1)

    @jax.jit
    def lin(x):
        xi = jnp.zeros((n, 6)).at[free].set(x[:nposes].reshape(-1, 6))
        poses = lie.retract_left(prob["poses"], xi)
        disps = prob["disps"] + x[nposes:].reshape(n, H, W)
        r = projective.reproject(
            poses,
            disps,
            prob["intrinsics"],
            prob["ii"],
            prob["jj"],
            jacobians=True,
            min_depth=ba.MIN_DEPTH,
        )
        return prob["target"] - r.coords, r.Ji, r.Jj, r.Jz

    rows = onp.arange(e * p * 2)
    e_idx = rows // (2 * p)
    pix = (rows // 2) % p
    cols, keep = [], []
    for src, base in ((ii, 0), (jj, 0)):
        c0 = col_of_pose[src[e_idx]]
        for k in range(6):
            cols.append(c0 + k + base)
            keep.append(c0 >= 0)
    cols.append(nposes + ii[e_idx] * p + pix)
    keep.append(onp.ones_like(rows, bool))
    cols, keep = onp.stack(cols, 1), onp.stack(keep, 1)
    rr = onp.repeat(rows[:, None], 13, 1)

    def fun(x):
        return -onp.asarray(lin(jnp.asarray(x, jnp.float32))[0], onp.float64).reshape(-1) * sw

    def jac(x):
        _, Ji, Jj, Jz = lin(jnp.asarray(x, jnp.float32))
        vals = (
            onp.concatenate(
                [
                    onp.asarray(Ji).reshape(-1, 6),
                    onp.asarray(Jj).reshape(-1, 6),
                    onp.asarray(Jz).reshape(-1, 1),
                ],
                1,
            )
            * sw[:, None]
        )
        return scipy.sparse.csr_matrix(
            (vals[keep], (rr[keep], cols[keep])), shape=(e * p * 2, nposes + n * p)
        )

    x0 = onp.zeros(nposes + n * p)
    fun(x0), jac(x0)  # compile
    t0 = time.perf_counter()
    res = scipy.optimize.least_squares(
        fun, x0, jac=jac, method="trf", tr_solver="lsmr", x_scale="jac", max_nfev=iters
    )
    dt = time.perf_counter() - t0
    cost0 = float(onp.sum(fun(x0) ** 2))
    return 1e3 * dt / max(res.njev, 1), cost0, float(2 * res.cost)


COLUMNS = [  # the scipy columns hold text: "not run" / "-" above --peer-max-n
    ("N", "n", ""),
    ("E", "e", ""),
    ("JAX Schur ms/iter", "ms", ".1f"),
    ("compile s", "compile_s", ".1f"),
    ("cost start -> end", "cost", lambda c: f"{c[0]:.4g} -> {c[1]:.4g}"),
    ("scipy trf/lsmr ms/iter", "peer_ms", ""),
    ("scipy cost end", "peer_cost", ""),
    ("ratio", "ratio", ""),
    ("peak RSS MB", "rss_mb", ".0f"),
    ("edge overflow", "overflow", ""),
]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="8x30,16x60,200x1000")
    ap.add_argument("--iters", type=int, default=8)
    ap.add_argument("--peer-iters", type=int, default=3)
    ap.add_argument("--peer-max-n", type=int, default=16, help="skip scipy above this N")
    ap.add_argument(
        "--max-degree",
        type=int,
        default=0,
        help="edge blocks per source; 0: the graph's own maximum",
    )
    a = ap.parse_args()
    print(f"jax {jax.__version__} {jax.devices()[0].platform}, float32, {H}x{W} depth per keyframe")
    print("\n".join(markdown_table([], COLUMNS)))
    for s in a.sizes.split(","):
        n, e = map(int, s.split("x"))
        prob = make_problem(n, e)
        degree = a.max_degree or int(onp.bincount(onp.asarray(prob["ii"])).max())
        ms, comp, c0, c1, over = bench_jax(prob, a.iters, degree)
        row = {"n": n, "e": e, "ms": ms, "compile_s": comp, "cost": (c0, c1), "overflow": over}
        if n <= a.peer_max_n:
            pms, _, pc1 = bench_scipy(prob, a.peer_iters)
            row.update(peer_ms=f"{pms:.0f}", peer_cost=f"{pc1:.4g}", ratio=f"{pms / ms:.1f}x")
        else:
            row.update(peer_ms="not run", peer_cost="-", ratio="-")
        row["rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(table_row(row, COLUMNS), flush=True)


if __name__ == "__main__":
    main()
