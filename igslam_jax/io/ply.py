"""3DGS PLY export/import in the standard Inria layout (what 3DGS viewers such as SuperSplat read).

Binary little-endian, one `vertex` element of float32 properties, in this order:
``x y z nx ny nz f_dc_0 f_dc_1 f_dc_2 [f_rest_0 .. f_rest_44] opacity scale_0..2 rot_0..3``.
Colours are stored as SH DC coefficients, f_dc = (rgb - 0.5) / C0; opacity as a logit; scales as
log standard deviations; rotations as (w, x, y, z) quaternions. Only valid Gaussians are written.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as onp
from plyfile import PlyData, PlyElement, PlyParseError

from igslam_jax.errors import UserError, brief
from igslam_jax.io.atomic import write_bytes_atomic

SH_C0 = 0.28209479177387814
N_REST_DEGREE3 = 45


def _fields(pad_sh_rest: bool) -> list[str]:
    names = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    if pad_sh_rest:
        names += [f"f_rest_{i}" for i in range(N_REST_DEGREE3)]
    names += ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    return names


def write_ply(path: str | Path, gaussians, *, pad_sh_rest: bool = False) -> int:
    """Write the valid Gaussians of a `GaussianBuffer` to `path` atomically; returns the count.

    `pad_sh_rest` adds 45 zero `f_rest_*` fields for viewers that assume SH degree 3.
    """
    valid = onp.asarray(gaussians.valid, bool)
    means = onp.asarray(gaussians.means, onp.float32)[valid]
    n = means.shape[0]
    cols = {
        "x": means[:, 0],
        "y": means[:, 1],
        "z": means[:, 2],
        "opacity": onp.asarray(gaussians.logit_opacities, onp.float32)[valid],
    }
    for k in range(3):
        cols[f"f_dc_{k}"] = (onp.asarray(gaussians.colors, onp.float32)[valid, k] - 0.5) / SH_C0
        cols[f"scale_{k}"] = onp.asarray(gaussians.log_scales, onp.float32)[valid, k]
    quats = onp.asarray(gaussians.quats, onp.float32)[valid]
    for k in range(4):
        cols[f"rot_{k}"] = quats[:, k]
    names = _fields(pad_sh_rest)
    data = onp.zeros(n, dtype=[(name, "<f4") for name in names])  # normals, f_rest stay zero
    for name, values in cols.items():
        data[name] = values
    buf = io.BytesIO()
    PlyData([PlyElement.describe(data, "vertex")], text=False, byte_order="<").write(buf)
    write_bytes_atomic(path, buf.getvalue())
    return n


def read_ply(path: str | Path) -> dict[str, onp.ndarray]:
    """Read a 3DGS PLY: means (N,3), colors (N,3) RGB, logit_opacities (N,), log_scales (N,3),
    quats (N,4) wxyz. Raises UserError naming the file when it is not a 3DGS PLY."""
    path = Path(path)
    try:
        vertex = PlyData.read(str(path))["vertex"]

        def get(*names: str) -> onp.ndarray:
            return onp.stack([onp.asarray(vertex[n], onp.float32) for n in names], -1)

        return {
            "means": get("x", "y", "z"),
            "colors": get("f_dc_0", "f_dc_1", "f_dc_2") * SH_C0 + 0.5,
            "logit_opacities": onp.asarray(vertex["opacity"], onp.float32),
            "log_scales": get("scale_0", "scale_1", "scale_2"),
            "quats": get("rot_0", "rot_1", "rot_2", "rot_3"),
        }
    except (OSError, KeyError, ValueError, PlyParseError) as e:
        raise UserError(f"{path}: not a readable 3DGS PLY ({brief(e)})") from None
