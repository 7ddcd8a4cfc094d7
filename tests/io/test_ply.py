"""PLY export round-trips through plyfile in the standard 3DGS layout."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as onp
import pytest
from plyfile import PlyData

from igslam_jax.errors import UserError
from igslam_jax.io.ply import SH_C0, read_ply, write_ply
from igslam_jax.mapping.gaussians import empty_gaussians

INRIA_ORDER = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2", "opacity"] + [
    "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"
]  # fmt: skip


def _buffer(n_valid=5, g_max=8, seed=0):
    rng = onp.random.default_rng(seed)
    g = empty_gaussians(g_max)
    q = rng.normal(size=(n_valid, 4))
    q /= onp.linalg.norm(q, axis=1, keepdims=True)
    return g.__class__(
        means=g.means.at[:n_valid].set(rng.normal(size=(n_valid, 3))),
        log_scales=g.log_scales.at[:n_valid].set(rng.normal(size=(n_valid, 3)) - 3),
        quats=g.quats.at[:n_valid].set(q),
        logit_opacities=g.logit_opacities.at[:n_valid].set(rng.normal(size=n_valid)),
        colors=g.colors.at[:n_valid].set(rng.uniform(size=(n_valid, 3))),
        valid=g.valid.at[:n_valid].set(True),
        kf_id=g.kf_id.at[:n_valid].set(0),
    )


@pytest.mark.parametrize("pad", [False, True])
def test_layout_and_round_trip(tmp_path, pad):
    g = _buffer()
    path = tmp_path / "map.ply"
    assert write_ply(path, g, pad_sh_rest=pad) == 5
    ply = PlyData.read(str(path))
    assert ply.byte_order == "<" and not ply.text
    names = [p.name for p in ply["vertex"].properties]
    rest = [f"f_rest_{i}" for i in range(45)] if pad else []
    assert names == INRIA_ORDER[:9] + rest + INRIA_ORDER[9:]
    assert all(p.val_dtype in ("f4", "float32", "float") for p in ply["vertex"].properties)
    v = ply["vertex"]
    # SH DC convention: rgb = 0.5 + C0 * f_dc
    onp.testing.assert_allclose(
        0.5 + SH_C0 * onp.asarray(v["f_dc_1"]), onp.asarray(g.colors[:5, 1]), atol=1e-6
    )
    back = read_ply(path)
    for key in ("means", "log_scales", "quats", "logit_opacities", "colors"):
        onp.testing.assert_allclose(back[key], onp.asarray(getattr(g, key))[:5], atol=1e-6)


def test_invalid_slots_are_not_written(tmp_path):
    g = _buffer(n_valid=3, g_max=10)
    g = g.__class__(**{**g.__dict__, "valid": jnp.zeros(10, bool).at[jnp.array([0, 2])].set(True)})
    write_ply(tmp_path / "m.ply", g)
    back = read_ply(tmp_path / "m.ply")
    onp.testing.assert_allclose(back["means"], onp.asarray(g.means)[[0, 2]], atol=1e-7)


def test_unreadable_file_is_a_user_error(tmp_path):
    bad = tmp_path / "bad.ply"
    bad.write_text("not a ply")
    with pytest.raises(UserError, match="bad.ply"):
        read_ply(bad)
