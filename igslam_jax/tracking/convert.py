"""`droid.pth` → flax parameters, and the orbax checkpoint that holds them.

The converter strips the DDP prefix `module.`, keeps the first 2 output channels of the 3-channel
`update.delta.2` / `update.weight.2` heads, and transposes conv kernels OIHW → HWIO. Torch key
`a.b.0.c.weight` maps to flax path `a / b_0 / c / kernel` (see `network.py`). Every key and shape
is checked against the flax model; any mismatch raises a `UserError` naming the keys.

`read_torch_state_dict` reads a PyTorch zip checkpoint without PyTorch (zip + pickle with
persistent storages); legacy non-zip files need PyTorch installed.
"""

from __future__ import annotations

import collections
import functools
import os
import pickle
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import numpy as np

from igslam_jax.errors import UserError, brief
from igslam_jax.tracking.network import Params, param_shapes

PREFIX = "module."
SLICED_HEADS = ("update.delta.2", "update.weight.2")


def _flax_to_torch_name(path: tuple[str, ...]) -> str:
    """('update', 'agg', 'eta_0', 'kernel') -> 'update.agg.eta.0.weight'."""
    *mods, leaf = path
    mods = [re.sub(r"_(\d+)$", r".\1", m) for m in mods]
    return ".".join([*mods, "weight" if leaf == "kernel" else leaf])


@functools.cache
def model_shapes() -> dict[tuple[str, ...], tuple[int, ...]]:
    """Flax param path -> shape (HWIO kernels) of the DROID network."""
    return {p: tuple(v.shape) for p, v in _flat(param_shapes())}


def expected_torch_shapes() -> dict[str, tuple[int, ...]]:
    """Torch key (no prefix) -> torch shape (OIHW kernels, 2-channel heads), in flax tree order."""
    out = {}
    for path, shape in model_shapes().items():
        if len(shape) == 4:
            h, w, i, o = shape
            shape = (o, i, h, w)
        out[_flax_to_torch_name(path)] = shape
    return out


def _flat(
    tree: Mapping[str, Any], prefix: tuple[str, ...] = ()
) -> list[tuple[tuple[str, ...], Any]]:
    items = []
    for k, v in tree.items():
        if isinstance(v, Mapping):
            items.extend(_flat(v, (*prefix, k)))
        else:
            items.append(((*prefix, k), v))
    return items


def _nest(flat: Mapping[tuple[str, ...], Any]) -> dict[str, Any]:
    tree: dict[str, Any] = {}
    for path, v in flat.items():
        node = tree
        for k in path[:-1]:
            node = node.setdefault(k, {})
        node[path[-1]] = v
    return tree


def convert_state_dict(state_dict: Mapping[str, Any], source: str = "state dict") -> Params:
    """Convert a DROID state dict to the flax params pytree of `network.py`.

    Args:
        state_dict: torch key -> array-like (torch tensors or numpy arrays), with or without the
            `module.` prefix; conv weights OIHW, biases (O,).
        source: name used in error messages (the checkpoint path).

    Returns:
        Nested dict of float32 numpy arrays (kernels HWIO).

    Raises:
        UserError: naming every missing, unexpected or misshaped key.
    """
    had_prefix = any(k.startswith(PREFIX) for k in state_dict)
    shown = (lambda k: PREFIX + k) if had_prefix else (lambda k: k)
    arrays = {k.removeprefix(PREFIX): _to_numpy(v, f"{source}: {k}") for k, v in state_dict.items()}
    expected = expected_torch_shapes()
    missing = [shown(k) for k in expected if k not in arrays]
    unexpected = [shown(k) for k in arrays if k not in expected]
    if missing or unexpected:
        parts = []
        if missing:
            parts.append("missing key(s) " + ", ".join(missing))
        if unexpected:
            parts.append("unexpected key(s) " + ", ".join(unexpected))
        raise UserError(f"{source}: " + "; ".join(parts))
    bad = []
    params: dict[tuple[str, ...], np.ndarray] = {}
    for path in model_shapes():
        key = _flax_to_torch_name(path)
        arr, want = arrays[key], expected[key]
        if key.rsplit(".", 1)[0] in SLICED_HEADS and arr.ndim == len(want) and arr.shape[0] == 3:
            arr = arr[:2]
        if arr.shape != want:
            bad.append(f"{shown(key)} has shape {list(arr.shape)}, expected {list(want)}")
            continue
        params[path] = np.ascontiguousarray(arr.transpose(2, 3, 1, 0) if arr.ndim == 4 else arr)
    if bad:
        raise UserError(f"{source}: " + "; ".join(bad))
    return _nest(params)


def _to_numpy(v: Any, where: str) -> np.ndarray:
    """A tensor or array-like as float32 numpy; `where` names it in the error."""
    if hasattr(v, "detach"):  # a torch tensor
        v = v.detach().cpu().float().numpy()
    try:
        return np.asarray(v, dtype=np.float32)
    except (TypeError, ValueError):
        raise UserError(f"{where} is a {type(v).__name__}, not a tensor") from None


# --- reading a PyTorch checkpoint ------------------------------------------------------------

