"""Marginal depth and pose covariances from the Schur-complemented BA Hessian.

The information matrix at the current estimate is `Λ = [[A, E], [Eᵀ, C]]` (the BA normal
equations of `ba.linearize`: GRU weights, `eta` inside C, no LM damping). With the fixed gauge
poses removed and an optional isotropic pose prior `ep` (added to A, hence to S):

* pose covariance `Σ_G = S⁻¹`, `S = A + ep·I − E C⁻¹ Eᵀ` (dense 6N×6N Cholesky);
* inverse-depth variance `σ²_d(k, p) = Q + Q² · e_{kp}ᵀ Σ_G e_{kp}` with `Q = 1/C` and `e_{kp}` the
  column of E for depth pixel (k, p) — the diagonal of `(C − Eᵀ A⁻¹ E)⁻¹` by Woodbury, written
  with the true E blocks, the world→camera linearisation and `L⁻ᵀ` (the official IG-SLAM code
  gets these three wrong; its errors are not reproduced);
* depth variance by first-order propagation of z = 1/d: `σ²_z = σ²_d / d⁴`.

E is never formed densely: each column has nonzeros only in the D+1 per-source blocks of
`Linearization.B`, so the quadratic form gathers (D+1)² 6×6 blocks of Σ_G per source frame.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from igslam_jax.tracking import ba


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Covariance:
    """Marginal covariances at the BA estimate.

    Fields:
        disp_var: (N, h, w) inverse-depth variance σ²_d.
        depth_var: (N, h, w) depth variance σ²_z = σ²_d / d⁴ (what the mapper reads).
        pose_cov: (N, 6, 6) marginal pose covariance (ρ, ω) of each slot; 0 for fixed poses.
        ok: () bool, the reduced system factorised; when False the pose term is dropped
            (σ²_d = Q) and the caller should keep its previous covariance.
    """

    disp_var: jax.Array
    depth_var: jax.Array
    pose_cov: jax.Array
    ok: jax.Array


def covariance(
    problem: ba.Problem,
    ep: jax.Array = 0.0,
    *,
    max_degree: int = 8,
    lin: ba.Linearization | None = None,
) -> Covariance:
    """Marginal variances of a BA problem at its current estimate.

    Args:
        problem: the BA problem (shapes in `ba.Problem`); `fixed` poses are the gauge.
        ep: () pose prior added to the diagonal of A (0: the gauge is held by `fixed` only).
        max_degree: static, as in `ba.linearize`.
        lin: `ba.linearize(problem, max_degree=max_degree)` when the caller already has it.
    """
    disps = problem.disps
    n, h, w = disps.shape
    if lin is None:
        lin = ba.linearize(problem, max_degree=max_degree)
    free = ~problem.fixed
    free6 = jnp.repeat(free, 6)
    S, _ = ba.reduced_system(lin, free)
    S = S + jnp.diag(jnp.where(free6, ep, 1.0))
    L = jnp.linalg.cholesky(S)
    eye = jnp.eye(6 * n, dtype=S.dtype)
    ok = jnp.all(jnp.isfinite(L))
    L = jnp.where(ok, L, eye)
    Linv = jax.scipy.linalg.solve_triangular(L, eye, lower=True)
    sigma = Linv.T @ Linv  # S⁻¹
    sigma = jnp.where(ok & free6[:, None] & free6[None, :], sigma, 0.0)
    sigma4 = sigma.reshape(n, 6, n, 6).transpose(0, 2, 1, 3)  # (N, N, 6, 6)
    pose_cov = sigma4[jnp.arange(n), jnp.arange(n)]

    q = ba._safe_inverse(lin.C)  # (N, P)
    Bf = jnp.where(free[lin.pid][..., None, None], lin.B, 0.0)  # (N, D+1, 6, P)
    Sg = sigma4[lin.pid[:, :, None], lin.pid[:, None, :]]  # (N, D+1, D+1, 6, 6)
    T = jnp.einsum("kabij,kbjp->kaip", Sg, Bf)
    quad = jnp.sum(Bf * T, axis=(1, 2))  # e_kpᵀ Σ_G e_kp, (N, P)
    disp_var = (q + q * q * quad).reshape(n, h, w)
    depth_var = disp_var / disps**4
    return Covariance(disp_var=disp_var, depth_var=depth_var, pose_cov=pose_cov, ok=ok)
