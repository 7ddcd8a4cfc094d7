"""The Gaussian buffer: fixed capacity G_MAX, a `valid` mask and the source keyframe id.

Invalid slots hold finite filler (zero mean, log-scale -10, identity quaternion, opacity logit
-20, black colour) so that they are numerically inert everywhere.

Every operation here keeps every shape: insertion writes a fixed-size batch of candidates into
free slots (cumsum ranks + scatter, candidates beyond the free capacity are dropped and
counted), clone/split are insertions of copies/children, prune clears `valid` and restores the
filler. Each returns a `written` mask (G_MAX,) of the slots it (re)allocated, so the optimiser
can reset their moments (a reused slot must not inherit the previous Gaussian's Adam state).
`grow` appends free slots (the host enlarges the capacity between mapping cycles): insertion
fills the same slots in the same order and densification draws its noise per slot, so a map in a
grown buffer is the map a buffer of the final capacity would hold.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

FILLER_LOG_SCALE = -10.0
FILLER_LOGIT = -20.0
TRAINABLE = ("means", "log_scales", "quats", "logit_opacities", "colors")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class GaussianBuffer:
    """3D Gaussians with colour optimised directly (no spherical harmonics). Capacity G_MAX."""

    means: jax.Array  # (G_MAX, 3) world positions
    log_scales: jax.Array  # (G_MAX, 3) log of per-axis standard deviations
    quats: jax.Array  # (G_MAX, 4) unit quaternions (w, x, y, z), local->world rotation
    logit_opacities: jax.Array  # (G_MAX,) pre-sigmoid opacity
    colors: jax.Array  # (G_MAX, 3) RGB in [0, 1] (optimised directly)
    valid: jax.Array  # (G_MAX,) bool; False slots are free and inert
    kf_id: jax.Array  # (G_MAX,) int32 source keyframe slot (-1 when free)

    @property
    def capacity(self) -> int:
        return self.means.shape[0]


def empty_gaussians(g_max: int, dtype=jnp.float32) -> GaussianBuffer:
    """An all-free buffer of capacity `g_max` with inert filler."""
    return GaussianBuffer(
        means=jnp.zeros((g_max, 3), dtype),
        log_scales=jnp.full((g_max, 3), FILLER_LOG_SCALE, dtype),
        quats=jnp.zeros((g_max, 4), dtype).at[:, 0].set(1.0),
        logit_opacities=jnp.full((g_max,), FILLER_LOGIT, dtype),
        colors=jnp.zeros((g_max, 3), dtype),
        valid=jnp.zeros((g_max,), bool),
        kf_id=jnp.full((g_max,), -1, jnp.int32),
    )


def grow(buf: GaussianBuffer, capacity: int) -> GaussianBuffer:
    """The buffer with free slots appended up to `capacity` (>= buf.capacity, static)."""
    extra = empty_gaussians(capacity - buf.capacity, buf.means.dtype)
    return jax.tree_util.tree_map(lambda x, y: jnp.concatenate([x, y]), buf, extra)


def _select(mask: jax.Array, a: GaussianBuffer, b: GaussianBuffer) -> GaussianBuffer:
    """Per-slot `where(mask, a, b)` over every field.  mask: (G,)."""

    def sel(x, y):
        return jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)), x, y)

    return jax.tree_util.tree_map(sel, a, b)


def insert(
    buf: GaussianBuffer, cand: GaussianBuffer
) -> tuple[GaussianBuffer, jax.Array, jax.Array]:
    """Write the valid candidates into free slots, in candidate order.

    Args:
      buf: the buffer, capacity G_MAX.
      cand: a fixed-size candidate batch (M entries, any M); `cand.valid` (M,) marks real ones.

    Returns:
      (buffer, written (G_MAX,) bool slots that received a candidate, overflow () int32 number
      of valid candidates dropped because no free slot was left).
    """
    g = buf.capacity
    free = ~buf.valid
    n_free = jnp.sum(free.astype(jnp.int32))
    # slot of the r-th free entry, r = 0 .. M-1 (fill value g = out of range -> dropped)
    m = cand.capacity
    free_slots = jnp.nonzero(free, size=m, fill_value=g)[0]
    rank = jnp.cumsum(cand.valid.astype(jnp.int32)) - 1  # (M,)
    ok = cand.valid & (rank < n_free)
    target = jnp.where(ok, free_slots[jnp.clip(rank, 0, m - 1)], g)  # (M,)

    def scatter(x, y):
        return x.at[target].set(y.astype(x.dtype), mode="drop")

    out = jax.tree_util.tree_map(scatter, buf, cand)
    out = dataclasses.replace(out, valid=buf.valid.at[target].set(True, mode="drop"))
    written = jnp.zeros((g,), bool).at[target].set(True, mode="drop")
    overflow = jnp.sum(cand.valid.astype(jnp.int32)) - jnp.sum(ok.astype(jnp.int32))
    return out, written, overflow


def prune(buf: GaussianBuffer, remove: jax.Array) -> GaussianBuffer:
    """Free the slots in `remove` (G_MAX,) bool and restore the inert filler there."""
    filler = empty_gaussians(buf.capacity, buf.means.dtype)
    return _select(remove, filler, buf)


def quat_to_rotmat(quats: jax.Array) -> jax.Array:
    """(..., 4) (w, x, y, z), not necessarily unit -> (..., 3, 3) rotation matrices."""
    q = quats / jnp.linalg.norm(quats, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def densify(
    buf: GaussianBuffer, clone: jax.Array, split: jax.Array, key: jax.Array
) -> tuple[GaussianBuffer, jax.Array, jax.Array]:
    """Clone the Gaussians in `clone` and split those in `split` (both (G_MAX,) bool).

    Clone: an exact copy (all fields, kf_id included) goes into a free slot. Split: two children
    at parent + R(q) e, e ~ N(0, diag(s^2)) (s = the parent's standard deviations, as
    MonoGS's `torch.normal(0, stds)`), log-scales log(s / 1.6), other fields copied; the parent is
    removed — the first child takes the parent's slot, the second a free slot. Slots are
    disjoint-safe: a slot in both masks is split only.

    Returns (buffer, written (G_MAX,) slots (re)allocated, overflow () copies/children dropped).
    """
    split = split & buf.valid
    clone = clone & buf.valid & ~split
    scales = jnp.exp(buf.log_scales)
    rot = quat_to_rotmat(buf.quats)  # (G, 3, 3)
    # drawn slot-major: slot g's noise does not depend on the capacity (see `grow`)
    eps = jax.random.normal(key, (buf.capacity, 2, 3), buf.means.dtype) * scales[:, None]
    offsets = jnp.einsum("gij,gkj->kgi", rot, eps)  # (2, G, 3)
    child_scales = buf.log_scales - jnp.log(1.6)

    first = dataclasses.replace(buf, means=buf.means + offsets[0], log_scales=child_scales)
    in_place = _select(split, first, buf)
    second = dataclasses.replace(
        buf, means=buf.means + offsets[1], log_scales=child_scales, valid=split
    )
    copies = dataclasses.replace(buf, valid=clone)
    extra = _select(split, second, copies)
    extra = dataclasses.replace(extra, valid=split | clone)
    out, written, overflow = insert(in_place, extra)
    return out, written | split, overflow
