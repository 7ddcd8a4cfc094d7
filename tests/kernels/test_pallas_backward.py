"""Pallas backward (interpret mode) vs jax.grad of the reference; vmap; determinism; mapping."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax
from pallas_scenes import (
    FIELDS,
    INTR,
    G,
    H,
    W,
    buffer,
    concat,
    gaussians,
    params_of,
    scene,
    viewmats,
    views_loss_grad,
)

from igslam_jax.mapping.project import project_gaussians

V = 2  # views under vmap

# Tolerances. Gradients are compared per field, relative to that field's largest entry:
# |g_pallas - g_ref| <= TOL * max|g_ref| + TOL * |g_ref|. Gaussians in the boundary band (centre
# within BAND_PX pixels of a tile edge, or 3 sqrt(lambda_max) within BAND_R of an integer, where
# a float32 rounding difference may move a pixel across a rect / threshold decision) get BAND_TOL.
TOL = 1e-4
BAND_TOL = 1e-2
BAND_PX = 0.05
BAND_R = 1e-3


def _zero_targets():
    return jnp.zeros((V, H, W, 3), jnp.float32), jnp.zeros((V, H, W), jnp.float32)


def _setup(seed=0):
    """A random scene (+ Gaussians behind the near plane), V views, and targets rendered from
    the same scene moved and recoloured (so the loss has non-trivial gradients)."""
    rng = np.random.default_rng(seed)
    fields = concat(scene("random", seed), gaussians(20, rng, z=(-1.0, -0.3)))
    mats = viewmats(V)
    moved = dict(fields)
    moved["means"] = fields["means"] + rng.normal(0, 0.02, fields["means"].shape)
    moved["colors"] = np.clip(fields["colors"] + rng.normal(0, 0.1, fields["colors"].shape), 0, 1)
    tb = buffer(moved)
    zeros = jnp.zeros((V, G, 2), jnp.float32)
    (_, out), _ = views_loss_grad(params_of(tb), zeros, tb, mats, _zero_targets(), "reference")
    return buffer(fields), mats, (out.colors, out.depths)


def _band(buf, mats):
    """(G,) bool Gaussians near a tile edge or a radius rounding step in any of the views."""
    band = np.zeros(G, bool)
    for m in mats:
        proj = project_gaussians(
            buf, m, jnp.asarray(INTR, jnp.float32), width=W, height=H, near=0.01
        )
        p = np.asarray(proj.means2d, np.float64) - 0.5  # the rects' integer-centre convention
        r = np.asarray(proj.radii, np.float64)[:, None]
        for edge in (p - r, p + r + 15):  # rect bounds floor(edge / 16)
            band |= (np.abs(edge / 16 - np.round(edge / 16)) * 16 < BAND_PX).any(1)
        qa, qb, qc = np.asarray(proj.conics, np.float64).T
        det = qa * qc - qb * qb
        a, c, b = qc / det, qa / det, -qb / det  # Sigma2D = conic^-1
        mid = 0.5 * (a + c)
        r3 = 3 * np.sqrt(mid + np.sqrt(np.maximum(0.1, mid * mid - (a * c - b * b))))
        band |= np.abs(r3 - np.round(r3)) < BAND_R
    return band & np.asarray(buf.valid)


def _compare(g_pal, g_ref, band):
    g_pal, g_ref = np.asarray(g_pal), np.asarray(g_ref)
    scale = np.abs(g_ref).max()
    err = np.abs(g_pal - g_ref) - TOL * np.abs(g_ref)
    per_g = err.reshape(err.shape[0], -1).max(-1) if err.ndim > 1 else err
    assert (per_g[~band] <= TOL * scale).all(), (per_g[~band].max(), scale)
    assert (per_g[band] <= BAND_TOL * scale).all()
    return per_g.max() / scale


def test_gradients_match_reference():
    buf, mats, targets = _setup()
    zeros = jnp.zeros((V, G, 2), jnp.float32)
    (l_ref, o_ref), (gp_ref, go_ref) = views_loss_grad(
        params_of(buf), zeros, buf, mats, targets, "reference"
    )
    (l_pal, o_pal), (gp_pal, go_pal) = views_loss_grad(
        params_of(buf), zeros, buf, mats, targets, "pallas"
    )
    # Forward values under vmap (V views).
    assert o_pal.colors.shape == (V, H, W, 3)
    np.testing.assert_allclose(o_pal.colors, o_ref.colors, atol=1e-5)
    np.testing.assert_allclose(o_pal.alphas, o_ref.alphas, atol=1e-5)
    np.testing.assert_allclose(o_pal.depths, o_ref.depths, atol=1e-5 * float(o_ref.depths.max()))
    np.testing.assert_array_equal(o_pal.touched, o_ref.touched)
    np.testing.assert_allclose(l_pal, l_ref, rtol=1e-6)

    band = _band(buf, mats)
    assert band.mean() < 0.1
    worst = {k: _compare(gp_pal[k], gp_ref[k], band) for k in FIELDS}
    # means2d offsets: per view, per Gaussian (the densification statistic).
    for v in range(V):
        worst[f"offsets[{v}]"] = _compare(go_pal[v], go_ref[v], band)
    assert max(worst.values()) < TOL
    assert all(np.abs(np.asarray(gp_ref[k])).max() > 0 for k in FIELDS)
    # Culled (behind the near plane in every view) and free slots get exactly zero gradient.
    for k in FIELDS:
        np.testing.assert_array_equal(np.asarray(gp_pal[k])[150:], 0.0)

    # Deterministic: a second run is bitwise identical.
    _, (gp_again, _) = views_loss_grad(params_of(buf), zeros, buf, mats, targets, "pallas")
    for k in FIELDS:
        np.testing.assert_array_equal(gp_again[k], gp_pal[k])


def test_mapping_steps_agree():
    """A few gradient-descent steps of the mapping loss with both backends stay together."""
    buf, mats, targets = _setup(seed=1)
    zeros = jnp.zeros((V, G, 2), jnp.float32)
    opt = optax.sgd(1e-3)
    runs = {}
    for backend in ("reference", "pallas"):
        params = params_of(buf)
        state = opt.init(params)
        losses = []
        for _ in range(3):
            (loss, _), (grads, _) = views_loss_grad(params, zeros, buf, mats, targets, backend)
            updates, state = opt.update(grads, state)
            params = optax.apply_updates(params, updates)
            losses.append(float(loss))
        runs[backend] = params, losses
    (p_ref, l_ref), (p_pal, l_pal) = runs["reference"], runs["pallas"]
    assert l_ref[-1] < l_ref[0]  # the steps do optimise
    np.testing.assert_allclose(l_pal, l_ref, rtol=1e-5)
    for k in FIELDS:
        a, b = np.asarray(p_pal[k]), np.asarray(p_ref[k])
        np.testing.assert_allclose(a, b, atol=1e-5 * np.abs(b).max() + 1e-7, err_msg=k)
    assert jax.tree_util.tree_all(
        jax.tree_util.tree_map(lambda x: bool(jnp.all(jnp.isfinite(x))), p_pal)
    )
