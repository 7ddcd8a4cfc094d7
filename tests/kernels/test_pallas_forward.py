"""Pallas forward (interpret mode) vs the reference backend and the brute-force oracle."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pallas_scenes import (
    INTR,
    RENDER_KW,
    G,
    H,
    W,
    buffer,
    concat,
    gaussians,
    oracle,
    render_one,
    scene,
)

from igslam_jax.config import load_config
from igslam_jax.mapping.binning import sort_pairs
from igslam_jax.mapping.mapper import _render_kw
from igslam_jax.mapping.project import project_gaussians
from igslam_jax.mapping.render import render

CASES = ("random", "empty_tiles", "saturated_tile", "over_k", "invalid", "behind_near")


def _tile_counts(buf, max_pairs=None):
    """(n_tiles,) covering counts, or the pairs kept per tile in a buffer of max_pairs."""
    proj = project_gaussians(
        buf, jnp.eye(4), jnp.asarray(INTR, jnp.float32), width=W, height=H, near=0.01
    )
    pairs = sort_pairs(
        proj.means2d,
        proj.radii,
        proj.depths,
        width=W,
        height=H,
        tile=16,
        max_pairs=max_pairs or 8 * G,
    )
    return np.asarray(pairs.counts if max_pairs is None else np.diff(pairs.start))


@pytest.mark.parametrize("case", CASES)
def test_forward_matches_reference(case):
    fields = scene(case)
    buf = buffer(fields)
    ref, pal = render_one(buf, "reference"), render_one(buf, "pallas")
    assert int(ref.overflow) == 0 and int(pal.overflow) == 0
    for name in ("colors", "alphas"):
        np.testing.assert_allclose(getattr(pal, name), getattr(ref, name), atol=1e-5, err_msg=name)
    np.testing.assert_allclose(pal.depths, ref.depths, atol=1e-5 * float(ref.depths.max()) + 1e-7)
    np.testing.assert_array_equal(pal.touched, ref.touched)
    np.testing.assert_array_equal(pal.radii, ref.radii)
    np.testing.assert_array_equal(pal.means2d, ref.means2d)

    # The independent oracle (float64, per pixel, no candidate lists).
    color, depth, alpha, touched = oracle(fields)
    np.testing.assert_allclose(pal.colors, color, atol=1e-5)
    np.testing.assert_allclose(pal.alphas, alpha, atol=1e-5)
    np.testing.assert_allclose(pal.depths, depth, atol=1e-5 * depth.max() + 1e-7)
    np.testing.assert_array_equal(np.asarray(pal.touched)[: len(touched)], touched)

    # Each case exercises what it is named after.
    counts = _tile_counts(buf).reshape(2, 3)
    alpha_np = np.asarray(pal.alphas)
    if case == "empty_tiles":
        assert (counts[:, 2] == 0).all() and (alpha_np[:, 32:] == 0).all()
        assert (counts[:, 0] > 0).all()
    if case == "saturated_tile":
        assert (1.0 - alpha_np[:16, 16:32] < 1e-3).mean() > 0.9  # T < 1e-3: early exit reached
    if case == "over_k":
        assert counts[0, 0] > 160  # far more records than chunks of 16 / a K of 128
    if case in ("invalid", "behind_near"):
        clean = render_one(buffer({k: v[:150] for k, v in fields.items()}), "pallas")
        np.testing.assert_array_equal(pal.colors, clean.colors)
        np.testing.assert_array_equal(pal.touched, clean.touched)
    if case != "empty_tiles":
        assert alpha_np.max() > 0.5


def test_mapper_config_selects_pallas():
    cfg = load_config(None, ["mapping.backend=pallas", f"mapping.k_tile={G}"])
    kw = _render_kw(cfg.mapping, H, W)  # what the mapper passes to render
    assert kw["backend"] == "pallas"
    buf = buffer(scene("random"))
    out = render(buf, jnp.eye(4), jnp.asarray(INTR, jnp.float32), **kw)
    np.testing.assert_allclose(out.colors, render_one(buf, "reference").colors, atol=1e-5)


def test_auto_backend_is_reference_on_cpu():
    # chosen when lowering (test_pallas_lowering.py checks the GPU side)
    buf = buffer(scene("random"))
    auto = render_one(buf, "auto")
    expect = render_one(buf, "reference" if jax.default_backend() == "cpu" else "pallas")
    np.testing.assert_array_equal(auto.colors, expect.colors)


def test_pair_capacity_overflow_reported():
    # E_CAP 20 below the scene's pairs: the 20 farthest pairs (all in tile column 0) are dropped
    # and the tiles that lost some are counted; the other tiles render as with room for all.
    rng = np.random.default_rng(5)
    near = gaussians(100, rng, z=(1.5, 2.5))
    far = gaussians(40, rng, u=(4, 12), z=(5.0, 6.0), sigma=(0.01, 0.02))
    buf = buffer(concat(near, far))
    e_cap = int(_tile_counts(buf).sum()) - 20
    full = render_one(buf, "pallas")
    small = render(
        buf,
        jnp.eye(4),
        jnp.asarray(INTR, jnp.float32),
        backend="pallas",
        max_pairs=e_cap,
        **RENDER_KW,
    )
    lost = _tile_counts(buf, e_cap) < _tile_counts(buf)
    assert 0 < int(small.overflow) == int(lost.sum()) and int(full.overflow) == 0
    assert (~lost).any() and (lost.reshape(2, 3)[:, 1:] == 0).all()
    ok = np.repeat(np.repeat(~lost.reshape(2, 3), 16, 0), 16, 1)[:H, :W]
    np.testing.assert_array_equal(np.asarray(small.colors)[ok], np.asarray(full.colors)[ok])
    assert not np.array_equal(np.asarray(small.colors)[~ok], np.asarray(full.colors)[~ok])
