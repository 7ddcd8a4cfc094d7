"""Tiny scenes and jitted helpers shared by the Pallas rasterizer tests (one compilation each)."""

from __future__ import annotations

import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from igslam_jax.mapping.gaussians import GaussianBuffer
from igslam_jax.mapping.losses import mapping_loss
from igslam_jax.mapping.render import render

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "mapping"))
from bruteforce import render as bruteforce_render  # noqa: E402  (tests/mapping oracle)

W, H = 48, 32  # 3 x 2 tiles of 16 x 16
G = 200  # buffer capacity of every scene
K = G  # reference candidates per block: never overflows, so it is Inria's image
INTR = np.array([40.0, 40.0, 24.0, 16.0])
FIELDS = ("means", "log_scales", "quats", "logit_opacities", "colors")
RENDER_KW = dict(width=W, height=H, k_tile=K)


def gaussians(n, rng, u=(0, W), v=(0, H), z=(1.5, 4.0), sigma=(0.02, 0.12), logit=(-2.0, 4.0)):
    """n Gaussians whose centres project into the pixel box u x v at depth z (identity camera)."""
    zs = rng.uniform(*z, n)
    us, vs = rng.uniform(*u, n), rng.uniform(*v, n)
    return dict(
        means=np.c_[(us - INTR[2]) / INTR[0] * zs, (vs - INTR[3]) / INTR[1] * zs, zs],
        log_scales=np.log(rng.uniform(*sigma, (n, 3))),
        quats=rng.normal(size=(n, 4)),
        logit_opacities=rng.uniform(*logit, n),
        colors=rng.uniform(0, 1, (n, 3)),
        valid=np.ones(n, bool),
    )


def concat(*parts):
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def scene(case: str, seed: int = 0) -> dict:
    """Numpy fields (n <= G Gaussians) of one named test case."""
    rng = np.random.default_rng(seed)
    if case == "random":
        return gaussians(150, rng)
    if case == "empty_tiles":  # only the left tile column is reached
        return gaussians(60, rng, u=(3, 12), sigma=(0.01, 0.03))
    if case == "saturated_tile":  # tile (1, 0) is opaque: its pixels all stop early
        return concat(
            gaussians(60, rng),
            gaussians(60, rng, u=(18, 30), v=(2, 14), sigma=(0.15, 0.3), logit=(5.0, 6.0)),
        )
    if case == "over_k":  # 180 faint Gaussians over tile (0, 0): a range of > 11 chunks
        return gaussians(180, rng, u=(4, 12), v=(4, 12), sigma=(0.02, 0.05), logit=(-4.0, -2.0))
    if case == "invalid":  # garbage in invalid slots must change nothing
        bad = gaussians(50, rng, logit=(6.0, 8.0), sigma=(0.2, 0.4))
        bad["valid"][:] = False
        return concat(gaussians(150, rng), bad)
    if case == "behind_near":  # z <= near (0.01) or negative: culled
        return concat(gaussians(150, rng), gaussians(40, rng, z=(-1.0, 0.01)))
    raise ValueError(case)


def buffer(fields: dict, dtype=jnp.float32) -> GaussianBuffer:
    """Fields scattered into the first slots of an otherwise free capacity-G buffer."""
    n = len(fields["means"])
    full = dict(
        means=np.zeros((G, 3)),
        log_scales=np.full((G, 3), -10.0),
        quats=np.tile([1.0, 0, 0, 0], (G, 1)),
        logit_opacities=np.full(G, -20.0),
        colors=np.zeros((G, 3)),
        valid=np.zeros(G, bool),
    )
    for k, v in full.items():
        v[:n] = fields[k]
    return GaussianBuffer(
        **{k: jnp.asarray(v, bool if k == "valid" else dtype) for k, v in full.items()},
        kf_id=jnp.zeros(G, jnp.int32),
    )


def viewmats(n_views: int) -> jax.Array:
    """(V, 4, 4) identity plus small camera motions."""
    out = []
    for i in range(n_views):
        a = 0.04 * i
        c, s = np.cos(a), np.sin(a)
        m = np.eye(4)
        m[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
        m[:3, 3] = [0.05 * i, -0.03 * i, 0.1 * i]
        out.append(m)
    return jnp.asarray(np.stack(out), jnp.float32)


def render_one(buf: GaussianBuffer, backend: str):
    """Identity-camera render of one view."""
    return render(buf, jnp.eye(4), jnp.asarray(INTR, jnp.float32), backend=backend, **RENDER_KW)


def oracle(fields: dict):
    """Brute-force float64 render (no tiles lists, no K): colors, depths, alphas, touched."""
    return bruteforce_render(fields, np.eye(4), INTR, W, H)[:4]


@functools.partial(jax.jit, static_argnames="backend")
def views_loss_grad(params, offsets, buf, mats, targets, backend):
    """Summed mapping loss of V views (vmap over render), its value, outputs and gradients.

    Args:
        params: dict of the trainable buffer fields; offsets: (V, G, 2) means2d offsets.
        buf: the buffer (valid / kf_id); mats: (V, 4, 4); targets: (colors (V,H,W,3),
        depths (V,H,W)).

    Returns:
        ((loss, outputs), (d params, d offsets)); outputs = RenderOutput with a leading V axis.
    """

    def loss(params, offsets):
        b = GaussianBuffer(**params, valid=buf.valid, kf_id=buf.kf_id)
        intr = jnp.asarray(INTR, jnp.float32)

        def one(m, off):
            return render(b, m, intr, backend=backend, means2d_offset=off, **RENDER_KW)

        out = jax.vmap(one)(mats, offsets)
        per_view = jax.vmap(
            lambda c, d, tc, td: mapping_loss(
                c, d, tc, td, jnp.ones_like(td), 0.9, depth_weight="none"
            )
        )(out.colors, out.depths, *targets)
        return jnp.sum(per_view) + 0.1 * jnp.mean(out.alphas), out

    return jax.value_and_grad(loss, argnums=(0, 1), has_aux=True)(params, offsets)


def params_of(buf: GaussianBuffer) -> dict:
    return {k: getattr(buf, k) for k in FIELDS}
