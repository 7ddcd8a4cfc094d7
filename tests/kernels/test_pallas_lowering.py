"""The Pallas kernels lower through Pallas' Triton backend for CUDA (checked on CPU via
jax.export): each kernel on its own, the renderer's forward and backward, and `slam_step`; the
backend choice is made per platform when lowering, so the CPU export of the same function holds
no Triton kernel (interpret mode or the reference path)."""

from __future__ import annotations

import dataclasses
import re
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import pytest
from igslam_jax.kernels.rasterize.backward import backward_call
from igslam_jax.kernels.rasterize.forward import forward_call, padded_pairs
from jax import export
from pallas_scenes import INTR, RENDER_KW, buffer, scene

from igslam_jax import slam
from igslam_jax.config import load_config
from igslam_jax.mapping.render import render

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from slam_tiny import TINY  # noqa: E402

W, H, N_TILES, P = 48, 32, 6, 256
TRITON = "__gpu$xla.gpu.triton"


def _spec(shape, dtype=jnp.float32):
    return jax.ShapeDtypeStruct(shape, dtype)


def _exported(fn, *args, platform: str = "cuda") -> str:
    """The StableHLO text of `jax.jit(fn)` exported for `platform` (from this CPU host)."""
    exp = export.export(
        jax.jit(fn),
        platforms=[platform],
        disabled_checks=[export.DisabledSafetyCheck.custom_call(TRITON)],
    )(*args)
    return exp.mlir_module()


def _kernels(text: str) -> list[str]:
    """Names of the Triton kernels called in an exported module, one per call."""
    calls = text.split(f"@{TRITON}(")[1:]
    return [re.search(r'name = "(\w+)"', call).group(1) for call in calls]


@pytest.mark.parametrize("which", ("forward", "backward"))
def test_lowers_to_triton(which):
    kw = dict(width=W, height=H, tile=16, interpret=False)
    csr = (_spec((N_TILES + 1,), jnp.int32), _spec((10, padded_pairs(500))))
    if which == "forward":
        fn, args = (lambda s, r: forward_call(s, r, **kw)), csr
    else:
        pix = _spec((N_TILES, P))
        fn = lambda s, r, t, last, *c: backward_call(s, r, t, last, *c, **kw)  # noqa: E731
        args = (*csr, pix, _spec((N_TILES, P), jnp.int32), *[pix] * 5)
    text = _exported(fn, *args)
    assert _kernels(text) == [f"rasterize_{which}"] and f"grid_x = {N_TILES}" in text


@pytest.mark.parametrize("backend", ("auto", "pallas"))
def test_renderer_forward_and_backward_export_triton_kernels(backend):
    buf = buffer(scene("random"))
    intr = jnp.asarray(INTR, jnp.float32)

    def colors(means, viewmat):
        g = dataclasses.replace(buf, means=means)
        return render(g, viewmat, intr, **RENDER_KW, backend=backend).colors

    def loss_grad(means, viewmat):
        return jax.grad(lambda m: jnp.sum(colors(m, viewmat) ** 2))(means)

    args = (buf.means, jnp.eye(4))
    assert _kernels(_exported(colors, *args)) == ["rasterize_forward"]
    assert sorted(_kernels(_exported(loss_grad, *args))) == [
        "rasterize_backward",
        "rasterize_forward",
    ]
    # the same function lowered for CPU: interpret mode (pallas) or the reference path (auto)
    assert _kernels(_exported(loss_grad, *args, platform="cpu")) == []


def test_slam_step_exports_triton_kernels_for_cuda():
    """The default backend (auto) of the whole per-frame program, traced on this CPU host."""
    cfg = load_config(None, TINY)
    assert cfg.mapping.backend == "auto"
    state = slam.init_state(cfg, cfg.hyper.to_hyper())
    frame = slam.FrameInput(image=jnp.zeros((48, 64, 3)), tstamp=jnp.float32(0.0))
    specs = jax.tree_util.tree_map(lambda x: _spec(x.shape, x.dtype), (state, frame))
    kernels = set(_kernels(_exported(slam.slam_step, *specs)))
    assert kernels == {"rasterize_forward", "rasterize_backward"}
