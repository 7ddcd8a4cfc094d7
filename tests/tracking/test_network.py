"""Flax DROID network vs a PyTorch definition from the spec, on the same random weights."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

torch = pytest.importorskip("torch", reason="PyTorch reference of the DROID network needs torch")

import torch_droid as td  # noqa: E402

from igslam_jax.tracking import network  # noqa: E402
from igslam_jax.tracking.convert import check_params, convert_state_dict  # noqa: E402
from igslam_jax.tracking.corr import corr_lookup, corr_pyramid  # noqa: E402
from igslam_jax.tracking.upsample import convex_upsample  # noqa: E402

RTOL = 1e-4
H, W = 128, 160  # 16×20 grid: every pyramid level is at least 2×2 (grid_sample needs it)
II = np.array([0, 0, 1, 2], np.int32)
JJ = np.array([1, 2, 0, 1], np.int32)


def assert_rel(got, ref, name):
    got, ref = np.asarray(got, np.float64), np.asarray(ref, np.float64)
    assert got.shape == ref.shape, (name, got.shape, ref.shape)
    err = np.max(np.abs(got - ref)) / max(np.max(np.abs(ref)), 1e-30)
    assert err <= RTOL, f"{name}: relative error {err:.2e}"


def nhwc(t):
    return t.detach().permute(0, 2, 3, 1).numpy()


@functools.cache
def reference():
    """Torch model, its converted params, and every intermediate on one random problem."""
    torch.manual_seed(0)
    model = td.DroidNet().eval()
    with torch.no_grad():  # non-zero biases everywhere
        for name, p in model.named_parameters():
            if name.endswith("bias"):
                p.uniform_(-0.2, 0.2)
    sd = {"module." + k: v for k, v in model.state_dict().items()}
    params = convert_state_dict(sd)
    rng = np.random.default_rng(0)
    images = rng.uniform(size=(3, 3, H, W)).astype(np.float32)
    h, w = H // 8, W // 8
    gy, gx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    coords0 = np.stack([gx, gy], -1).astype(np.float32)
    coords1 = coords0 + rng.uniform(-4, 4, size=(len(II), h, w, 2)).astype(np.float32)
    target = coords1 + rng.normal(size=coords1.shape).astype(np.float32)
    motion = np.concatenate([coords1 - coords0, target - coords1], -1) * 20  # some clamp at 64
    disps = rng.uniform(0.2, 2.0, size=(3, h, w)).astype(np.float32)
    out = dict(images=images, coords1=coords1, motion=motion, disps=disps)
    with torch.no_grad():
        x = td.normalize(torch.from_numpy(images))
        fmap = model.fnet(x)
        c = model.cnet(x)
        net, inp = torch.tanh(c[:, :128]), torch.relu(c[:, 128:])
        ii, jj = torch.from_numpy(II).long(), torch.from_numpy(JJ).long()
        pyr = td.corr_pyramid(fmap[ii], fmap[jj])
        corr = td.corr_lookup(pyr, torch.from_numpy(coords1))
        mot = torch.from_numpy(motion).permute(0, 3, 1, 2).clamp(-64, 64)
        net1, delta, weight, eta, upmask = model.update(net[ii], inp[ii], corr, mot, ii)
        up = td.cvx_upsample(torch.from_numpy(disps)[:, None], upmask)
    out.update(
        fmap=nhwc(fmap), net=nhwc(net), inp=nhwc(inp), corr=nhwc(corr), net1=nhwc(net1),
        delta=nhwc(delta), weight=nhwc(weight), eta=eta.numpy(), upmask=nhwc(upmask),
        up=up.numpy(),
    )  # fmt: skip
    return params, out


def test_encoders_match_torch():
    params, ref = reference()
    images = jnp.asarray(ref["images"].transpose(0, 2, 3, 1))
    fmap = jax.jit(network.encode_features)(params, images)
    net, inp = jax.jit(network.encode_context)(params, images)
    assert_rel(fmap, ref["fmap"], "fmap")
    assert_rel(net, ref["net"], "net")
    assert_rel(inp, ref["inp"], "inp")


def test_correlation_matches_torch():
    _, ref = reference()
    fmap = jnp.asarray(ref["fmap"])
    pyr = corr_pyramid(fmap[II], fmap[JJ])
    assert [v.shape[-2:] for v in pyr] == [(16, 20), (8, 10), (4, 5), (2, 2)]
    corr = jax.jit(corr_lookup)(pyr, jnp.asarray(ref["coords1"]))
    assert_rel(corr, ref["corr"], "corr")


def _update(params, ref, n_frames=4, extra_invalid=0):
    """Run apply_update on the reference inputs, plus `extra_invalid` NaN-filled invalid edges."""
    e = len(II)
    net = ref["net"][II]
    inp = ref["inp"][II]
    corr = ref["corr"]
    motion = ref["motion"]
    ii = II
    valid = np.ones(e, bool)
    if extra_invalid:

        def pad(a, fill):
            return np.concatenate([a, np.full((extra_invalid, *a.shape[1:]), fill, a.dtype)])

        net, inp, corr, motion = (pad(a, np.nan) for a in (net, inp, corr, motion))
        ii = pad(ii, 1)
        valid = pad(valid, False)
    fn = jax.jit(network.apply_update, static_argnames="num_frames")
    return fn(params, net, inp, corr, motion, ii, valid, num_frames=n_frames)


def test_update_operator_matches_torch():
    params, ref = reference()
    net, delta, weight, eta, upmask = _update(params, ref)
    assert_rel(net, ref["net1"], "gru hidden state")
    assert_rel(delta, ref["delta"], "delta")
    assert_rel(weight, ref["weight"], "weight")
    # sorted unique sources are frames 0, 1, 2; frame slot 3 has no edge
    assert eta.shape == (4, 16, 20) and upmask.shape == (4, 16, 20, 576)
    assert_rel(eta[:3], ref["eta"], "eta")
    assert_rel(upmask[:3], ref["upmask"], "upmask")
    up = convex_upsample(jnp.asarray(ref["disps"]), upmask[:3])
    assert_rel(up, ref["up"], "convex-upsampled disparity")


def test_invalid_edges_are_inert():
    params, ref = reference()
    base = _update(params, ref)
    padded = _update(params, ref, extra_invalid=2)
    for a, b in zip(base, padded, strict=True):
        assert np.all(np.isfinite(np.asarray(b[: len(II)] if a.shape[0] == len(II) else b)))
    for name, a, b in zip(("net", "delta", "weight"), base[:3], padded[:3], strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[: len(II)], err_msg=name)
    np.testing.assert_allclose(np.asarray(padded[1])[len(II) :], 0.0)
    np.testing.assert_allclose(np.asarray(padded[2])[len(II) :], 0.0)
    np.testing.assert_allclose(np.asarray(base[3]), np.asarray(padded[3]), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.asarray(base[4]), np.asarray(padded[4]), rtol=1e-6, atol=1e-6)


def test_update_is_differentiable_in_motion(x64):
    # tiny problem, random flax params, float64: the gradient agrees with a central difference
    rng = np.random.default_rng(1)
    params = network.init_params(jax.random.key(1))
    check_params(params, "init_params")
    params = jax.tree.map(lambda a: jnp.asarray(a, jnp.float64), params)
    e, h, w = 2, 4, 6
    net, inp = (rng.normal(size=(e, h, w, 128)) for _ in range(2))
    corr = rng.normal(size=(e, h, w, 196))
    motion = jnp.asarray(rng.normal(size=(e, h, w, 4)))
    ii, valid = np.array([0, 0], np.int32), np.ones(e, bool)

    @jax.jit
    def loss(params, m):
        _, delta, weight, eta, _ = network.apply_update(
            params, net, inp, corr, m, ii, valid, num_frames=1
        )
        return jnp.sum(delta * weight) + jnp.sum(eta)

    g = jax.jit(jax.grad(loss, argnums=1))(params, motion)
    v = jnp.asarray(rng.normal(size=motion.shape))
    eps = 1e-6
    fd = (loss(params, motion + eps * v) - loss(params, motion - eps * v)) / (2 * eps)
    assert float(jnp.linalg.norm(g)) > 0
    np.testing.assert_allclose(float(jnp.vdot(g, v)), float(fd), rtol=1e-6)
