"""Dense BA: Schur step vs dense normal equations, convergence, invariances, gradients, jit."""

from __future__ import annotations

import functools

import chex
import cv2
import jax
import jax.numpy as jnp
import numpy as onp
import pytest
from _ba_synthetic import dense_normal_equations, make_problem, perturb

from igslam_jax.geometry import lie
from igslam_jax.tracking import ba, frontend, operator

# Jitted once per shape: the same calls dispatched op by op compile one program per primitive
# (float64), which took most of these tests' time.
_linearize = jax.jit(ba.linearize, static_argnames="max_degree")
_solve_step = jax.jit(ba.solve_step, static_argnames=("motion_only", "backsub_quirk"))


def _problem(prob, poses, disps, fixed, valid=None):
    e = prob["ii"].shape[0]
    valid = jnp.ones(e, bool) if valid is None else valid
    return ba.Problem(
        poses=poses,
        disps=disps,
        intrinsics=prob["intrinsics"],
        ii=prob["ii"],
        jj=prob["jj"],
        target=prob["target"],
        weight=prob["weight"],
        eta=prob["eta"],
        valid=valid,
        fixed=fixed,
    )


def _dense_step(prob, poses, disps, fixed, lm, ep, *, motion_only=False, quirk=False):
    H, g, m = dense_normal_equations(
        poses,
        disps,
        prob["intrinsics"],
        prob["ii"],
        prob["jj"],
        prob["target"],
        prob["weight"],
        prob["eta"],
        fixed,
    )
    Hpp, Hpd, Hdd = H[:m, :m], H[:m, m:], jnp.diag(H)[m:]
    if motion_only:
        S = Hpp
        x = jnp.linalg.solve(Hpp + jnp.diag(ep + lm * jnp.diag(S)), g[:m])
        return x, None
    # Levenberg–Marquardt on the depth diagonal (each depth couples only with itself there)
    Hdd = (1.0 + lm) * Hdd
    H = H.at[m:, m:].set(jnp.diag(Hdd))
    S = Hpp - (Hpd / Hdd) @ Hpd.T
    Hd = H.at[:m, :m].add(jnp.diag(ep + lm * jnp.diag(S)))
    x = jnp.linalg.solve(Hd, g)
    xp = x[:m]
    if quirk:
        xp = xp.at[:6].set(0.0)  # first free pose's coupling skipped in back-substitution
        return x[:m], (g[m:] - Hpd.T @ xp) / Hdd
    return xp, x[m:]


@pytest.mark.parametrize("quirk", [False, True])
def test_schur_step_equals_dense_normal_equations(x64, quirk):
    prob = make_problem(n=4, h=5, w=6, all_pairs=False)
    poses, disps = perturb(prob, n_fixed=1)
    fixed = ba.gauge_mask(4, 1)
    lm, ep = 1e-3, 1e-2
    lin = _linearize(_problem(prob, poses, disps, fixed), max_degree=3)
    xi, delta, m = _solve_step(lin, ~fixed, lm, ep, backsub_quirk=quirk)
    xr, dr = _dense_step(prob, poses, disps, fixed, lm, ep, quirk=quirk)
    assert bool(m["chol_ok"]) and not bool(m["ill_conditioned"])
    assert onp.all(onp.asarray(xi[0]) == 0.0)
    # f64 algebra: 1e-8 relative to the step size
    onp.testing.assert_allclose(xi[1:].reshape(-1), xr, atol=1e-8 * float(jnp.abs(xr).max()))
    onp.testing.assert_allclose(delta.reshape(-1), dr, atol=1e-8 * float(jnp.abs(dr).max()))


def test_motion_only_equals_dense(x64):
    prob = make_problem(n=3, h=5, w=6)
    poses, disps = perturb(prob, n_fixed=1)
    fixed = ba.gauge_mask(3, 1)
    lin = _linearize(_problem(prob, poses, disps, fixed))
    xi, delta, _ = _solve_step(lin, ~fixed, 1e-4, 0.1, motion_only=True)
    xr, _ = _dense_step(prob, poses, disps, fixed, 1e-4, 0.1, motion_only=True)
    onp.testing.assert_allclose(xi[1:].reshape(-1), xr, atol=1e-8 * float(jnp.abs(xr).max()))
    assert onp.all(onp.asarray(delta) == 0.0)