_STORAGE_DTYPES = {
    "FloatStorage": np.float32,
    "HalfStorage": np.float16,
    "DoubleStorage": np.float64,
    "BFloat16Storage": None,  # no numpy dtype: unsupported
    "LongStorage": np.int64,
    "IntStorage": np.int32,
    "ByteStorage": np.uint8,
    "BoolStorage": np.bool_,
}


def _rebuild_tensor(storage, offset, size, stride, *_ignored) -> np.ndarray:
    item = storage.itemsize
    view = np.lib.stride_tricks.as_strided(
        storage[offset:], shape=tuple(size), strides=[s * item for s in stride]
    )
    return np.array(view)


def _rebuild_parameter(data, *_ignored) -> np.ndarray:
    return data


class _TorchZipUnpickler(pickle.Unpickler):
    """Unpickles `data.pkl` of a torch zip checkpoint into numpy arrays (no torch needed)."""

    def __init__(self, file, archive: zipfile.ZipFile, root: str, source: str):
        super().__init__(file)
        self._archive, self._root, self._source = archive, root, source

    def find_class(self, module: str, name: str) -> Any:
        if module == "collections" and name == "OrderedDict":
            return collections.OrderedDict
        if module == "torch._utils" and name == "_rebuild_tensor_v2":
            return _rebuild_tensor
        if module == "torch._utils" and name == "_rebuild_parameter":
            return _rebuild_parameter
        if module == "torch" and _STORAGE_DTYPES.get(name) is not None:
            return np.dtype(_STORAGE_DTYPES[name])
        raise UserError(f"{self._source}: unsupported object {module}.{name} in the checkpoint")

    def persistent_load(self, pid: Any) -> np.ndarray:
        _, dtype, key, _, numel = pid  # ('storage', storage type, key, location, numel)
        raw = self._archive.read(f"{self._root}/data/{key}")
        return np.frombuffer(raw, dtype=dtype)[:numel]


def read_torch_state_dict(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a PyTorch checkpoint (a plain state dict) into numpy arrays.

    Raises:
        UserError: missing file, unreadable or non-dict content.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such checkpoint file")
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            pkl = [n for n in archive.namelist() if n.endswith("/data.pkl")]
            if not pkl:
                raise UserError(f"{path}: zip file without data.pkl, not a PyTorch checkpoint")
            root = pkl[0][: -len("/data.pkl")]
            with archive.open(pkl[0]) as f:
                try:
                    obj = _TorchZipUnpickler(f, archive, root, str(path)).load()
                except (pickle.UnpicklingError, KeyError, ValueError, EOFError) as e:
                    raise UserError(f"{path}: corrupt PyTorch checkpoint ({brief(e)})") from None
    else:
        try:
            import torch
        except ImportError:
            raise UserError(
                f"{path}: legacy (non-zip) PyTorch checkpoint; install torch to read it"
            ) from None
        try:
            obj = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as e:  # torch raises many types for unreadable files
            raise UserError(f"{path}: cannot read checkpoint ({brief(e)})") from None
    if not isinstance(obj, Mapping):
        raise UserError(f"{path}: checkpoint holds a {type(obj).__name__}, expected a state dict")
    return {str(k): _to_numpy(v, f"{path}: {k}") for k, v in obj.items()}


# --- orbax checkpoint of the converted params ------------------------------------------------


def save_params(params: Params, directory: str | os.PathLike, force: bool = False) -> Path:
    """Save converted params as an orbax PyTree checkpoint in `directory` (created)."""
    import orbax.checkpoint as ocp

    directory = Path(directory).absolute()
    if directory.exists() and not force:
        raise UserError(f"{directory}: already exists (use --force to overwrite)")
    ocp.PyTreeCheckpointer().save(directory, params, force=force)
    return directory


def load_params(directory: str | os.PathLike) -> Params:
    """Restore params saved by `save_params`, checking every key and shape.

    Raises:
        UserError: missing directory, or naming every missing, unexpected or misshaped leaf.
    """
    import orbax.checkpoint as ocp

    directory = Path(directory).absolute()
    if not directory.is_dir():
        raise UserError(f"{directory}: no such weights checkpoint directory")
    try:
        restored = ocp.PyTreeCheckpointer().restore(directory)
    except Exception as e:  # orbax raises many types for unreadable checkpoints
        raise UserError(f"{directory}: cannot read checkpoint ({brief(e)})") from None
    check_params(restored, str(directory))
    return jax.tree.map(lambda a: np.asarray(a, np.float32), restored)


def check_params(params: Mapping[str, Any], source: str) -> None:
    """Raise a `UserError` naming every leaf whose presence or shape differs from the model."""
    if not isinstance(params, Mapping):
        raise UserError(f"{source}: holds a {type(params).__name__}, expected a params tree")
    want = {"/".join(p): s for p, s in model_shapes().items()}
    got = {"/".join(p): tuple(np.shape(v)) for p, v in _flat(params)}
    problems = [f"missing {k}" for k in want if k not in got]
    problems += [f"unexpected {k}" for k in got if k not in want]
    problems += [
        f"{k} has shape {list(got[k])}, expected {list(s)}"
        for k, s in want.items()
        if k in got and got[k] != s
    ]
    if problems:
        raise UserError(f"{source}: " + "; ".join(problems))
