"""Rasterizer benchmark: forward and backward wall time against arithmetic and memory floors.

    python experiments/bench_render.py [--backend reference] [--sizes 320x240x50000,640x320x200000]
                                       [--k-tile 256] [--runs 5] [--baseline reference]
    python experiments/bench_render.py --backend pallas   # GPU: 640x320/200k, 1200x680/500k,
                                                          # next to the reference backend

Scene: a room seen from inside (back wall, floor, ceiling, two side walls, a sphere), Gaussians
sampled at random pixels on the visible surface, thin along the view ray, screen sigma
lognormal around 1.5 px, opacity sigmoid(N(1, 1)), random colours. The floor is
    pairs x BLOCK² px x flops per (pixel, Gaussian) / matmul GFLOP/s measured in the same run,
where pairs = sum over tiles of min(covering Gaussians, K) (the useful work), and the flop count
is FWD_FLOPS forward and FWD_FLOPS + BWD_FLOPS forward+backward (exp counted as one flop).
The memory floor is the bytes the compositing must move over the copy bandwidth measured in the
same run: every pair reads its projected Gaussian record once (PAIR_BYTES) and every pixel writes
its outputs (PIXEL_BYTES); the backward pass reads both again, reads the output gradients and
writes one gradient record per pair. The table counts compositing blocks (BLOCK x BLOCK pixels,
render.BLOCK), K_TILE per block. "bwd" is forward+backward minus forward.
"""

from __future__ import annotations

import argparse
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.mapping.binning import bin_gaussians
from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.project import project_gaussians
from igslam_jax.mapping.render import BACKENDS, BLOCK, render

# Forward, per (pixel, candidate): dx, dy 2; power 7; exp 1; o*g, min 2; two threshold compares 2;
# T(1-a) 2; keep compare 1; w 1; colour+depth accumulate 8; T select 1  -> 27.
FWD_FLOPS = 27
# Backward scan: the forward recomputation 27 + prefix sums 8 + dL/dalpha 16 + clamp/chain 4
# + five geometry partials 14 + their five pixel sums 10 + colour/depth sums 8 -> 87, minus the
# recomputation counted in FWD_FLOPS once -> 60 more.
BWD_FLOPS = 60
# Projected record per pair: means2d 2, conic 3, opacity 1, colour 3, depth 1 (float32).
PAIR_BYTES = 10 * 4
# Per pixel: colour 3, depth 1, final transmittance 1, last contributor 1 (float32 / int32).
PIXEL_BYTES = 6 * 4
DEFAULT_SIZES = {"pallas": "640x320x200000,1200x680x500000"}


def make_scene(n: int, width: int, height: int, seed: int = 0):
    """Gaussians on the visible surfaces of a box room; returns (buffer, viewmat, intrinsics)."""
    rng = np.random.default_rng(seed)
    fx = fy = 0.8 * width
    cx, cy = width / 2, height / 2
    u = rng.uniform(0, width, n)
    v = rng.uniform(0, height, n)
    ray = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones(n)], -1)  # z = 1 rays
    t = np.full(n, 5.0)  # back wall z = 5
    for axis, offset in ((1, 1.2), (1, -1.2), (0, 1.8), (0, -1.8)):  # floor, ceiling, walls
        with np.errstate(divide="ignore", invalid="ignore"):
            ti = offset / ray[:, axis]
        t = np.where((ti > 0) & (ti < t), ti, t)
    center, radius = np.array([0.5, 0.4, 3.0]), 0.6  # a sphere in the room
    b = ray @ center
    disc = b * b - (ray * ray).sum(-1) * (center @ center - radius**2)
    ts = (b - np.sqrt(np.maximum(disc, 0))) / (ray * ray).sum(-1)
    t = np.where((disc > 0) & (ts > 0) & (ts < t), ts, t)
    means = ray * t[:, None]
    sigma_px = np.exp(rng.normal(np.log(1.5), 0.4, (n, 3)))
    sigma = sigma_px * means[:, 2:3] / fx
    sigma[:, 2] *= 0.1  # thin along the (rotated) third axis
    quats = rng.normal(size=(n, 4))
    buf = GaussianBuffer(
        means=jnp.asarray(means, jnp.float32),
        log_scales=jnp.asarray(np.log(sigma), jnp.float32),
        quats=jnp.asarray(quats / np.linalg.norm(quats, axis=-1, keepdims=True), jnp.float32),
        logit_opacities=jnp.asarray(rng.normal(1.0, 1.0, n), jnp.float32),
        colors=jnp.asarray(rng.uniform(0, 1, (n, 3)), jnp.float32),
        valid=jnp.ones(n, bool),
        kf_id=jnp.zeros(n, jnp.int32),
    )
    return buf, jnp.eye(4, dtype=jnp.float32), jnp.asarray([fx, fy, cx, cy], jnp.float32)