def _pose_error(a, b):
    return float(jnp.abs(lie.log(lie.compose(a, lie.inverse(b)))).max())


def test_converges_to_ground_truth_and_gauge_is_held(x64):
    prob = make_problem(n=4, h=12, w=16)
    poses0, disps0 = perturb(prob, rot=0.05, trans=0.05, disp=0.1, n_fixed=2)
    fixed = ba.gauge_mask(4, 2)
    assert _pose_error(poses0, prob["poses"]) > 1e-2
    poses, disps, m = ba.ba(_problem(prob, poses0, disps0, fixed), 1e-6, 1e-9, iters=12)
    assert _pose_error(poses, prob["poses"]) < 1e-4
    onp.testing.assert_allclose(disps, prob["disps"], rtol=1e-4)
    assert onp.array_equal(onp.asarray(poses[:2]), onp.asarray(poses0[:2]))  # bit-identical
    assert float(m["cost"][-1]) < 1e-12 * float(m["cost"][0]) + 1e-20
    assert not bool(m["ill_conditioned"])


def test_depths_converge_on_a_short_baseline_with_the_matchers_damping(x64):
    """The depth damping must be relative to each depth's own information. The matcher's former
    absolute damping (eta of 1e-3 to 1e-2 from its confidences) outweighed the information of
    keyframes a few centimetres apart, so within the frontend's iteration budget BA left their
    depths near the start and the scale drifted (a 300-frame EuRoC V1_02 window: keyframe ATE
    4.7 cm, 0.5 cm without it). A chain at a tenth of the baseline must converge like the
    full one, with the damping the matcher hands BA."""
    rng = onp.random.default_rng(0)
    images = [
        cv2.GaussianBlur(rng.random((48, 64, 3)).astype(onp.float32), (0, 0), 2.0) for _ in range(2)
    ]
    feats = jax.tree_util.tree_map(
        lambda *x: jnp.stack(x), *[operator.encode("matcher", None, im) for im in images]
    )
    grid = jnp.stack(jnp.meshgrid(jnp.arange(8.0), jnp.arange(6.0), indexing="xy"), -1)[None]
    edge = jnp.zeros(1, jnp.int32), jnp.ones(1, jnp.int32)
    out = operator.update(
        "matcher", None, feats, jnp.zeros((1, 6, 8, 0)), *edge, grid, grid, jnp.ones(1, bool)
    )
    eta = frontend.depth_damping(out.eta[0])  # (6, 8), what the tracker's BA adds
    for baseline in (1.0, 0.1):
        prob = make_problem(n=5, h=6, w=8, all_pairs=False, baseline=baseline)
        prob["eta"] = jnp.broadcast_to(eta, prob["disps"].shape)
        poses0, disps0 = perturb(prob, rot=0.01, trans=0.02 * baseline, disp=0.1, n_fixed=2)
        fixed = ba.gauge_mask(5, 2)
        _, disps, _ = ba.ba(_problem(prob, poses0, disps0, fixed), 1e-4, 0.1, iters=12)
        err = onp.abs(onp.asarray(disps) / onp.asarray(prob["disps"]) - 1)  # from 10 %
        assert onp.median(err) < 3e-3 and err.max() < 2e-2, (baseline, err.max())


