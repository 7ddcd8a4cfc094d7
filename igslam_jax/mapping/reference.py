"""Pure-jnp tile compositor (the `reference` backend; specs/mapping.md 2.5, 3.1, 4.3).

Tiles (the renderer passes 8 x 8 blocks) are composited in groups of GROUP_PIXELS pixels
(`lax.map` over groups), one `lax.scan` step per candidate slot k (front to back), each step
updating the (tiles, P) per-pixel state exactly as Inria's per-pixel loop does:
alpha = min(0.99, o exp(power)); skip if power > 0 or alpha < 1/255; stop (without compositing)
once T (1 - alpha) < 1e-4. Only per-pixel state lives in memory, never (tiles, K, P).

Gradients: `composite` has a `custom_vjp` whose backward is a second front-to-back scan using
the closed forms of specs/mapping.md 3.1 (it needs only the forward outputs C, D, T_final), so
reverse mode costs about two forward passes instead of autodiff's residual stacks (measured
~5x slower at 320 x 240). The alpha clamp gets its true derivative (zero where
o exp(power) > 0.99, as gsplat; Inria passes it straight through). `composite_autodiff` is the
same forward without the custom rule: forward-mode capable, used to test the custom backward.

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
N_FEATS = 10  # candidate feature layout, see the module docstring
GROUP_PIXELS = 8192  # pixels composited together per scan; keeps the per-step state in cache


def _alpha(f: jax.Array, valid: jax.Array, px: jax.Array, py: jax.Array):
    """Per-pixel alpha of one candidate per tile.

    Args:
        f: (T, F) candidate features; valid: (T,) bool; px, py: (T, P) pixel centres.

    Returns:
        dx, dy, gauss, raw (= o * gauss), alpha (0 where skipped), used mask; all (T, P).
    """
    dx = f[:, 0, None] - px
    dy = f[:, 1, None] - py
    qa, qb, qc, o = f[:, 2, None], f[:, 3, None], f[:, 4, None], f[:, 5, None]
    power = -0.5 * (qa * dx * dx + qc * dy * dy) - qb * dx * dy
    gauss = jnp.exp(jnp.minimum(power, 0.0))
    raw = o * gauss
    alpha = jnp.minimum(ALPHA_MAX, raw)
    used = valid[:, None] & (power <= 0.0) & (alpha >= ALPHA_MIN)
    return dx, dy, gauss, raw, jnp.where(used, alpha, 0.0), used


def _scan_inputs(feats: jax.Array, valid: jax.Array):
    """Slot-major scan inputs: (K, T, F) features and (K, T) validity."""
    return jnp.moveaxis(feats, 1, 0), jnp.moveaxis(valid, 1, 0)


def _init_state(n_t: int, n_p: int, dtype):
    """Front-to-back state: T (T, P), alive (T, P), colour sums (3, T, P), depth sum (T, P)."""
    return (
        jnp.ones((n_t, n_p), dtype),
        jnp.ones((n_t, n_p), bool),
        jnp.zeros((3, n_t, n_p), dtype),
        jnp.zeros((n_t, n_p), dtype),
    )


def _forward(feats: jax.Array, valid: jax.Array, pix: jax.Array, inside: jax.Array):
    px, py = pix[..., 0], pix[..., 1]

    def step(carry, xs):
        trans, alive, color, depth = carry
        f, v = xs
        _, _, _, _, alpha, used = _alpha(f, v, px, py)
        t_next = trans * (1.0 - alpha)
        keep = alive & (t_next >= T_MIN)
        w = jnp.where(keep, alpha * trans, 0.0)
        color = color + w[None] * f[:, 6:9].T[:, :, None]
        depth = depth + w * f[:, 9, None]
        touched = jnp.sum(keep & used & inside, axis=1, dtype=jnp.int32)
        return (jnp.where(keep, t_next, trans), keep, color, depth), touched

    init = _init_state(feats.shape[0], px.shape[1], feats.dtype)
    (trans, _, color, depth), touched = lax.scan(step, init, _scan_inputs(feats, valid))
    return jnp.moveaxis(color, 0, -1), depth, 1.0 - trans, jnp.moveaxis(touched, 0, 1)


def composite_autodiff(feats, valid, pix, inside):
    """Composite every tile over its candidates (plain autodiff; see module docstring).

    Args:
        feats: (T, K, F) candidate features, front to back per tile.
        valid: (T, K) bool real candidates.
        pix: (T, P, 2) pixel centres of each tile.
        inside: (T, P) bool pixel lies in the image (only counts towards `touched`).

    Returns:
        color (T, P, 3), depth (T, P), alpha (T, P), touched (T, K) int32 pixels composited.
    """
    return _forward(feats, valid, pix, inside)


@jax.custom_vjp
def composite(feats, valid, pix, inside):
    """`composite_autodiff` with the hand-written backward scan (same arguments and results)."""
    return _forward(feats, valid, pix, inside)


def _composite_fwd(feats, valid, pix, inside):
    color, depth, alpha, touched = _forward(feats, valid, pix, inside)
    return (color, depth, alpha, touched), (feats, valid, pix, color, depth, alpha)


def _composite_bwd(res, cts):
    feats, valid, pix, color_f, depth_f, alpha_f = res
    g_color, g_depth, g_alpha, _ = cts
    px, py = pix[..., 0], pix[..., 1]
    g_color = jnp.moveaxis(g_color, -1, 0)  # (3, T, P)
    g_trans_f = g_alpha * (1.0 - alpha_f)  # dA/dalpha_k = T_final / (1 - alpha_k)
    # rest = g_C . (C - S_k) + g_D (D - SD_k): the cotangent-weighted colour/depth behind k.
    rest0 = jnp.sum(g_color * jnp.moveaxis(color_f, -1, 0), 0) + g_depth * depth_f

    def step(carry, xs):
        trans, alive, rest = carry
        f, v = xs
        dx, dy, gauss, raw, alpha, used = _alpha(f, v, px, py)
        t_next = trans * (1.0 - alpha)
        keep = alive & (t_next >= T_MIN)
        comp = keep & used
        w = jnp.where(comp, alpha * trans, 0.0)
        e = jnp.sum(g_color * f[:, 6:9].T[:, :, None], 0) + g_depth * f[:, 9, None]
        rest = rest - w * e
        d_alpha = trans * e - (rest - g_trans_f) / (1.0 - alpha)
        d_raw = jnp.where(comp & (raw < ALPHA_MAX), d_alpha, 0.0)
        q = d_raw * f[:, 5, None] * gauss  # dL/dpower
        sums = jnp.sum(
            jnp.stack(
                [q * dx, q * dy, q * dx * dx, q * dx * dy, q * dy * dy, d_raw * gauss]
                + [w * g_color[c] for c in range(3)]
                + [w * g_depth]
            ),
            axis=-1,
        )  # (F, T): partial sums over the tile's pixels
        qa, qb, qc = f[:, 2], f[:, 3], f[:, 4]
        grads = jnp.concatenate(
            [
                jnp.stack(
                    [
                        -(qa * sums[0] + qb * sums[1]),
                        -(qb * sums[0] + qc * sums[1]),
                        -0.5 * sums[2],
                        -sums[3],
                        -0.5 * sums[4],
                    ],
                    -1,
                ),
                sums[5:].T,
            ],
            -1,
        )  # (T, F)
        return (jnp.where(keep, t_next, trans), keep, rest), grads

    init = (jnp.ones_like(px), jnp.ones(px.shape, bool), rest0)
    _, grads = lax.scan(step, init, _scan_inputs(feats, valid))
    return jnp.moveaxis(grads, 0, 1), None, None, None


composite.defvjp(_composite_fwd, _composite_bwd)


def composite_tiles(feats, valid, pix, inside, *, autodiff: bool = False):
    """`composite` (or `composite_autodiff`) over groups of GROUP_PIXELS pixels; same shapes."""
    fn = composite_autodiff if autodiff else composite
    n_t = feats.shape[0]
    group = max(1, min(GROUP_PIXELS // pix.shape[1], n_t))
    n_g = -(-n_t // group)
    pad = n_g * group - n_t

    def grouped(a):
        a = jnp.pad(a, [(0, pad)] + [(0, 0)] * (a.ndim - 1))
        return a.reshape(n_g, group, *a.shape[1:])

    outs = lax.map(lambda x: fn(*x), tuple(grouped(a) for a in (feats, valid, pix, inside)))
    return tuple(o.reshape(n_g * group, *o.shape[2:])[:n_t] for o in outs)
