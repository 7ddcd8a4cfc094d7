"""Kill-and-resume at the `slam_step` level: 20 frames, checkpoint to disk, restore into a
fresh state, 20 more frames == 40 uninterrupted frames, bit for bit (every leaf of the state,
every per-frame output). Also: a checkpoint of another configuration is refused."""

from __future__ import annotations

import jax
import numpy as onp
import pytest
from slam_tiny import TINY

from igslam_jax import slam
from igslam_jax.commands.run import _resumed
from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.errors import UserError
from igslam_jax.io.checkpoint import load_checkpoint, read_latest_checkpoint, save_checkpoint


def _steps(step, state, ds, frames):
    outs = []
    for i in frames:
        state, out = step(state, slam.frame_input(ds[i], ds.timestamps[0]))
        outs.append(jax.device_get(out))
    return state, outs


def test_resume_is_bit_identical(tmp_path):
    cfg = load_config(None, TINY)
    ds = SyntheticDataset(cfg, cache_dir=None)
    hyper = cfg.hyper.to_hyper()
    step = slam.make_step()
    full, outs_full = _steps(step, slam.init_state(cfg, hyper), ds, range(40))

    part, outs_a = _steps(step, slam.init_state(cfg, hyper), ds, range(20))
    save_checkpoint(tmp_path / "ck.npz", part, {"next_frame": 20})
    del part
    restored, meta = load_checkpoint(tmp_path / "ck.npz", slam.init_state(cfg, hyper))
    assert meta == {"next_frame": 20}
    resumed, outs_b = _steps(step, restored, ds, range(20, 40))

    assert int(full.tracker.kf.count) >= 4 and int(full.next_map) >= 1  # mapping ran
    la, lb = jax.tree_util.tree_leaves(full), jax.tree_util.tree_leaves(resumed)
    assert len(la) == len(lb)
    for a, b in zip(la, lb, strict=True):
        onp.testing.assert_array_equal(onp.asarray(a), onp.asarray(b))
    for a, b in zip(outs_full, outs_a + outs_b, strict=True):
        for k in a:
            onp.testing.assert_array_equal(a[k], b[k])

    other = load_config(None, [*TINY, "mapping.g_max=2000"])
    with pytest.raises(UserError, match="ck.npz"):
        load_checkpoint(tmp_path / "ck.npz", slam.init_state(other, other.hyper.to_hyper()))


def test_resume_restores_a_grown_buffer(tmp_path):
    """`igslam run --resume`: a checkpoint whose Gaussian buffer grew past the first capacity
    bucket restores into the fresh (first-bucket) state of its config."""
    cfg = load_config(None, [*TINY, "mapping.g_start=1000"])
    hyper = cfg.hyper.to_hyper()
    grown = slam.with_capacity(slam.init_state(cfg, hyper), 2000)
    save_checkpoint(tmp_path / "ck.npz", grown, {"next_frame": 3})
    saved = read_latest_checkpoint(tmp_path / "ck.npz")
    restored = _resumed(saved, slam.init_state(cfg, hyper), tmp_path)
    assert restored.mapper.gaussians.capacity == 2000
    for a, b in zip(
        jax.tree_util.tree_leaves(grown), jax.tree_util.tree_leaves(restored), strict=True
    ):
        onp.testing.assert_array_equal(onp.asarray(a), onp.asarray(b))