def test_invalid_edges_change_no_output_bit(x64):
    prob = make_problem(n=4, h=6, w=8)
    poses0, disps0 = perturb(prob, n_fixed=1)
    fixed = ba.gauge_mask(4, 1)
    e = prob["ii"].shape[0]

    def padded(garbage_seed):
        g = onp.random.default_rng(garbage_seed)
        k = 5
        p = dict(prob)
        p["ii"] = jnp.concatenate([prob["ii"], jnp.asarray(g.integers(-2, 6, k), jnp.int32)])
        p["jj"] = jnp.concatenate([prob["jj"], jnp.asarray(g.integers(-2, 6, k), jnp.int32)])
        junk_t = g.standard_normal((k, *prob["target"].shape[1:])) * 1e6
        junk_t[0] = onp.nan
        junk_w = g.uniform(0, 1, (k, *prob["weight"].shape[1:]))
        junk_w[1] = onp.inf
        p["target"] = jnp.concatenate([prob["target"], jnp.asarray(junk_t)])
        p["weight"] = jnp.concatenate([prob["weight"], jnp.asarray(junk_w)])
        valid = jnp.concatenate([jnp.ones(e, bool), jnp.zeros(k, bool)])
        return p, valid

    outs = []
    for seed in (10, 11):
        p, valid = padded(seed)
        outs.append(ba.ba(_problem(p, poses0, disps0, fixed, valid), 1e-4, 1e-3, iters=3))
    for a, b in zip(jax.tree.leaves(outs[0]), jax.tree.leaves(outs[1]), strict=True):
        assert onp.array_equal(onp.asarray(a), onp.asarray(b))
    chex.assert_tree_all_finite(outs[0])
    # and the same as the problem without the padding (tight: summation order may differ)
    ref = ba.ba(_problem(prob, poses0, disps0, fixed), 1e-4, 1e-3, iters=3)
    onp.testing.assert_allclose(outs[0][0], ref[0], rtol=0, atol=1e-12)
    onp.testing.assert_allclose(outs[0][1], ref[1], rtol=0, atol=1e-12)


def test_edge_overflow_is_reported(x64):
    prob = make_problem(n=4, h=4, w=5)
    problem = _problem(prob, prob["poses"], prob["disps"], ba.gauge_mask(4, 1))
    out = ba.ba(problem, 1e-4, 0.1, iters=1, max_degree=2)
    assert int(out[2]["edge_overflow"]) == 4  # each of 4 sources has 3 all-pairs edges


def _unrolled(prob, poses0, disps0, fixed, iters):
    def f(target, weight):
        p, d = poses0, disps0
        for _ in range(iters):
            problem = _problem(dict(prob, target=target, weight=weight), p, d, fixed)
            p, d, _ = ba.ba_step(problem, 1e-4, 1e-3)
        return jnp.concatenate([lie.log(p).reshape(-1), d.reshape(-1)])

    return jax.jit(f)


def test_check_grads_wrt_targets_and_weights(x64):
    prob = make_problem(n=3, h=4, w=5)
    poses0, disps0 = perturb(prob, n_fixed=1, disp=0.05)
    f = _unrolled(prob, poses0, disps0, ba.gauge_mask(3, 1), iters=3)  # unrolled GN steps
    target = prob["target"] + 0.05
    jax.test_util.check_grads(
        f, (target, prob["weight"]), order=1, modes=("rev",), atol=1e-5, rtol=1e-5, eps=1e-6
    )


def test_grad_of_pose_error_through_four_iterations_matches_fd(x64):
    prob = make_problem(n=3, h=6, w=8)
    poses0, disps0 = perturb(prob, n_fixed=1)
    fixed = ba.gauge_mask(3, 1)
    gt = prob["poses"]

    def loss(target):
        p, _, _ = ba.ba(
            _problem(dict(prob, target=target), poses0, disps0, fixed), 1e-4, 1e-3, iters=4
        )
        return jnp.sum(lie.log(lie.compose(p, lie.inverse(gt))) ** 2)

    loss = jax.jit(loss)
    t0 = prob["target"] + 0.1
    g = jax.jit(jax.grad(loss))(t0)
    assert bool(jnp.all(jnp.isfinite(g))) and float(jnp.abs(g).max()) > 0
    u = jnp.asarray(onp.random.default_rng(0).standard_normal(t0.shape))
    eps = 1e-5
    fd = (loss(t0 + eps * u) - loss(t0 - eps * u)) / (2 * eps)
    onp.testing.assert_allclose(jnp.vdot(g, u), fd, rtol=1e-5)


