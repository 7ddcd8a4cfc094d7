"""Reprojection between keyframes: analytic Jacobians vs jacfwd, closed forms, special motions."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.geometry import lie
from igslam_jax.geometry.camera import pixel_grid
from igslam_jax.geometry.projective import induced_flow, relative_pose, reproject

H, W = 4, 5
INTR = np.array([6.0, 5.5, 2.1, 1.6])  # 1/8-grid-like intrinsics for a 4×5 grid


def _problem(seed: int, n: int = 4, rot: float = 0.2, trans: float = 0.3):
    rng = np.random.default_rng(seed)
    xi = rng.normal(size=(n, 6)) * np.array([trans] * 3 + [rot] * 3)
    poses = lie.exp(jnp.asarray(xi))
    disps = jnp.asarray(rng.uniform(0.2, 1.5, size=(n, H, W)))
    return poses, disps


_reproject = jax.jit(reproject, static_argnames=("jacobians", "min_depth"))


def _single_edge_coords(Gi, Gj, d):
    """coords of one edge (h, w, 2) through the public function (poses (2, 7), ii=0, jj=1)."""
    out = reproject(jnp.stack([Gi, Gj]), d[None], jnp.asarray(INTR), jnp.array([0]), jnp.array([1]))
    return out.coords[0]


@jax.jit
def _autodiff_jacobians(poses, disps, ii, jj):
    """jax.jacfwd through retract_left and the reprojection, vmapped over edges."""

    def f(xi_i, xi_j, d, Gi, Gj):
        return _single_edge_coords(lie.retract_left(Gi, xi_i), lie.retract_left(Gj, xi_j), d)

    def one(Gi, Gj, d):
        z6 = jnp.zeros(6, d.dtype)
        gi, gj, gd = jax.jacfwd(f, argnums=(0, 1, 2))(z6, z6, d, Gi, Gj)
        return gi, gj, jnp.einsum("abkab->abk", gd)  # (h, w, 2, h, w) -> per-pixel diagonal

    return jax.vmap(one)(poses[ii], poses[jj], disps[ii])


def test_analytic_jacobians_match_jacfwd(x64):
    poses, disps = _problem(0, rot=0.6, trans=0.8)
    ii = np.array([0, 1, 2, 3, 0, 2])
    jj = np.array([1, 0, 3, 2, 3, 1])
    out = _reproject(
        poses, disps, jnp.asarray(INTR), jnp.asarray(ii), jnp.asarray(jj), jacobians=True
    )
    Ji, Jj, Jz = _autodiff_jacobians(poses, disps, ii, jj)
    assert out.Ji.shape == (6, H, W, 2, 6) and out.Jz.shape == (6, H, W, 2)
    # 1e-8 relative (float64): analytic vs forward-mode autodiff of the same function.
    for analytic, ref in ((out.Ji, Ji), (out.Jj, Jj), (out.Jz, Jz)):
        scale = np.max(np.abs(ref))
        np.testing.assert_allclose(analytic, ref, rtol=1e-8, atol=1e-8 * scale)


def test_jacobians_match_closed_form_and_adjoint_identity(x64):
    """DROID's closed-form BA Jacobians, written out in numpy from the transformed point."""
    poses, disps = _problem(1)
    ii, jj = jnp.array([0, 2]), jnp.array([1, 3])
    out = _reproject(poses, disps, jnp.asarray(INTR), ii, jj, jacobians=True)
    Gij = np.asarray(lie.as_matrix(relative_pose(poses, ii, jj)))
    fx, fy, cx, cy = INTR
    g = np.asarray(pixel_grid(H, W, jnp.float64))
    for e in range(2):
        d = np.asarray(disps[ii[e]])
        P0 = np.stack([(g[..., 0] - cx) / fx, (g[..., 1] - cy) / fy, np.ones((H, W))], -1)
        P1 = P0 @ Gij[e, :3, :3].T + d[..., None] * Gij[e, :3, 3]
        X, Y, Z = P1[..., 0], P1[..., 1], P1[..., 2]
        assert np.all(Z > 0.2)
        np.testing.assert_allclose(
            out.coords[e], np.stack([fx * X / Z + cx, fy * Y / Z + cy], -1), atol=1e-12
        )
        ju = fx * np.stack(
            [d / Z, 0 * Z, -X * d / Z**2, -X * Y / Z**2, 1 + X**2 / Z**2, -Y / Z], -1
        )
        jv = fy * np.stack(
            [0 * Z, d / Z, -Y * d / Z**2, -(1 + Y**2 / Z**2), X * Y / Z**2, X / Z], -1
        )
        Jj = np.stack([ju, jv], -2)
        np.testing.assert_allclose(out.Jj[e], Jj, atol=1e-12)
        Ad = np.asarray(lie.adjoint(relative_pose(poses, ii, jj)[e]))
        np.testing.assert_allclose(out.Ji[e], -Jj @ Ad, atol=1e-12)
        t = Gij[e, :3, 3]
        jz = np.stack([fx * (t[0] / Z - X * t[2] / Z**2), fy * (t[1] / Z - Y * t[2] / Z**2)], -1)
        np.testing.assert_allclose(out.Jz[e], jz, atol=1e-12)


