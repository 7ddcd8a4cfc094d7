"""Every output element of both kernels is written (interpret mode starts outputs as NaN / INT_MIN)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from igslam_jax.kernels.rasterize.api import pair_records
from igslam_jax.kernels.rasterize.backward import backward_call
from igslam_jax.kernels.rasterize.forward import forward_call
from jax.experimental import pallas as pl
from pallas_scenes import INTR, H, W, buffer, concat, gaussians

from igslam_jax.mapping.binning import sort_pairs
from igslam_jax.mapping.project import project_gaussians

MAX_PAIRS = 500  # > the scene's pairs: the buffer has padding slots after the last tile


def _unwritten(a) -> int:
    a = np.asarray(a)
    bad = np.isnan(a) if np.issubdtype(a.dtype, np.floating) else a == np.iinfo(a.dtype).min
    return int(bad.sum())


def test_interpret_mode_poisons_unwritten_outputs():
    # The premise: an output block a program does not write comes back as NaN / INT_MIN.
    def kernel(f_ref, i_ref):
        @pl.when(pl.program_id(0) == 0)
        def _():
            f_ref[...] = jnp.zeros(f_ref.shape, f_ref.dtype)
            i_ref[...] = jnp.zeros(i_ref.shape, i_ref.dtype)

    spec = pl.BlockSpec((1, 8), lambda t: (t, 0))
    f, i = pl.pallas_call(
        kernel,
        out_shape=(
            jax.ShapeDtypeStruct((2, 8), jnp.float32),
            jax.ShapeDtypeStruct((2, 8), jnp.int32),
        ),
        grid=(2,),
        out_specs=(spec, spec),
        interpret=True,
    )()
    assert _unwritten(f) == 8 and _unwritten(i) == 8


@jax.jit
def _kernels(buf, cot):
    intr = jnp.asarray(INTR, jnp.float32)
    proj = project_gaussians(buf, jnp.eye(4), intr, width=W, height=H, near=0.01)
    pairs = sort_pairs(
        proj.means2d, proj.radii, proj.depths, width=W, height=H, tile=16, max_pairs=MAX_PAIRS
    )
    feats = jnp.concatenate(
        [
            proj.means2d,
            proj.conics,
            (proj.opacities * (pairs.radii > 0))[:, None],
            buf.colors,
            proj.depths[:, None],
        ],
        -1,
    )
    records, _ = pair_records(feats, pairs.ids, pairs.start)
    kw = dict(width=W, height=H, tile=16, interpret=True)
    fwd = forward_call(pairs.start, records, **kw)
    grads = backward_call(pairs.start, records, fwd[4], fwd[5], *cot, **kw)
    return pairs, fwd, grads


def test_every_pixel_and_pair_record_written():
    rng = np.random.default_rng(3)
    g = np.arange(0.0, 17.0, 4.0)
    wall = gaussians(25, rng, z=(1.0, 1.0), sigma=(0.12, 0.12), logit=(7.0, 7.0))
    wall["means"][:, :2] = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) / INTR[:2] - [0.6, 0.4]
    fields = concat(  # an opaque wall over tile (0, 0) in front of faint Gaussians; column 2 empty
        wall, gaussians(40, rng, u=(3, 12), z=(1.5, 4.0), sigma=(0.01, 0.03))
    )
    n_tiles, n_p = 6, 256
    cot = tuple(jnp.asarray(rng.normal(size=(n_tiles, n_p)), jnp.float32) for _ in range(5))
    pairs, fwd, grads = _kernels(buffer(fields), cot)
    start = np.asarray(pairs.start)
    present = np.diff(start)
    last = np.asarray(fwd[5])
    # The scene has what the test is about: empty tiles, a tile that stops early (its last
    # contributor is before the end of its range), and padding slots after the last range.
    assert (present == 0).sum() >= 2
    assert (last.max(1) < present).any()
    assert start[-1] < MAX_PAIRS
    names = ("r", "g", "b", "depth", "trans", "last", "counts")
    for name, out in zip(names, fwd, strict=True):
        assert _unwritten(out) == 0, name
    assert _unwritten(grads) == 0
    # Spot-check what was written: nothing past a tile's last contributor gets counts or
    # gradients, and padding is zero.
    counts, grads = np.asarray(fwd[6]), np.asarray(grads)
    assert (counts[start[-1] :] == 0).all() and (grads[:, start[-1] :] == 0).all()
    for t in range(n_tiles):
        stop = start[t] + last[t].max()
        assert (counts[stop : start[t + 1]] == 0).all()
        assert (grads[:, stop : start[t + 1]] == 0).all()
    assert np.abs(grads).max() > 0 and counts.max() > 0
