"""SE3 conventions: group axioms, exp/log, left retraction, adjoint, converters (vs scipy)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from jax.test_util import check_grads
from scipy.spatial.transform import Rotation, Slerp

from igslam_jax.geometry import lie


def _random_lietorch(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random lietorch data [t, q_xyzw] (n, 7) from scipy (independent of jaxlie)."""
    q = Rotation.random(n, random_state=rng).as_quat()  # (x, y, z, w)
    t = rng.normal(size=(n, 3))
    return np.concatenate([t, q], axis=-1)


def _matrix_from_lietorch(v: np.ndarray) -> np.ndarray:
    M = np.tile(np.eye(4), (v.shape[0], 1, 1))
    M[:, :3, :3] = Rotation.from_quat(v[:, 3:]).as_matrix()
    M[:, :3, 3] = v[:, :3]
    return M


def _canon(q_xyzw) -> np.ndarray:
    """Quaternion (x, y, z, w) with the sign fixed so that w >= 0 (q and -q are one rotation)."""
    q = np.asarray(q_xyzw)
    return q * np.where(q[..., 3:] < 0, -1.0, 1.0)


def _hat(xi: np.ndarray) -> np.ndarray:
    """se(3) hat for (rho, omega)."""
    rho, w = xi[:3], xi[3:]
    M = np.zeros((4, 4))
    M[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    M[:3, 3] = rho
    return M


def _random_poses(seed: int, n: int) -> tuple[jax.Array, np.ndarray]:
    v = _random_lietorch(np.random.default_rng(seed), n)
    return lie.from_lietorch(jnp.asarray(v)), _matrix_from_lietorch(v)


def test_from_lietorch_matches_scipy(x64):
    p, M = _random_poses(0, 8)
    # 1e-12: float64 quaternion-to-matrix, two independent implementations.
    np.testing.assert_allclose(lie.as_matrix(p), M, atol=1e-12)
    np.testing.assert_allclose(lie.from_lietorch(lie.to_lietorch(p)), p, atol=0)
    q_ref = Rotation.from_matrix(M[:, :3, :3]).as_quat()  # (x, y, z, w)
    np.testing.assert_allclose(_canon(lie.to_lietorch(p)[:, 3:]), _canon(q_ref), atol=1e-12)


def test_group_axioms_against_matrices(x64):
    p, M = _random_poses(1, 9)
    a, b, c = p[:3], p[3:6], p[6:9]
    Ma, Mb, Mc = M[:3], M[3:6], M[6:9]
    np.testing.assert_allclose(lie.as_matrix(lie.compose(b, c)), Mb @ Mc, atol=1e-12)
    np.testing.assert_allclose(lie.as_matrix(lie.compose(a, b)), Ma @ Mb, atol=1e-12)
    np.testing.assert_allclose(
        lie.as_matrix(lie.compose(lie.compose(a, b), c)),
        lie.as_matrix(lie.compose(a, lie.compose(b, c))),
        atol=1e-12,
    )
    np.testing.assert_allclose(lie.as_matrix(lie.inverse(a)), np.linalg.inv(Ma), atol=1e-12)
    eye = lie.identity_poses(3, jnp.float64)
    np.testing.assert_allclose(lie.as_matrix(lie.compose(a, eye)), Ma, atol=1e-12)
    np.testing.assert_allclose(
        lie.as_matrix(lie.compose(a, lie.inverse(a))), np.eye(4)[None].repeat(3, 0), atol=1e-12
    )
    X = np.random.default_rng(2).normal(size=(3, 3))
    np.testing.assert_allclose(
        lie.act(a, X), np.einsum("nij,nj->ni", Ma[:, :3, :3], X) + Ma[:, :3, 3], atol=1e-12
    )
    np.testing.assert_allclose(lie.as_matrix(lie.from_matrix(lie.as_matrix(a))), Ma, atol=1e-12)
    np.testing.assert_allclose(lie.as_matrix(lie.from_matrix(Ma[:, :3])), Ma, atol=1e-12)


def test_exp_log_round_trip_and_matrix_exponential(x64):
    rng = np.random.default_rng(3)
    xi = rng.normal(size=(16, 6)) * np.array([1, 1, 1, 0.9, 0.9, 0.9])
    xi[0] = 0.0  # θ = 0 exactly
    xi[1, 3:] = 1e-9  # Taylor branch
    T = lie.exp(jnp.asarray(xi))
    for k in range(xi.shape[0]):
        np.testing.assert_allclose(lie.as_matrix(T[k]), scipy.linalg.expm(_hat(xi[k])), atol=1e-12)
    small = np.linalg.norm(xi[:, 3:], axis=-1) < np.pi
    np.testing.assert_allclose(lie.log(T)[small], xi[small], atol=1e-10)


def test_left_retraction_is_matrix_exp_times_pose(x64):
    p, M = _random_poses(4, 6)
    xi = np.random.default_rng(5).normal(size=(6, 6)) * 0.3
    out = lie.as_matrix(lie.retract_left(p, jnp.asarray(xi)))
    ref = np.stack([scipy.linalg.expm(_hat(x)) @ m for x, m in zip(xi, M, strict=True)])
    np.testing.assert_allclose(out, ref, atol=1e-12)


def test_retract_left_renormalises_drifted_quaternions(x64):
    p, M = _random_poses(12, 3)
    drifted = p.at[:, :4].multiply(1.01)
    out = lie.retract_left(drifted, jnp.zeros((3, 6)))
    np.testing.assert_allclose(np.linalg.norm(out[:, :4], axis=-1), 1.0, atol=1e-14)
    np.testing.assert_allclose(lie.as_matrix(out), M, atol=1e-12)


def test_adjoint_identity(x64):
    p, M = _random_poses(6, 5)
    xi = np.random.default_rng(7).normal(size=(5, 6)) * 0.5
    ad_xi = jnp.einsum("nij,nj->ni", lie.adjoint(p), xi)
    lhs = lie.as_matrix(lie.exp(ad_xi))
    rhs = np.stack(
        [m @ scipy.linalg.expm(_hat(x)) @ np.linalg.inv(m) for x, m in zip(xi, M, strict=True)]
    )
    np.testing.assert_allclose(lhs, rhs, atol=1e-11)
    # Block structure for (rho, omega): [[R, [t]x R], [0, R]].
    Ad = np.asarray(lie.adjoint(p[0]))
    R, t = M[0, :3, :3], M[0, :3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    np.testing.assert_allclose(Ad, np.block([[R, tx @ R], [np.zeros((3, 3)), R]]), atol=1e-12)


def test_c2w_converters_round_trip_and_orthonormalise(x64):
    p, M = _random_poses(8, 6)
    c2w = lie.c2w_matrix_from_pose(p)
    np.testing.assert_allclose(c2w, np.linalg.inv(M), atol=1e-12)
    back = lie.pose_from_c2w_matrix(c2w)
    np.testing.assert_allclose(lie.as_matrix(back), M, atol=1e-12)
    # A rotation written with 4 decimals and slightly scaled is projected onto SO(3).
    noisy = np.round(np.asarray(c2w), 4)
    noisy[:, :3, :3] *= 1.001
    R = np.asarray(lie.as_matrix(lie.pose_from_c2w_matrix(noisy)))[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.eye(3)[None].repeat(6, 0), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R.transpose(0, 2, 1), np.asarray(c2w)[:, :3, :3], atol=1e-3)
    # Works on (3, 4) input and under jit.
    np.testing.assert_allclose(jax.jit(lie.pose_from_c2w_matrix)(c2w[:, :3]), back, atol=1e-12)


def test_interpolate_matches_matrix_log_and_slerp(x64):
    p, M = _random_poses(9, 4)
    p0, p1, M0, M1 = p[:2], p[2:], M[:2], M[2:]
    s = np.array([0.3, 0.75])
    out = lie.as_matrix(lie.interpolate(p0, p1, jnp.asarray(s)))
    for k in range(2):
        delta = M1[k] @ np.linalg.inv(M0[k])
        ref = scipy.linalg.expm(s[k] * np.real(scipy.linalg.logm(delta))) @ M0[k]
        np.testing.assert_allclose(out[k], ref, atol=1e-9)
        rots = Rotation.from_matrix(np.stack([M0[k, :3, :3], M1[k, :3, :3]]))
        np.testing.assert_allclose(out[k, :3, :3], Slerp([0, 1], rots)(s[k]).as_matrix(), atol=1e-9)
    np.testing.assert_allclose(lie.interpolate(p0, p1, jnp.zeros(2)), p0, atol=1e-12)
    np.testing.assert_allclose(lie.as_matrix(lie.interpolate(p0, p1, jnp.ones(2))), M1, atol=1e-10)


@pytest.mark.parametrize("batch", [(), (2,), (3, 1, 2)])
def test_batching_and_jit(batch):
    rng = np.random.default_rng(10)
    xi = jnp.asarray(rng.normal(size=(*batch, 6)), jnp.float32) * 0.5
    p = jax.jit(lie.exp)(xi)
    assert p.shape == (*batch, 7) and p.dtype == jnp.float32
    assert lie.adjoint(p).shape == (*batch, 6, 6)
    assert lie.as_matrix(p).shape == (*batch, 4, 4)
    assert lie.act(p, jnp.ones((*batch, 3))).shape == (*batch, 3)
    assert lie.identity_poses(5).shape == (5, 7)
    # 1e-5: float32 round trip.
    np.testing.assert_allclose(jax.jit(lie.log)(p), xi, atol=1e-5)


def test_gradients_finite_and_correct_at_zero(x64):
    p, _ = _random_poses(11, 3)
    zero = jnp.zeros((3, 6))

    @jax.jit
    def f(xi):
        return lie.log(lie.retract_left(p, xi))

    for jac in (jax.jacfwd, jax.jacrev):
        J = jax.jit(jac(f))(zero)
        assert np.all(np.isfinite(J))
    g = jax.jit(jax.grad(lambda xi: jnp.sum(lie.exp(xi) ** 2)))(zero)
    assert np.all(np.isfinite(g))
    # Finite differences (central), float64, around θ = 0 (f: retraction of generic poses).
    check_grads(jax.jit(lie.exp), (zero,), order=1, modes=("fwd", "rev"))
    check_grads(f, (zero,), order=1, modes=("fwd", "rev"))
    check_grads(
        jax.jit(lie.log), (lie.identity_poses(2, jnp.float64),), order=1, modes=("fwd", "rev")
    )
    # Interpolating between equal poses goes through log(identity): still finite.
    J = jax.jit(jax.jacrev(lambda q: lie.interpolate(q, p, jnp.full(3, 0.4))))(p)
    assert np.all(np.isfinite(J))
    # d/dξ of exp(ξ)·X at 0 is [I, -[X]x] (left perturbation of a point).
    X = jnp.array([0.3, -1.2, 2.0])
    J = jax.jit(jax.jacfwd(lambda xi: lie.act(lie.exp(xi), X)))(jnp.zeros(6))
    Xx = np.array([[0, -X[2], X[1]], [X[2], 0, -X[0]], [-X[1], X[0], 0]])
    np.testing.assert_allclose(J, np.concatenate([np.eye(3), -Xx], axis=1), atol=1e-12)