def test_identity_poses_give_zero_flow_and_valid():
    _, disps = _problem(2)
    poses = lie.identity_poses(4)
    flow = jax.jit(induced_flow)(
        poses,
        disps.astype(jnp.float32),
        jnp.asarray(INTR, jnp.float32),
        jnp.array([0, 1]),
        jnp.array([1, 2]),
    )
    assert flow.shape == (2, H, W, 2) and flow.dtype == jnp.float32
    # 1e-5: float32 round trip unproject -> project.
    np.testing.assert_allclose(flow, 0.0, atol=1e-5)


def test_pure_x_translation_flow_is_disparity_proportional(x64):
    tx = 0.25
    poses = jnp.stack([lie.identity_poses(1, jnp.float64)[0], jnp.array([1.0, 0, 0, 0, -tx, 0, 0])])
    _, disps = _problem(3, n=2)
    flow = jax.jit(induced_flow)(
        poses, disps, jnp.asarray(INTR), jnp.array([0, 1]), jnp.array([1, 0])
    )
    # G_01 = G_1 · G_0⁻¹ translates camera-0 points by -tx: u' = u − fx·d·tx; reverse edge: +.
    np.testing.assert_allclose(flow[0, ..., 0], -INTR[0] * tx * disps[0], atol=1e-12)
    np.testing.assert_allclose(flow[1, ..., 0], INTR[0] * tx * disps[1], atol=1e-12)
    np.testing.assert_allclose(flow[..., 1], 0.0, atol=1e-12)


def test_points_behind_camera_are_invalid_and_finite(x64):
    # Camera 1 looks backwards (rotation by π about y): every point is behind it.
    poses = jnp.stack([lie.identity_poses(1, jnp.float64)[0], jnp.array([0.0, 0, 1, 0, 0, 0, 0])])
    disps = jnp.ones((2, H, W)) * 0.5
    out = _reproject(
        poses, disps, jnp.asarray(INTR), jnp.array([0, 0]), jnp.array([1, 0]), jacobians=True
    )
    np.testing.assert_array_equal(out.valid[0], 0.0)
    np.testing.assert_array_equal(out.valid[1], 1.0)
    for leaf in jax.tree.leaves(out):
        assert np.all(np.isfinite(leaf))
    # Thin threshold: camera 1 shifted back so that the homogeneous Z_j = 1 + d·tz straddles 0.2.
    poses = poses.at[1].set(jnp.array([1.0, 0, 0, 0, 0, 0, -1.0]))
    disps = disps.at[0].set(jnp.linspace(0.7, 0.9, H * W).reshape(H, W))
    valid = _reproject(poses, disps, jnp.asarray(INTR), jnp.array([0]), jnp.array([1])).valid[0]
    np.testing.assert_array_equal(valid, (1.0 - disps[0] > 0.2).astype(float))


def test_vmap_and_jit_match_loop():
    poses, disps = _problem(4)
    poses = poses.astype(jnp.float32)
    disps = disps.astype(jnp.float32)
    batch_poses = jnp.stack([poses, lie.retract_left(poses, jnp.full((4, 6), 0.01))])
    ii, jj = jnp.array([0, 1, 2]), jnp.array([1, 2, 3])
    intr = jnp.asarray(INTR, jnp.float32)

    @jax.jit
    def f(p):
        return reproject(p, disps, intr, ii, jj, jacobians=True)

    batched = jax.jit(jax.vmap(f))(batch_poses)
    for k in range(2):
        single = f(batch_poses[k])
        for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(single), strict=True):
            # 1e-5: float32, jit/vmap vs eager.
            np.testing.assert_allclose(a[k], b, rtol=1e-5, atol=1e-5)
    coords, valid = jax.jit(lambda p: reproject(p, disps, intr, ii, jj))(poses)
    assert coords.shape == (3, H, W, 2) and valid.shape == (3, H, W)
