"""Brute-force numpy oracle for the rasterizer: all pixels x all Gaussians, no tiles, float64.

Independent re-derivation of the Inria rasterizer (preprocess, binning, compositing):
per-Gaussian loop for the projection,
global depth order, one sequential front-to-back loop over Gaussians (vectorised over pixels)
with the Inria rules, and the "pixel's tile inside the Gaussian's tile rectangle" mask.
Optionally keeps, per 8 x 8 block, only the `k_tile` nearest Gaussians listed for it (tile
rectangle covers the block and the block meets the box where alpha >= 1/255 is possible).
"""

from __future__ import annotations

import math

import numpy as np


def _rotmat(q):
    w, x, y, z = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def project(g, viewmat, intrinsics, width, height, near, tile=16):
    """Per-Gaussian loop. Returns dict of arrays; rect = (x0, y0, x1, y1) tiles, -1 if culled."""
    fx, fy, cx, cy = np.asarray(intrinsics, np.float64)
    vm = np.asarray(viewmat, np.float64)
    n = len(g["means"])
    out = dict(
        uv=np.zeros((n, 2)),
        conic=np.zeros((n, 3)),
        z=np.zeros(n),
        opacity=np.zeros(n),
        radius=np.zeros(n, np.int64),
        rect=np.zeros((n, 4), np.int64),
        extent=np.full((n, 2), -1.0),
    )
    gx, gy = math.ceil(width / tile), math.ceil(height / tile)
    for i in range(n):
        if not g["valid"][i]:
            continue
        t = vm[:3, :3] @ np.asarray(g["means"][i], np.float64) + vm[:3, 3]
        if t[2] <= near:
            continue
        limx, limy = 1.3 * width / (2 * fx), 1.3 * height / (2 * fy)
        xc = min(max(t[0] / t[2], -limx), limx) * t[2]
        yc = min(max(t[1] / t[2], -limy), limy) * t[2]
        jac = np.array([[fx / t[2], 0, -fx * xc / t[2] ** 2], [0, fy / t[2], -fy * yc / t[2] ** 2]])
        rs = _rotmat(g["quats"][i]) @ np.diag(np.exp(np.asarray(g["log_scales"][i], np.float64)))
        cov = jac @ vm[:3, :3] @ rs @ rs.T @ vm[:3, :3].T @ jac.T + 0.3 * np.eye(2)
        det = np.linalg.det(cov)
        if det <= 0:
            continue
        inv = np.linalg.inv(cov)
        mid = 0.5 * (cov[0, 0] + cov[1, 1])
        lam = mid + math.sqrt(max(0.1, mid * mid - det))  # Inria's formula (>= true lambda_max)
        r = math.ceil(3 * math.sqrt(lam))
        u, v = fx * t[0] / t[2] + cx, fy * t[1] / t[2] + cy
        px, py = u, v
        x0 = min(gx, max(0, math.floor((px - r) / tile)))
        x1 = min(gx, max(0, math.floor((px + r + tile - 1) / tile)))
        y0 = min(gy, max(0, math.floor((py - r) / tile)))
        y1 = min(gy, max(0, math.floor((py + r + tile - 1) / tile)))
        if (x1 - x0) * (y1 - y0) == 0:
            continue
        out["uv"][i] = u, v
        out["conic"][i] = inv[0, 0], inv[0, 1], inv[1, 1]
        out["z"][i] = t[2]
        out["opacity"][i] = 1 / (1 + math.exp(-float(g["logit_opacities"][i])))
        out["radius"][i] = r
        out["rect"][i] = x0, y0, x1, y1
        if out["opacity"][i] >= 1 / 255:
            level = 2 * math.log(255 * out["opacity"][i])
            out["extent"][i] = 1.001 * np.sqrt(level * np.array([cov[0, 0], cov[1, 1]]))
    return out


def listed(p, i, width, height, tile=16, block=8):
    """(H, W) bool: Gaussian i is listed for the block of each pixel."""
    ys, xs = np.mgrid[0:height, 0:width]
    x0, y0, x1, y1 = p["rect"][i]
    in_rect = (xs // tile >= x0) & (xs // tile < x1) & (ys // tile >= y0) & (ys // tile < y1)
    if p["extent"][i, 0] < 0:
        return np.zeros_like(in_rect)
    (u, v), (ex, ey) = p["uv"][i], p["extent"][i]
    bx, by = xs // block, ys // block
    in_box = (bx >= math.floor((u - ex) / block)) & (bx <= math.floor((u + ex) / block))
    in_box &= (by >= math.floor((v - ey) / block)) & (by <= math.floor((v + ey) / block))
    return in_rect & in_box


def block_counts(p, width, height, block=8):
    """(By, Bx) number of visible Gaussians listed for each block."""
    cnt = np.zeros((math.ceil(height / block), math.ceil(width / block)), np.int64)
    for i in np.nonzero(p["radius"] > 0)[0]:
        hit = np.zeros((cnt.shape[0] * block, cnt.shape[1] * block), bool)
        hit[:height, :width] = listed(p, i, width, height, block=block)
        cnt += hit.reshape(cnt.shape[0], block, cnt.shape[1], block).any((1, 3))
    return cnt


def render(g, viewmat, intrinsics, width, height, near=0.01, tile=16, k_tile=None):
    """Sequential Inria compositing. Returns (colors (H,W,3), depths, alphas, touched (N,), proj)."""
    g = {k: np.asarray(v) for k, v in g.items()}
    p = project(g, viewmat, intrinsics, width, height, near, tile)
    ys, xs = np.mgrid[0:height, 0:width]
    pcx, pcy = xs, ys
    tx, ty = xs // tile, ys // tile
    trans = np.ones((height, width))
    done = np.zeros((height, width), bool)
    color = np.zeros((height, width, 3))
    depth = np.zeros((height, width))
    seen = np.zeros((height, width), np.int64)  # Gaussians listed so far (for k_tile)
    touched = np.zeros(len(g["means"]))
    vis = np.nonzero(p["radius"] > 0)[0]
    for i in vis[np.argsort(p["z"][vis], kind="stable")]:
        x0, y0, x1, y1 = p["rect"][i]
        cover = (tx >= x0) & (tx < x1) & (ty >= y0) & (ty < y1)
        if k_tile is not None:
            lst = listed(p, i, width, height, tile)
            cover &= seen < k_tile
            seen += lst
        dx, dy = p["uv"][i, 0] - pcx, p["uv"][i, 1] - pcy
        qa, qb, qc = p["conic"][i]
        power = -0.5 * (qa * dx * dx + qc * dy * dy) - qb * dx * dy
        alpha = np.minimum(0.99, p["opacity"][i] * np.exp(power))
        use = cover & ~done & (power <= 0) & (alpha >= 1 / 255)
        t_next = trans * (1 - alpha)
        stop = use & (t_next < 1e-4)
        done |= stop
        use &= ~stop
        w = np.where(use, alpha * trans, 0.0)
        color += w[..., None] * np.asarray(g["colors"][i], np.float64)
        depth += w * p["z"][i]
        trans = np.where(use, t_next, trans)
        touched[i] = use.sum()
    return color, depth, 1 - trans, touched, p
