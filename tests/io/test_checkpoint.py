"""Checkpoint files: two generations, damaged files found before a state is built, the previous
generation read when the newest is damaged or missing, another configuration refused."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as onp
import pytest

from igslam_jax.errors import UserError
from igslam_jax.io.checkpoint import (
    CheckpointDamaged,
    CheckpointMissing,
    load_checkpoint,
    previous_path,
    read_latest_checkpoint,
    save_checkpoint,
)

STATE = {"a": jnp.arange(6, dtype=jnp.float32).reshape(2, 3), "b": jnp.int32(7)}


def _saved(tmp_path, frames=(10, 20)):
    path = tmp_path / "checkpoint.npz"
    for k in frames:
        save_checkpoint(path, {**STATE, "b": jnp.int32(k)}, {"next_frame": k})
    return path


def test_the_previous_generation_is_kept(tmp_path):
    path = _saved(tmp_path)
    assert previous_path(path) == tmp_path / "checkpoint.prev.npz"
    state, meta = load_checkpoint(path, STATE)
    assert meta == {"next_frame": 20} and int(state["b"]) == 20
    onp.testing.assert_array_equal(state["a"], STATE["a"])
    _, older = load_checkpoint(previous_path(path), STATE)
    assert older == {"next_frame": 10}


DAMAGE = {
    "truncated": lambda b: b[: len(b) // 2],
    "zero bytes": lambda b: b"",
    "random bytes": lambda b: onp.random.default_rng(0).bytes(len(b)),
    "pickle": lambda b: b"\x80\x04K\x01.",
    "single array": None,  # an .npy, not an .npz
}


def _damage(path, how):
    if DAMAGE[how] is None:
        with open(path, "wb") as f:
            onp.save(f, onp.zeros(3))
    else:
        path.write_bytes(DAMAGE[how](path.read_bytes()))


@pytest.mark.parametrize("how", sorted(DAMAGE))
def test_a_damaged_checkpoint_falls_back_to_the_previous_one(tmp_path, how):
    path = _saved(tmp_path)
    _damage(path, how)
    saved = read_latest_checkpoint(path)
    assert saved.path == previous_path(path) and saved.meta == {"next_frame": 10}
    assert "checkpoint is damaged" in saved.note and "\n" not in saved.note
    _damage(previous_path(path), how)  # both damaged: one line naming the newest
    with pytest.raises(CheckpointDamaged, match=r"checkpoint\.npz: checkpoint is damaged") as e:
        read_latest_checkpoint(path)
    assert "\n" not in str(e.value)


def test_a_missing_newest_generation_falls_back(tmp_path):
    """Killed between keeping the previous checkpoint and writing the new one."""
    path = _saved(tmp_path)
    path.unlink()
    saved = read_latest_checkpoint(path)
    assert saved.meta == {"next_frame": 10} and "no checkpoint" in saved.note
    previous_path(path).unlink()
    with pytest.raises(CheckpointMissing, match="no checkpoint to resume from"):
        read_latest_checkpoint(path)


def test_an_npz_without_our_metadata_is_damaged(tmp_path):
    path = tmp_path / "checkpoint.npz"
    onp.savez(path, x=onp.zeros(2))
    with pytest.raises(CheckpointDamaged, match="no metadata"):
        read_latest_checkpoint(path)


def test_another_configuration_is_refused(tmp_path):
    path = _saved(tmp_path, frames=(10,))
    with pytest.raises(UserError, match="does not match"):
        load_checkpoint(path, {**STATE, "c": jnp.zeros(2)})
    with pytest.raises(UserError, match=r"entry \['a'\] is float32\[2, 3\]"):
        load_checkpoint(path, {**STATE, "a": jnp.zeros((3, 2))})
