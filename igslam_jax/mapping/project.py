"""Per-Gaussian projection to the image plane (the Inria / MonoGS rasterizer's preprocess step).

Pixel convention (OpenCV's and Inria's, the one every loader and the tracker use): pixel (i, j)
has its centre at the integer coordinates (i, j), and a camera point projects to
u = fx x/z + cx, v = fy y/z + cy; so cx = (W - 1) / 2 puts the principal point at the image
centre. gsplat places pixel centres at (i + 0.5, j + 0.5) instead: its K is ours with
cx + 0.5, cy + 0.5.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from jax import lax

from igslam_jax.mapping.gaussians import GaussianBuffer, quat_to_rotmat

DILATION = 0.3  # added to the 2D covariance diagonal ("every Gaussian covers >= 1 pixel")
GUARD_BAND = 1.3  # x/z, y/z are clamped to GUARD_BAND * tan(fov/2) inside the EWA Jacobian
ALPHA_MIN = 1.0 / 255.0  # compositing skips alpha below this
EXTENT_MARGIN = 1.001  # relative safety margin on the alpha >= 1/255 box (float32 rounding)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Projection:
    """Screen-space Gaussians of one view. Culled / invalid slots have radii == 0, opacity 0."""

    means2d: jax.Array  # (G, 2) projected centres (u, v), pixel units
    conics: (
        jax.Array
    )  # (G, 3) inverse 2D covariance (qa, qb, qc); power = -.5(qa dx²+qc dy²)-qb dx dy
    depths: jax.Array  # (G,) camera-space z
    opacities: jax.Array  # (G,) sigmoid(logit) * visible
    radii: jax.Array  # (G,) int32 ceil(3 sqrt(lambda_max)); 0 = culled
    extents: jax.Array  # (G, 2) half sizes of the box where alpha >= 1/255 is possible; -1: nowhere


def project_gaussians(
    gaussians: GaussianBuffer,
    viewmat: jax.Array,
    intrinsics: jax.Array,
    *,
    width: int,
    height: int,
    near: float,
) -> Projection:
    """Project every slot of the buffer; culls z <= near, invalid slots and det(Sigma2D) <= 0.

    Args:
        gaussians: the map, capacity G.
        viewmat: (4, 4) world -> camera.
        intrinsics: (4,) fx, fy, cx, cy at this width / height.
        width, height: image size in pixels (static; sets the field of view of the clamp).
        near: near-plane depth (static).

    Returns:
        `Projection`; the tile rectangle test (binning) may still cull more (radii set there).
    """
    fx, fy, cx, cy = intrinsics[0], intrinsics[1], intrinsics[2], intrinsics[3]
    rot_cw, t_cw = viewmat[:3, :3], viewmat[:3, 3]
    p_cam = gaussians.means @ rot_cw.T + t_cw  # (G, 3)
    z = p_cam[:, 2]
    visible = gaussians.valid & (z > near)
    z_safe = jnp.where(visible, z, 1.0)  # keeps culled slots finite (no NaN in gradients)
    x, y = p_cam[:, 0], p_cam[:, 1]

    lim_x = GUARD_BAND * 0.5 * width / fx
    lim_y = GUARD_BAND * 0.5 * height / fy
    xc = jnp.clip(x / z_safe, -lim_x, lim_x) * z_safe
    yc = jnp.clip(y / z_safe, -lim_y, lim_y) * z_safe
    zeros = jnp.zeros_like(z_safe)
    jac = jnp.stack(
        [
            jnp.stack([fx / z_safe, zeros, -fx * xc / z_safe**2], -1),
            jnp.stack([zeros, fy / z_safe, -fy * yc / z_safe**2], -1),
        ],
        -2,
    )  # (G, 2, 3)

    rot = quat_to_rotmat(gaussians.quats)  # (G, 3, 3) local -> world
    scale = jnp.exp(gaussians.log_scales)  # (G, 3)
    m = jnp.einsum("ij,gjk->gik", rot_cw, rot * scale[:, None, :])  # W R S, (G, 3, 3)
    jm = jnp.einsum("gij,gjk->gik", jac, m)  # (G, 2, 3)
    cov2d = jnp.einsum("gik,gjk->gij", jm, jm)  # (G, 2, 2)
    a = cov2d[:, 0, 0] + DILATION
    b = cov2d[:, 0, 1]
    c = cov2d[:, 1, 1] + DILATION
    det = a * c - b * b
    visible = visible & (det > 0)
    det_safe = jnp.where(visible, det, 1.0)
    conics = jnp.stack([c / det_safe, -b / det_safe, a / det_safe], -1)

    mid = 0.5 * (a + c)
    lam = mid + jnp.sqrt(jnp.maximum(0.1, mid * mid - det))
    radii = jnp.ceil(3.0 * jnp.sqrt(lax.stop_gradient(lam)))
    radii = jnp.where(visible, radii, 0.0).astype(jnp.int32)

    means2d = jnp.stack([fx * x / z_safe + cx, fy * y / z_safe + cy], -1)
    opacities = jax.nn.sigmoid(gaussians.logit_opacities) * visible
    # o exp(power) >= 1/255  <=>  d^T conic d <= 2 ln(255 o): box half sizes sqrt(2 ln(255 o) Sigma_ii).
    level = 2.0 * jnp.log(jnp.maximum(lax.stop_gradient(opacities) / ALPHA_MIN, 1.0))
    extents = EXTENT_MARGIN * jnp.sqrt(level[:, None] * lax.stop_gradient(jnp.stack([a, c], -1)))
    return Projection(
        means2d=means2d,
        conics=conics,
        depths=z,
        opacities=opacities,
        radii=radii,
        extents=jnp.where((visible & (opacities >= ALPHA_MIN))[:, None], extents, -1.0),
    )
