"""Checkpoints of a run: the whole state pytree plus host metadata in one `.npz`, atomically,
in two generations.

`save_checkpoint(path, state, meta)` flattens the pytree (leaves keyed by their tree path, in
flattening order) and writes an uncompressed npz with the metadata as JSON. The write goes
through a temporary file (`igslam_jax.io.atomic`), and the checkpoint it replaces is kept as the
previous generation (`previous_path`: `checkpoint.npz` -> `checkpoint.prev.npz`), so a run
killed at any moment, or a checkpoint damaged later on the disk, still leaves one checkpoint to
resume from.

Reading is in two steps, so that a damaged file is found before a state is built:
`read_latest_checkpoint(path)` reads the newest readable generation (raising
`CheckpointMissing` or `CheckpointDamaged` when there is none) and `restore_checkpoint` puts
its arrays into the structure of a template (a freshly initialised state of the same config),
checking every key, shape and dtype. The restored state is bit-identical, so a resumed
deterministic run ends exactly as an uninterrupted one. `load_checkpoint` does both.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

import jax
import numpy as onp
from numpy.lib.npyio import NpzFile

from igslam_jax.errors import UserError
from igslam_jax.io.atomic import os_reason, write_bytes_atomic

_META = "__meta__"
# what numpy and zipfile raise for a file that is not a whole npz of plain arrays
_UNREADABLE = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error)


class CheckpointMissing(UserError):
    """Neither generation of the checkpoint exists."""


class CheckpointDamaged(UserError):
    """No generation of the checkpoint can be read (truncated, empty, or not a checkpoint)."""


@dataclasses.dataclass(frozen=True)
class SavedCheckpoint:
    """The contents of one checkpoint file.

    Fields:
        path: the file read.
        arrays: its state leaves, keyed `NNNNN<tree path>` (flattening order, then path).
        meta: its host metadata (at least `next_frame`).
        note: why an older generation was read (the newest one's problem), else "".
    """

    path: Path
    arrays: dict[str, onp.ndarray]
    meta: dict[str, Any]
    note: str = ""


def previous_path(path: str | os.PathLike) -> Path:
    """The previous generation of the checkpoint `path` (`a/checkpoint.npz` ->
    `a/checkpoint.prev.npz`)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def _keyed_leaves(tree: Any) -> list[tuple[str, Any]]:
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(p), leaf) for p, leaf in flat]


def save_checkpoint(path: str | os.PathLike, state: Any, meta: dict[str, Any]) -> None:
    """Write `state` (any pytree of arrays) and JSON-able `meta` to `path` atomically; the
    checkpoint at `path` before it becomes the previous generation (`previous_path`)."""
    arrays = {}
    for i, (k, leaf) in enumerate(_keyed_leaves(state)):
        arrays[f"{i:05d}{k}"] = onp.asarray(jax.device_get(leaf))
    arrays[_META] = onp.frombuffer(json.dumps(meta).encode(), onp.uint8)
    buf = io.BytesIO()
    onp.savez(buf, **arrays)
    path = Path(path)
    if path.is_file():
        try:
            os.replace(path, previous_path(path))
        except OSError as e:
            raise UserError(
                f"{path}: cannot keep the previous checkpoint ({os_reason(e)})"
            ) from None
    write_bytes_atomic(path, buf.getvalue())


def _meta(raw: onp.ndarray) -> dict[str, Any]:
    """The metadata entry as a dict with a frame count (ValueError when it is not one)."""
    meta = json.loads(bytes(raw).decode())
    if not isinstance(meta, dict):
        raise ValueError("its metadata is not a mapping")
    frame = meta.get("next_frame")
    if not isinstance(frame, int) or isinstance(frame, bool) or frame < 0:
        raise ValueError("its metadata has no frame count")
    return meta


def read_checkpoint(path: str | os.PathLike) -> SavedCheckpoint:
    """Read one checkpoint file, every array and the metadata.

    Raises:
        CheckpointMissing: no file at `path`.
        CheckpointDamaged: the file is not a whole checkpoint (truncated, empty, random bytes,
            an npz without this program's metadata).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointMissing(f"{path}: no checkpoint to resume from")
    try:
        z = onp.load(path, allow_pickle=False)
        if not isinstance(z, NpzFile):
            raise ValueError("a single array, not a checkpoint")
        with z:
            data = {k: z[k] for k in z.files}
        if _META not in data:
            raise ValueError("no metadata entry")
        meta = _meta(data.pop(_META))
    except _UNREADABLE as e:
        reason = str(e).splitlines()[0] if str(e) else type(e).__name__
        size = path.stat().st_size if path.exists() else 0
        raise CheckpointDamaged(f"{path}: checkpoint is damaged ({size} bytes; {reason})") from None
    return SavedCheckpoint(path, data, meta)


def read_latest_checkpoint(path: str | os.PathLike) -> SavedCheckpoint:
    """The checkpoint at `path`, or its previous generation when that one is missing or
    damaged (with `note` saying why).

    Raises:
        CheckpointMissing: neither generation exists.
        CheckpointDamaged: no generation can be read (the message names the newest file).
    """
    path = Path(path)
    try:
        return read_checkpoint(path)
    except (CheckpointMissing, CheckpointDamaged) as newest:
        try:
            older = read_checkpoint(previous_path(path))
        except CheckpointMissing:
            raise newest from None
        except CheckpointDamaged:
            if isinstance(newest, CheckpointMissing):
                raise CheckpointDamaged(
                    f"{path}: missing, and the previous checkpoint is damaged"
                ) from None
            raise newest from None
        return dataclasses.replace(older, note=str(newest))


def restore_checkpoint(saved: SavedCheckpoint, template: Any) -> Any:
    """The state of `saved` in the structure of `template`.

    Raises:
        UserError: a checkpoint of another configuration (keys, shapes or dtypes differ).
    """
    keyed = _keyed_leaves(template)
    names = [f"{i:05d}{k}" for i, (k, _) in enumerate(keyed)]
    if sorted(names) != sorted(saved.arrays):
        raise UserError(f"{saved.path}: checkpoint does not match this configuration's state")
    leaves = []
    for name, (_, ref) in zip(names, keyed, strict=True):
        x = saved.arrays[name]
        if x.shape != onp.shape(ref) or x.dtype != onp.asarray(ref).dtype:
            raise UserError(
                f"{saved.path}: checkpoint entry {name[5:]} is {x.dtype}{list(x.shape)}, this "
                f"configuration expects {onp.asarray(ref).dtype}{list(onp.shape(ref))}"
            )
        leaves.append(jax.numpy.asarray(x))
    treedef = jax.tree_util.tree_structure(template)
    return jax.tree_util.tree_unflatten(treedef, leaves)


def load_checkpoint(path: str | os.PathLike, template: Any) -> tuple[Any, dict[str, Any]]:
    """Restore the latest readable checkpoint generation at `path` into the structure of
    `template`; returns (state, meta).

    Raises:
        UserError: missing or damaged checkpoint, or one of another configuration.
    """
    saved = read_latest_checkpoint(path)
    return restore_checkpoint(saved, template), saved.meta