def test_traced_active_iterations_equal_that_many_and_differentiate(x64):
    prob = make_problem(n=3, h=6, w=8)
    poses0, disps0 = perturb(prob, n_fixed=1)
    fixed = ba.gauge_mask(3, 1)

    @jax.jit
    def run(target, active):
        problem = _problem(dict(prob, target=target), poses0, disps0, fixed)
        return ba.ba(problem, 1e-4, 1e-3, iters=5, active=active)

    t0 = prob["target"] + 0.1
    for k in (1, 3, 5):
        p, d, m = run(t0, jnp.asarray(k))
        problem = _problem(dict(prob, target=t0), poses0, disps0, fixed)
        p_ref, d_ref, m_ref = ba.ba(problem, 1e-4, 1e-3, iters=k)
        onp.testing.assert_allclose(p, p_ref, rtol=1e-12, atol=1e-12)
        onp.testing.assert_allclose(d, d_ref, rtol=1e-12, atol=1e-12)
        onp.testing.assert_allclose(m["cost"][k - 1], m_ref["cost"][-1], rtol=1e-12)

    def three(t):
        problem = _problem(dict(prob, target=t), poses0, disps0, fixed)
        return ba.ba(problem, 1e-4, 1e-3, iters=3)[0]

    grad = jax.grad(lambda t: jnp.sum(run(t, jnp.asarray(3))[0] ** 2))(t0)
    want = jax.grad(lambda t: jnp.sum(three(t) ** 2))(t0)
    assert float(jnp.abs(want).max()) > 0
    onp.testing.assert_allclose(grad, want, rtol=1e-9, atol=1e-12)


def test_jit_compiles_once_while_edge_set_changes():
    prob = make_problem(n=4, h=6, w=8)
    prob = jax.tree.map(lambda x: x.astype(jnp.float32) if x.dtype == jnp.float64 else x, prob)
    fixed = ba.gauge_mask(4, 1)
    step = jax.jit(functools.partial(ba.ba_step, max_degree=4))
    rng = onp.random.default_rng(0)
    poses, disps = prob["poses"], prob["disps"]
    e = prob["ii"].shape[0]
    for k in range(5):
        ii = jnp.asarray(rng.integers(0, 4, e), jnp.int32)
        jj = jnp.asarray((onp.asarray(ii) + rng.integers(1, 4, e)) % 4, jnp.int32)
        valid = jnp.asarray(rng.uniform(size=e) < 0.7)
        problem = _problem(dict(prob, ii=ii, jj=jj), poses, disps, fixed, valid)
        poses, disps, m = step(problem, jnp.float32(1e-4), jnp.float32(0.1 + k))
    assert step._cache_size() == 1
    chex.assert_tree_all_finite((poses, disps))


@pytest.mark.parametrize(
    "case", ["zero_weights", "zero_weights_no_damping", "self_edge", "identical_poses"]
)
def test_bad_input_is_finite_and_flagged(x64, case):
    prob = make_problem(n=3, h=5, w=6)
    poses, disps = prob["poses"], prob["disps"]
    lm, ep = 1e-4, 0.1
    if case.startswith("zero_weights"):
        prob["weight"] = jnp.zeros_like(prob["weight"])
        if case.endswith("no_damping"):
            lm, ep = 0.0, 0.0
    elif case == "self_edge":
        prob["jj"] = prob["ii"]
    else:
        poses = jnp.broadcast_to(poses[:1], poses.shape)
        prob["ii"], prob["jj"] = jnp.array([0, 1], jnp.int32), jnp.array([1, 0], jnp.int32)
        prob["target"], prob["weight"] = prob["target"][:2], prob["weight"][:2]
        lm, ep = 0.0, 0.0
    fixed = jnp.array([True, False, True])  # only pose 1 free: nothing else is degenerate
    out = ba.ba(_problem(prob, poses, disps, fixed), lm, ep, iters=2)
    chex.assert_tree_all_finite(out[:2])
    assert bool(out[2]["ill_conditioned"])
