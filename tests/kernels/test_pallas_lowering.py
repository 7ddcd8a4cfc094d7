"""Both kernels lower through Pallas' Triton backend for CUDA (checked on CPU via jax.export)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest
from igslam_jax.kernels.rasterize.backward import backward_call
from igslam_jax.kernels.rasterize.forward import forward_call, padded_pairs
from jax import export

W, H, N_TILES, P = 48, 32, 6, 256
TRITON = "__gpu$xla.gpu.triton"


def _spec(shape, dtype=jnp.float32):
    return jax.ShapeDtypeStruct(shape, dtype)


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
    exp = export.export(
        jax.jit(fn),
        platforms=["cuda"],
        disabled_checks=[export.DisabledSafetyCheck.custom_call(TRITON)],
    )(*args)
    text = exp.mlir_module()
    assert text.count(f"@{TRITON}") == 1 and f"grid_x = {N_TILES}" in text
