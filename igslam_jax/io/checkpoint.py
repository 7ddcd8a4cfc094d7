"""Checkpoints of a run: the whole state pytree plus host metadata in one `.npz`, atomically.

`save_checkpoint(path, state, meta)` flattens the pytree (leaves keyed by their tree path, in
flattening order) and writes an uncompressed npz with the metadata as JSON; the write goes to a
temporary file that replaces the old checkpoint (`os.replace`), so a run killed at any moment
leaves the previous or the new checkpoint, never a torn one. `load_checkpoint(path, template)`
restores the leaves into the structure of `template` (a freshly initialised state of the same
config), checking every key, shape and dtype, and returns (state, meta). The restored state is
bit-identical, so a resumed deterministic run ends exactly as an uninterrupted one.
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import jax
import numpy as onp

from igslam_jax.errors import UserError
from igslam_jax.io.atomic import write_bytes_atomic

_META = "__meta__"


def _keyed_leaves(tree: Any) -> list[tuple[str, Any]]:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(p), leaf) for p, leaf in flat]


def save_checkpoint(path: str | Path, state: Any, meta: dict[str, Any]) -> None:
    """Write `state` (any pytree of arrays) and JSON-able `meta` to `path` atomically."""
    arrays = {}
    for i, (k, leaf) in enumerate(_keyed_leaves(state)):
        arrays[f"{i:05d}{k}"] = onp.asarray(jax.device_get(leaf))
    arrays[_META] = onp.frombuffer(json.dumps(meta).encode(), onp.uint8)
    buf = io.BytesIO()
    onp.savez(buf, **arrays)
    write_bytes_atomic(path, buf.getvalue())


def load_checkpoint(path: str | Path, template: Any) -> tuple[Any, dict[str, Any]]:
    """Restore a checkpoint into the structure of `template`; returns (state, meta).

    Raises:
        UserError: missing or unreadable file, or a checkpoint of another configuration.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no checkpoint to resume from")
    try:
        with onp.load(path) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as e:
        raise UserError(f"{path}: unreadable checkpoint ({e})") from None
    meta = json.loads(bytes(data.pop(_META, onp.zeros(0, onp.uint8))).decode() or "{}")
    keyed = _keyed_leaves(template)
    names = [f"{i:05d}{k}" for i, (k, _) in enumerate(keyed)]
    if sorted(names) != sorted(data):
        raise UserError(f"{path}: checkpoint does not match this configuration's state")
    leaves = []
    for name, (_, ref) in zip(names, keyed, strict=True):
        x = data[name]
        if x.shape != onp.shape(ref) or x.dtype != onp.asarray(ref).dtype:
            raise UserError(
                f"{path}: checkpoint entry {name[5:]} is {x.dtype}{list(x.shape)}, this "
                f"configuration expects {onp.asarray(ref).dtype}{list(onp.shape(ref))}"
            )
        leaves.append(jax.numpy.asarray(x))
    treedef = jax.tree_util.tree_structure(template)
    return jax.tree_util.tree_unflatten(treedef, leaves), meta
