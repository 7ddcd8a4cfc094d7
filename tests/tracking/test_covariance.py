"""Depth covariance vs the inverse of the full dense Hessian (float64)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as onp
import pytest
from _ba_synthetic import dense_normal_equations, make_problem, perturb

from igslam_jax.tracking import ba, covariance

# Jitted: the same call dispatched op by op in float64 took ~6x as long (one compile per op).
_covariance = jax.jit(covariance.covariance, static_argnames="max_degree")


@pytest.mark.parametrize("n_fixed, ep", [(1, 0.0), (0, 1e-2)])
def test_covariance_equals_inverse_of_full_hessian(x64, n_fixed, ep):
    prob = make_problem(n=3, h=4, w=5)
    poses, disps = perturb(prob, n_fixed=max(n_fixed, 1))
    fixed = ba.gauge_mask(3, n_fixed)
    args = (
        poses,
        disps,
        prob["intrinsics"],
        prob["ii"],
        prob["jj"],
        prob["target"],
        prob["weight"],
        prob["eta"],
    )
    cov = _covariance(
        ba.Problem(*args, jnp.ones(prob["ii"].shape[0], bool), fixed), ep, max_degree=3
    )
    H, _, m = dense_normal_equations(*args, fixed)
    H = H.at[:m, :m].add(ep * jnp.eye(m))
    Hinv = jnp.linalg.inv(H)
    ref_disp = jnp.diag(Hinv)[m:].reshape(disps.shape)
    assert bool(cov.ok)
    onp.testing.assert_allclose(cov.disp_var, ref_disp, rtol=1e-8)
    onp.testing.assert_allclose(cov.depth_var, ref_disp / disps**4, rtol=1e-8)
    nf = m // 6
    ref_pose = jnp.stack([Hinv[6 * k : 6 * k + 6, 6 * k : 6 * k + 6] for k in range(nf)])
    onp.testing.assert_allclose(cov.pose_cov[n_fixed:], ref_pose, rtol=1e-8, atol=1e-14)
    assert onp.all(onp.asarray(cov.pose_cov[:n_fixed]) == 0.0)
    # the pose term matters: the depth-only variance Q is strictly smaller
    assert float(jnp.min(ref_disp - 1.0 / jnp.diag(H)[m:].reshape(disps.shape))) > 0