def _median_time(fn, runs: int) -> float:
    """Median wall time (s) after a warm-up call."""
    return _times(fn, runs)[0]


def _times(fn, runs: int) -> tuple[float, float]:
    """(median wall, median process CPU) seconds after a warm-up call (compile)."""
    jax.block_until_ready(fn())
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn())
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def matmul_gflops(runs: int) -> float:
    """f32 2048^3 matmul throughput, measured now (the machine is shared)."""
    a = jax.random.normal(jax.random.PRNGKey(0), (2048, 2048), jnp.float32)
    mm = jax.jit(lambda a: a @ a)
    return 2 * 2048**3 / _median_time(lambda: mm(a), runs) / 1e9


def copy_gbps(runs: int) -> float:
    """Read+write bandwidth of a 256 MiB float32 elementwise pass, measured now."""
    x = jnp.ones((64 << 20,), jnp.float32)
    f = jax.jit(lambda x: x * 1.0001 + 1.0)
    return 2 * x.nbytes / _median_time(lambda: f(x), runs) / 1e9


def floors(r: dict, pixels: int, gflops: float, gbps: float) -> dict:
    """Arithmetic and memory floors (s) of the forward and the forward+backward passes."""
    flops_f = r["pairs"] * BLOCK**2 * FWD_FLOPS
    flops_b = r["pairs"] * BLOCK**2 * (FWD_FLOPS + BWD_FLOPS)
    bytes_f = r["pairs"] * PAIR_BYTES + pixels * PIXEL_BYTES
    bytes_b = bytes_f + r["pairs"] * 2 * PAIR_BYTES + pixels * (PIXEL_BYTES + 5 * 4)
    return dict(
        arith_f=flops_f / (gflops * 1e9),
        arith_b=flops_b / (gflops * 1e9),
        mem_f=bytes_f / (gbps * 1e9),
        mem_b=bytes_b / (gbps * 1e9),
    )


