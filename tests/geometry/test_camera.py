"""Pinhole camera: grid convention, project/unproject, gradients, intrinsics rules."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from igslam_jax.config import CameraConfig
from igslam_jax.geometry import camera

INTR = np.array([517.3, 516.5, 318.6, 255.3])


def test_pixel_grid_is_column_row():
    g = camera.pixel_grid(3, 5)
    assert g.shape == (3, 5, 2) and g.dtype == jnp.float32
    rows, cols = np.mgrid[0:3, 0:5]
    np.testing.assert_array_equal(g[..., 0], cols)
    np.testing.assert_array_equal(g[..., 1], rows)


def test_unproject_matches_formula_and_project_inverts(x64):
    rng = np.random.default_rng(0)
    coords = rng.uniform(0, 640, size=(7, 2))
    disps = rng.uniform(0.1, 2.0, size=(7,))
    X = camera.unproject(jnp.asarray(coords), jnp.asarray(disps), jnp.asarray(INTR))
    fx, fy, cx, cy = INTR
    ref = np.stack([(coords[:, 0] - cx) / fx, (coords[:, 1] - cy) / fy, np.ones(7), disps], -1)
    np.testing.assert_allclose(X, ref, atol=1e-14)
    # 1e-10 px: float64 round trips, homogeneous and metric.
    np.testing.assert_allclose(camera.project(X, jnp.asarray(INTR)), coords, atol=1e-10)
    P = camera.unproject_points(jnp.asarray(coords), jnp.asarray(1.0 / disps), jnp.asarray(INTR))
    np.testing.assert_allclose(P[:, 2], 1.0 / disps, atol=1e-14)
    np.testing.assert_allclose(P, X[:, :3] / disps[:, None], atol=1e-12)
    np.testing.assert_allclose(camera.project(P, jnp.asarray(INTR)), coords, atol=1e-10)


def test_unproject_broadcasts_grid_against_batched_disps():
    g = camera.pixel_grid(2, 3)
    X = camera.unproject(g, jnp.ones((4, 2, 3)), jnp.asarray(INTR, jnp.float32))
    assert X.shape == (4, 2, 3, 4)
    np.testing.assert_allclose(
        camera.project(X, jnp.asarray(INTR, jnp.float32)),
        np.broadcast_to(g, (4, 2, 3, 2)),
        atol=1e-4,
    )


def test_gradients_match_finite_differences(x64):
    rng = np.random.default_rng(1)
    X = jnp.asarray(rng.normal(size=(5, 3)) + np.array([0, 0, 3.0]))
    coords = jnp.asarray(rng.uniform(0, 100, size=(5, 2)))
    disps = jnp.asarray(rng.uniform(0.2, 2.0, size=(5,)))
    intr = jnp.asarray(INTR)
    check_grads(jax.jit(camera.project), (X, intr), order=1, modes=("fwd", "rev"))
    check_grads(jax.jit(camera.unproject), (coords, disps, intr), order=1, modes=("fwd", "rev"))
    check_grads(
        jax.jit(camera.unproject_points), (coords, 1.0 / disps, intr), order=1, modes=("fwd", "rev")
    )


@pytest.mark.parametrize(
    "cam",
    [
        CameraConfig(
            H=480,
            W=640,
            fx=577.59,
            fy=578.73,
            cx=318.91,
            cy=242.68,
            H_out=240,
            W_out=320,
            H_edge=8,
            W_edge=16,
        ),
        CameraConfig(H=680, W=1200, fx=600.0, fy=600.0, cx=599.5, cy=339.5, H_out=320, W_out=640),
        CameraConfig(),
    ],
)
def test_resize_crop_intrinsics_agrees_with_config(cam):
    raw = jnp.asarray([cam.fx, cam.fy, cam.cx, cam.cy], jnp.float32)
    out = camera.resize_crop_intrinsics(
        raw,
        (cam.H, cam.W),
        (cam.H_out + 2 * cam.H_edge, cam.W_out + 2 * cam.W_edge),
        (cam.H_edge, cam.W_edge),
    )
    np.testing.assert_allclose(out, cam.intrinsics_out(), rtol=1e-6)


def test_resize_crop_keeps_a_world_point_on_the_same_content():
    """A point projecting to raw pixel (x, y) lands at (x·sx − W_edge, y·sy − H_edge)."""
    raw = jnp.asarray(INTR)
    out = camera.resize_crop_intrinsics(raw, (480, 640), (256, 352), (8, 16))
    P = jnp.array([[0.3, -0.2, 2.0], [-1.0, 0.5, 4.0]])
    u_raw = camera.project(P, raw)
    expected = u_raw * jnp.array([352 / 640, 256 / 480]) - jnp.array([16.0, 8.0])
    np.testing.assert_allclose(camera.project(P, out), expected, rtol=1e-5)


def test_scale_and_grid_intrinsics():
    intr = jnp.asarray(INTR, jnp.float32)
    np.testing.assert_allclose(
        camera.scale_intrinsics(intr, 0.5, 2.0), INTR * [0.5, 2.0, 0.5, 2.0], rtol=1e-6
    )
    np.testing.assert_allclose(camera.grid_intrinsics(intr), INTR / 8, rtol=1e-6)
    np.testing.assert_allclose(camera.grid_intrinsics(intr, factor=4), INTR / 4, rtol=1e-6)
    # Jittable with traced scale factors, batched intrinsics.
    batched = jnp.stack([intr, 2 * intr])
    out = jax.jit(camera.scale_intrinsics)(batched, 0.5, 0.25)
    np.testing.assert_allclose(out[1], 2 * INTR * [0.5, 0.25, 0.5, 0.25], rtol=1e-6)
    assert camera.scale_intrinsics(intr, 0.5, 2.0).dtype == jnp.float32
