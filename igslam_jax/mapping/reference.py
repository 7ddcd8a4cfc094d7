"""Pure-jnp block compositor (the `reference` backend: the CPU default and the kernels' oracle).

Blocks (the renderer passes 8 x 8 pixel blocks, each with its K front-to-back candidates) are
sorted by candidate count and composited in equal groups of at most GROUP_PIXELS pixels
(`lax.map` over groups, padded as little as that many groups allow: 160 x 120 has 300 blocks, 3
groups of 100 rather than 128 + 128 + 44 padded to 128, whose padding costs more than the
sorting saves), one `lax.scan` step per candidate slot k, each step updating the
(blocks, P) per-pixel state exactly as Inria's per-pixel loop does: alpha = min(0.99,
o exp(power)); skip if power > 0 or alpha < 1/255; stop (without compositing) once
T (1 - alpha) < 1e-4. The scans carry
per-pixel state only; the backward scan also emits two (K, blocks, P) arrays per group (up to
GROUP_PIXELS x K floats each).

Gradients: `composite` has a `custom_vjp` whose backward is a second front-to-back scan using
the closed-form per-pixel gradients of alpha compositing (with w_k = alpha_k T_k and
behind_k = sum_{j>k} w_j (g_C . c_j + g_D z_j): dL/dalpha_k = T_k (g_C . c_k + g_D z_k) -
(behind_k - g_A T_final) / (1 - alpha_k); it needs only the forward outputs C, D, T_final), so
reverse mode costs about two forward passes instead of autodiff's residual stacks. The alpha
clamp gets its true derivative (zero where o exp(power) > 0.99, as gsplat; Inria passes it
straight through). `composite_autodiff` is the same forward without the custom rule:
forward-mode capable, used to test the custom backward. Both scans must stay reverse-
differentiable (static trip counts): the decay gradient of experiments/grad_through_pipeline.py
differentiates through mapping steps, i.e. through this backward. So the forward scan stops
early with static trip counts: it runs in chunks of SLOT_CHUNK slots, each under a `lax.cond`
that skips it once the group's fullest block has no candidate left (on the `igslam run` map the
three groups need 256, ~100 and ~75 of 256 slots, so about a third of the forward work goes;
docs/benchmarks.md, "Rasterizer"), outputs bit-identical. The backward scan stays whole (see
`_skipping_scan`).

Two layouts make this fast on XLA:CPU (together they about halve the compositor's
forward+backward at 320 x 240 / 50k Gaussians; experiments/bench_render.py):
- software pipelining: step k gets slot k's alpha (backward: its masked Gaussian factor) in the
  carry and computes slot k+1's. A loop-carried value is materialised once; computed inside the
  step, XLA re-derived it inside every fusion reading it (each colour channel, each pixel sum).
- the backward scan emits, per (slot, pixel), the blending weight w and dL/draw * gauss; the
  per-candidate sums over the block's pixels then are two matmuls: against the block-local pixel
  moments (1, x, y, x², xy, y²) (dx = X - x with X the centre relative to the block corner, so
  sum q dx² = X² sum q - 2 X sum q x + sum q x²) and against the output cotangents. Reductions
  over 64 pixels inside the scan cost more than all the rest of the step.

Candidate features (last axis of `feats`, F = 10): mean x, mean y, conic qa, qb, qc, opacity,
r, g, b, depth.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax

from igslam_jax.mapping.project import ALPHA_MIN

ALPHA_MAX = 0.99
T_MIN = 1e-4
GROUP_PIXELS = 8192  # pixels composited together per scan; keeps the per-step state in cache
SLOT_CHUNK = 32  # forward scan: slots per chunk skipped once the group's candidates are done


def _alpha(f: jax.Array, gauss: jax.Array) -> jax.Array:
    """(T, P) alpha from `_gauss` (0 where skipped). f: (T, F) candidate features."""
    return jnp.minimum(ALPHA_MAX, f[:, 5, None] * gauss)


def _gauss(f: jax.Array, valid: jax.Array, px: jax.Array, py: jax.Array) -> jax.Array:
    """(T, P) exp(power) where the candidate is composited-eligible, 0 where it is skipped.

    Args:
        f: (T, F) candidate features; valid: (T,) bool; px, py: (T, P) pixel centres.
    """
    dx = f[:, 0, None] - px
    dy = f[:, 1, None] - py
    power = -0.5 * (f[:, 2, None] * dx * dx + f[:, 4, None] * dy * dy) - f[:, 3, None] * dx * dy
    gauss = jnp.exp(jnp.minimum(power, 0.0))
    used = valid[:, None] & (power <= 0.0) & (_alpha(f, gauss) >= ALPHA_MIN)
    return jnp.where(used, gauss, 0.0)


def _slots(feats: jax.Array, valid: jax.Array):
    """Slot-major scan inputs: slot k's (K, T, F) features, and slot k+1's features / validity."""
    f, v = jnp.moveaxis(feats, 1, 0), jnp.moveaxis(valid, 1, 0)
    nxt = tuple(jnp.concatenate([a[1:], jnp.zeros_like(a[:1])]) for a in (f, v))
    return f, v, (f,) + nxt


def _pixels(origins: jax.Array, local: jax.Array):
    """(T, P) pixel-centre x and y from block corners (T, 2) and local centres (P, 2)."""
    return origins[:, None, 0] + local[None, :, 0], origins[:, None, 1] + local[None, :, 1]


def _skipping_scan(step, init, xs, n_live: jax.Array, empty):
    """`lax.scan(step, init, xs)` over the slots in chunks of SLOT_CHUNK, a chunk starting at or
    after `n_live` skipped (`lax.cond`: carry unchanged, outputs `empty(chunk_length)`).

    Only the forward scan uses it: under `lax.cond` the backward scan's stacked (K, T, P) outputs
    made each executed slot ~1.35x dearer, which cancelled the skipped slots.
    """
    k = jax.tree_util.tree_leaves(xs)[0].shape[0]
    c = min(SLOT_CHUNK, k)
    pad = -k % c
    xs = jax.tree_util.tree_map(
        lambda a: jnp.pad(a, [(0, pad)] + [(0, 0)] * (a.ndim - 1)).reshape(-1, c, *a.shape[1:]), xs
    )

    def chunk(carry, args):
        start, x = args
        return lax.cond(
            start < n_live, lambda cr: lax.scan(step, cr, x), lambda cr: (cr, empty(c)), carry
        )

    carry, ys = lax.scan(chunk, init, (jnp.arange(0, k + pad, c), xs))
    return carry, jax.tree_util.tree_map(lambda a: a.reshape(-1, *a.shape[2:])[:k], ys)


def _forward(feats, valid, origins, local, inside):
    px, py = _pixels(origins, local)
    f, v, xs = _slots(feats, valid)

    def step(carry, xs):
        trans, alive, cols, gauss = carry
        fk, f_next, v_next = xs
        alpha = _alpha(fk, gauss)
        t_next = trans * (1.0 - alpha)
        keep = alive & (t_next >= T_MIN)
        w = jnp.where(keep, alpha * trans, 0.0)
        cols = cols + w[None] * fk[:, 6:10].T[:, :, None]
        touched = jnp.sum(keep & (alpha > 0.0) & inside, axis=1, dtype=jnp.int32)
        carry = (jnp.where(keep, t_next, trans), keep, cols, _gauss(f_next, v_next, px, py))
        return carry, touched

    init = (
        jnp.ones_like(px),
        jnp.ones(px.shape, bool),
        jnp.zeros((4, *px.shape), px.dtype),
        _gauss(f[0], v[0], px, py),
    )
    n_live = jnp.max(jnp.sum(valid, 1, dtype=jnp.int32))  # candidates are a prefix of the K slots
    empty = lambda c: jnp.zeros((c, px.shape[0]), jnp.int32)  # noqa: E731
    (trans, _, cols, _), touched = _skipping_scan(step, init, xs, n_live, empty)
    return jnp.moveaxis(cols[:3], 0, -1), cols[3], 1.0 - trans, jnp.moveaxis(touched, 0, 1)


def composite_autodiff(feats, valid, origins, local, inside):
    """Composite every block over its candidates (plain autodiff; see module docstring).

    Args:
        feats: (T, K, F) candidate features, front to back per block.
        valid: (T, K) bool real candidates.
        origins: (T, 2) top-left pixel corner (x, y) of each block.
        local: (P, 2) pixel centres relative to the block corner (the same for every block).
        inside: (T, P) bool pixel lies in the image (only counts towards `touched`).

    Returns:
        color (T, P, 3), depth (T, P), alpha (T, P), touched (T, K) int32 pixels composited.
    """
    return _forward(feats, valid, origins, local, inside)


@jax.custom_vjp
def composite(feats, valid, origins, local, inside):
    """`composite_autodiff` with the hand-written backward scan (same arguments and results)."""
    return _forward(feats, valid, origins, local, inside)


def _composite_fwd(feats, valid, origins, local, inside):
    color, depth, alpha, touched = _forward(feats, valid, origins, local, inside)
    return (color, depth, alpha, touched), (feats, valid, origins, local, color, depth, alpha)


def _composite_bwd(res, cts):
    feats, valid, origins, local, color_f, depth_f, alpha_f = res
    g_color, g_depth, g_alpha, _ = cts
    px, py = _pixels(origins, local)
    f, v, xs = _slots(feats, valid)
    g4 = jnp.concatenate([jnp.moveaxis(g_color, -1, 0), g_depth[None]])  # (4, T, P)
    g_trans_f = g_alpha * (1.0 - alpha_f)  # dA/dalpha_k = T_final / (1 - alpha_k)
    # rest = g_C . (C - S_k) + g_D (D - SD_k): the cotangent-weighted colour/depth behind k.
    rest0 = jnp.sum(g_color * color_f, -1) + g_depth * depth_f

    def step(carry, xs):
        trans, alive, rest, gauss = carry
        fk, f_next, v_next = xs
        raw = fk[:, 5, None] * gauss
        alpha = jnp.minimum(ALPHA_MAX, raw)
        t_next = trans * (1.0 - alpha)
        keep = alive & (t_next >= T_MIN)
        w = jnp.where(keep, alpha * trans, 0.0)
        e = sum(g4[c] * fk[:, 6 + c, None] for c in range(4))
        rest = rest - w * e
        d_alpha = trans * e - (rest - g_trans_f) / (1.0 - alpha)
        d_raw = jnp.where(keep & (raw < ALPHA_MAX), d_alpha, 0.0) * gauss  # dL/d(o gauss) gauss
        carry = (jnp.where(keep, t_next, trans), keep, rest, _gauss(f_next, v_next, px, py))
        return carry, (w, d_raw)

    init = (jnp.ones_like(px), jnp.ones(px.shape, bool), rest0, _gauss(f[0], v[0], px, py))
    _, (w, d_raw) = lax.scan(step, init, xs)  # (K, T, P) each
    lx, ly = local[:, 0], local[:, 1]
    moments = jnp.stack([jnp.ones_like(lx), lx, ly, lx * lx, lx * ly, ly * ly], -1)  # (P, 6)
    m0, mx, my, mxx, mxy, myy = jnp.einsum("ktp,pm->mkt", d_raw, moments)  # (K, T) each
    sums_c = jnp.einsum("ktp,ctp->ktc", w, g4)  # (K, T, 4) colour and depth gradients
    x = f[..., 0] - origins[None, :, 0]  # (K, T) centre relative to the block corner
    y = f[..., 1] - origins[None, :, 1]
    o, qa, qb, qc = f[..., 5], f[..., 2], f[..., 3], f[..., 4]
    s_x = o * (x * m0 - mx)  # sum over pixels of dL/dpower * dx
    s_y = o * (y * m0 - my)
    s_xx = o * (x * x * m0 - 2.0 * x * mx + mxx)
    s_xy = o * (x * y * m0 - x * my - y * mx + mxy)
    s_yy = o * (y * y * m0 - 2.0 * y * my + myy)
    geom = [-(qa * s_x + qb * s_y), -(qb * s_x + qc * s_y), -0.5 * s_xx, -s_xy, -0.5 * s_yy, m0]
    grads = jnp.concatenate([jnp.stack(geom, -1), sums_c], -1)  # (K, T, F)
    return jnp.moveaxis(grads, 0, 1), None, None, None, None


composite.defvjp(_composite_fwd, _composite_bwd)


def composite_tiles(feats, valid, origins, local, inside, *, autodiff: bool = False):
    """`composite` (or `composite_autodiff`) over equal groups of <= GROUP_PIXELS pixels; same shapes.

    Blocks are grouped in order of decreasing candidate count, so that the forward scan of all
    but the fullest group stops early (`_skipping_scan`)."""
    fn = composite_autodiff if autodiff else composite
    n_t = feats.shape[0]
    n_g = -(-n_t // max(1, GROUP_PIXELS // local.shape[0]))
    group = -(-n_t // n_g)  # balanced groups: the least padding for n_g groups
    pad = n_g * group - n_t
    order = jnp.argsort(-jnp.sum(valid, 1, dtype=jnp.int32), stable=True)

    def grouped(a):
        a = jnp.pad(a[order], [(0, pad)] + [(0, 0)] * (a.ndim - 1))
        return a.reshape(n_g, group, *a.shape[1:])

    def one(x):
        f, v, o, i = x
        return fn(f, v, o, local, i)

    outs = lax.map(one, tuple(grouped(a) for a in (feats, valid, origins, inside)))
    inverse = jnp.argsort(order)
    return tuple(o.reshape(n_g * group, *o.shape[2:])[:n_t][inverse] for o in outs)