def bench(n, width, height, k_tile, backend, runs):
    buf, viewmat, intr = make_scene(n, width, height)
    kw = dict(width=width, height=height, k_tile=k_tile, backend=backend)
    fwd = jax.jit(lambda b: render(b, viewmat, intr, **kw))

    def loss(means, log_scales, quats, logit_opacities, colors):
        b = GaussianBuffer(means, log_scales, quats, logit_opacities, colors, buf.valid, buf.kf_id)
        out = render(b, viewmat, intr, **kw)
        return jnp.sum(out.colors**2) + 0.1 * jnp.sum(out.depths) + jnp.sum(out.alphas)

    args = (buf.means, buf.log_scales, buf.quats, buf.logit_opacities, buf.colors)
    grad = jax.jit(jax.grad(loss, argnums=(0, 1, 2, 3, 4)))
    out = fwd(buf)

    proj = project_gaussians(buf, viewmat, intr, width=width, height=height, near=0.01)
    bins = jax.jit(
        lambda p: bin_gaussians(
            p.means2d,
            p.radii,
            p.depths,
            p.extents,
            width=width,
            height=height,
            tile=16,
            block=BLOCK,
            k_tile=k_tile,
            max_pairs=64 * n,
        )
    )
    counts = np.asarray(bins(proj).counts)
    t_fwd, c_fwd = _times(lambda: fwd(buf), runs)
    t_bwd, c_bwd = _times(lambda: grad(*args), runs)
    return dict(
        pairs=int(np.minimum(counts, k_tile).sum()),
        all_pairs=int(counts.sum()),
        max_count=int(counts.max()),
        overflow=int(out.overflow),
        tiles=counts.size,
        visible=int((np.asarray(out.radii) > 0).sum()),
        t_fwd=t_fwd,
        t_bwd=t_bwd,
        c_fwd=c_fwd,
        c_bwd=c_bwd,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="reference", choices=BACKENDS)
    parser.add_argument("--sizes", default=None, help="WxHxN,... (default depends on --backend)")
    parser.add_argument("--k-tile", type=int, default=256)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument(
        "--baseline",
        default=None,
        choices=BACKENDS,
        help="also time this backend on the same scenes (default: reference when --backend is not)",
    )
    args = parser.parse_args()
    sizes = args.sizes or DEFAULT_SIZES.get(args.backend, "320x240x50000,640x320x200000")
    backends = [args.backend]
    baseline = args.baseline or ("reference" if args.backend != "reference" else None)
    if baseline and baseline != args.backend:
        backends.append(baseline)

    device = jax.devices()[0]
    print(f"jax {jax.__version__} on {device.platform} ({device.device_kind})")
    print(
        f"K_TILE = {args.k_tile}; flops per (pixel, Gaussian): fwd {FWD_FLOPS}, "
        f"fwd+bwd {FWD_FLOPS + BWD_FLOPS}; bytes per pair {PAIR_BYTES}, per pixel {PIXEL_BYTES}"
    )
    head = (
        f"{'backend':>18} {'W x H x N':>18} {'visible':>8} {'pairs<=K':>9} {'all pairs':>9} "
        f"{'overflow':>8} {'GFLOP/s':>7} {'GB/s':>6} | {'fwd ms':>7} {'arith':>6} {'mem':>6} | "
        f"{'bwd ms':>7} {'f+b ms':>7} {'cpu ms':>7} {'arith':>6} {'mem':>6}"
    )
    print(head)
    for size in sizes.split(","):
        width, height, n = (int(s) for s in size.split("x"))
        gf = matmul_gflops(args.runs)  # measured next to each size: the machine is shared
        bw = copy_gbps(args.runs)
        for backend in backends:
            r = bench(n, width, height, args.k_tile, backend, args.runs)
            fl = floors(r, width * height, gf, bw)
            print(
                f"{backend:>18} {size:>18} {r['visible']:>8} {r['pairs']:>9} {r['all_pairs']:>9} "
                f"{r['overflow']:>8} {gf:>7.0f} {bw:>6.1f} | {r['t_fwd'] * 1e3:>7.1f} "
                f"{r['t_fwd'] / fl['arith_f']:>6.1f} {r['t_fwd'] / fl['mem_f']:>6.1f} | "
                f"{(r['t_bwd'] - r['t_fwd']) * 1e3:>7.1f} {r['t_bwd'] * 1e3:>7.1f} "
                f"{r['c_bwd'] * 1e3:>7.1f} {r['t_bwd'] / fl['arith_b']:>6.1f} "
                f"{r['t_bwd'] / fl['mem_b']:>6.1f}",
                flush=True,
            )
    print(
        "ms = median wall clock; cpu ms = median process CPU time of fwd+bwd (all threads);"
        " arith / mem = wall time over the arithmetic / memory-bandwidth floor"
    )
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    print(f"peak resident memory of this process: {peak:.2f} GiB")


if __name__ == "__main__":
    main()
