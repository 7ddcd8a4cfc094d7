"""SE3 conventions for the whole project (see docs/design.md, "State and shapes").

* A pose is a **world→camera** rigid transform stored as jaxlie's `wxyz_xyz` array of shape
  `(..., 7)`: unit quaternion `(qw, qx, qy, qz)` then translation `(tx, ty, tz)`.
* A tangent vector `xi` has shape `(..., 6)`: `(rho, omega)`, translation part first (jaxlie and
  DROID/lietorch agree on this order).
* Updates are **left** retractions `T <- exp(xi) · T` (what DROID's BA Jacobians assume). jaxlie's
  `manifold.rplus` is the right retraction and must not be used for BA updates.
* lietorch stores `[tx, ty, tz, qx, qy, qz, qw]`; `from_lietorch` / `to_lietorch` permute.
* Dataset ground truth is camera→world 4×4; `pose_from_c2w_matrix` / `c2w_matrix_from_pose`
  convert at the boundary.

Every function batches over leading axes, is jittable and differentiable (jaxlie's exp/log use
Taylor branches with NaN-safe `where`s, so values and gradients are finite at θ = 0), except
`pose_from_c2w_matrix`, whose SVD orthonormalisation is meant for loaders (host or jit), not for
differentiation.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import jaxlie


def _se3(p: jax.Array) -> jaxlie.SE3:
    return jaxlie.SE3(wxyz_xyz=p)


def identity_poses(n: int, dtype=jnp.float32) -> jax.Array:
    """`n` identity poses. Returns (n, 7)."""
    return jnp.zeros((n, 7), dtype).at[:, 0].set(1.0)


def compose(a: jax.Array, b: jax.Array) -> jax.Array:
    """Group product a·b (apply b first). a, b: (..., 7), broadcast. Returns (..., 7)."""
    return (_se3(a) @ _se3(b)).wxyz_xyz


def inverse(p: jax.Array) -> jax.Array:
    """Group inverse. p: (..., 7). Returns (..., 7)."""
    return _se3(p).inverse().wxyz_xyz


def exp(xi: jax.Array) -> jax.Array:
    """Exponential map. xi: (..., 6) as (rho, omega). Returns (..., 7)."""
    return jaxlie.SE3.exp(xi).wxyz_xyz


def log(p: jax.Array) -> jax.Array:
    """Logarithm map (inverse of `exp`, rotation angle in [0, π]). p: (..., 7). Returns (..., 6)."""
    return _se3(p).log()


def retract_left(poses: jax.Array, xi: jax.Array) -> jax.Array:
    """Left retraction exp(xi)·poses. poses: (..., 7); xi: (..., 6). Returns (..., 7).

    The quaternion is renormalised, so repeated BA updates do not drift off the unit sphere (for a
    unit input this changes neither the value nor the derivative with respect to xi).
    """
    out = compose(exp(xi), poses)
    q = out[..., :4]
    return jnp.concatenate([q / jnp.linalg.norm(q, axis=-1, keepdims=True), out[..., 4:]], -1)


def adjoint(p: jax.Array) -> jax.Array:
    """Adjoint for (rho, omega) order: [[R, [t]x R], [0, R]], so exp(Ad ξ) = T exp(ξ) T⁻¹.

    p: (..., 7). Returns (..., 6, 6).
    """
    return _se3(p).adjoint()


def act(p: jax.Array, X: jax.Array) -> jax.Array:
    """Transform 3D points: R X + t. p: (..., 7); X: (..., 3), broadcast. Returns (..., 3)."""
    return _se3(p) @ X


def as_matrix(p: jax.Array) -> jax.Array:
    """Homogeneous 4×4 matrix of the pose. p: (..., 7). Returns (..., 4, 4)."""
    return _se3(p).as_matrix()


def from_matrix(M: jax.Array) -> jax.Array:
    """Pose from a homogeneous matrix with an orthonormal rotation. M: (..., 4, 4) or (..., 3, 4).

    Returns (..., 7).
    """
    M = jnp.asarray(M)
    rotation = jaxlie.SO3.from_matrix(M[..., :3, :3])
    return jaxlie.SE3.from_rotation_and_translation(rotation, M[..., :3, 3]).wxyz_xyz


def from_lietorch(v: jax.Array) -> jax.Array:
    """lietorch SE3 data `[tx, ty, tz, qx, qy, qz, qw]` (..., 7) -> `wxyz_xyz` (..., 7)."""
    return jnp.concatenate([v[..., 6:7], v[..., 3:6], v[..., 0:3]], axis=-1)


def to_lietorch(p: jax.Array) -> jax.Array:
    """`wxyz_xyz` (..., 7) -> lietorch SE3 data `[tx, ty, tz, qx, qy, qz, qw]` (..., 7)."""
    return jnp.concatenate([p[..., 4:7], p[..., 1:4], p[..., 0:1]], axis=-1)


def c2w_matrix_from_pose(p: jax.Array) -> jax.Array:
    """Camera→world 4×4 matrix from a world→camera pose. p: (..., 7). Returns (..., 4, 4)."""
    return as_matrix(inverse(p))


def _nearest_rotation(R: jax.Array) -> jax.Array:
    """Closest rotation (Frobenius) to a 3×3 matrix: U diag(1, 1, det(UVᵀ)) Vᵀ. (..., 3, 3)."""
    U, _, Vt = jnp.linalg.svd(R)
    det = jnp.linalg.det(U @ Vt)
    U = U.at[..., :, 2].multiply(det[..., None])
    return U @ Vt


def pose_from_c2w_matrix(M: jax.Array) -> jax.Array:
    """World→camera pose from a camera→world matrix (dataset ground truth).

    The rotation block is projected onto SO(3) by SVD (robust to text files with few decimals
    or slight scale); not meant to be differentiated (SVD gradients are undefined for repeated
    singular values). M: (..., 4, 4) or (..., 3, 4). Returns (..., 7).
    """
    M = jnp.asarray(M)
    R = _nearest_rotation(M[..., :3, :3])
    c2w = jaxlie.SE3.from_rotation_and_translation(jaxlie.SO3.from_matrix(R), M[..., :3, 3])
    return c2w.inverse().wxyz_xyz


def interpolate(p0: jax.Array, p1: jax.Array, s: jax.Array) -> jax.Array:
    """exp(s · log(p1 · p0⁻¹)) · p0 (DROID's trajectory-filler initialisation).

    p0, p1: (..., 7); s: (...,) fraction in [0, 1] (0 gives p0, 1 gives p1). Returns (..., 7).
    """
    s = jnp.asarray(s)
    xi = log(compose(p1, inverse(p0)))
    return retract_left(p0, s[..., None] * xi)
