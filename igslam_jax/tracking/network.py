"""The DROID network in flax linen, NHWC: feature and context encoders, ConvGRU update operator.

Modules are pure descriptions; the parameters live outside as a pytree (the SLAM state carries
it) with this layout, mirroring the `droid.pth` keys (`.<index>` becomes `_<index>`):

    params = {"fnet": {...}, "cnet": {...}, "update": {...}}
    params["fnet"]["layer2_0"]["downsample_0"]["kernel"]   # (1, 1, 32, 64) HWIO
    params["update"]["gru"]["convz"]["kernel"]              # (3, 3, 448, 128)

The functional boundary is `encode_features`, `encode_context` and `apply_update`; all three are
jittable with static shapes and differentiable in every input and in the params.

Precision: everything runs in the dtype of the inputs and params (float32 as converted). The
PyTorch parity tests (1e-4 relative) run on CPU; on GPUs XLA may use TF32 for float32 convs
unless `jax.default_matmul_precision("highest")` is set.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

Params = dict[str, Any]

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
MOTION_CLAMP = 64.0
ETA_SCALE = 0.01


def _conv(features: int, k: int, stride: int = 1, name: str | None = None) -> nn.Conv:
    """k×k conv with bias and explicit symmetric padding k//2 (never 'SAME': DROID pads explicitly, and 'SAME' differs for strided convs)."""
    p = k // 2
    return nn.Conv(features, (k, k), strides=stride, padding=((p, p), (p, p)), name=name)


def instance_norm(x: jax.Array, eps: float = 1e-5) -> jax.Array:
    """Parameter-free instance norm over H, W per sample and channel (biased variance).

    Args:
        x: (..., H, W, C).
    """
    mean = jnp.mean(x, axis=(-3, -2), keepdims=True)
    var = jnp.mean(jnp.square(x - mean), axis=(-3, -2), keepdims=True)
    return (x - mean) * jax.lax.rsqrt(var + eps)


def normalize_image(image: jax.Array) -> jax.Array:
    """ImageNet normalization of an RGB image in [0, 1].

    Args:
        image: (..., H, W, 3) RGB in [0, 1].
    """
    mean = jnp.asarray(IMAGENET_MEAN, image.dtype)
    std = jnp.asarray(IMAGENET_STD, image.dtype)
    return (image - mean) / std


class ResBlock(nn.Module):
    """Residual block: two 3×3 convs, 1×1 strided shortcut when stride ≠ 1."""

    features: int
    stride: int
    instance: bool

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """x: (N, H, W, C_in) -> (N, H/stride, W/stride, features)."""
        norm = instance_norm if self.instance else (lambda t: t)
        y = nn.relu(norm(_conv(self.features, 3, self.stride, name="conv1")(x)))
        y = nn.relu(norm(_conv(self.features, 3, name="conv2")(y)))
        if self.stride != 1:
            x = norm(_conv(self.features, 1, self.stride, name="downsample_0")(x))
        return nn.relu(x + y)


class BasicEncoder(nn.Module):
    """DROID's feature (`fnet`: instance norm, 128) / context (`cnet`: no norm, 256) encoder."""

    output_dim: int
    instance: bool

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """x: (N, H, W, 3) normalized image, H and W multiples of 8 -> (N, H/8, W/8, output_dim)."""
        norm = instance_norm if self.instance else (lambda t: t)
        x = nn.relu(norm(_conv(32, 7, 2, name="conv1")(x)))
        for layer, (dim, stride) in enumerate(((32, 1), (64, 2), (128, 2)), start=1):
            x = ResBlock(dim, stride, self.instance, name=f"layer{layer}_0")(x)
            x = ResBlock(dim, 1, self.instance, name=f"layer{layer}_1")(x)
        return _conv(self.output_dim, 1, name="conv2")(x)


class ConvGRU(nn.Module):
    """ConvGRU with a global-context gate; hidden size 128."""

    hidden: int = 128

    @nn.compact
    def __call__(self, net: jax.Array, x: jax.Array) -> jax.Array:
        """net: (E, h, w, 128) hidden state; x: (E, h, w, 320) = [inp, corr, motion] features."""
        glo = nn.sigmoid(_conv(self.hidden, 1, name="w")(net)) * net
        glo = jnp.mean(glo, axis=(1, 2), keepdims=True)  # (E, 1, 1, 128)
        hx = jnp.concatenate([net, x], axis=-1)
        z = nn.sigmoid(
            _conv(self.hidden, 3, name="convz")(hx) + _conv(self.hidden, 1, name="convz_glo")(glo)
        )
        r = nn.sigmoid(
            _conv(self.hidden, 3, name="convr")(hx) + _conv(self.hidden, 1, name="convr_glo")(glo)
        )
        q = jnp.tanh(
            _conv(self.hidden, 3, name="convq")(jnp.concatenate([r * net, x], axis=-1))
            + _conv(self.hidden, 1, name="convq_glo")(glo)
        )
        return (1 - z) * net + z * q


class GraphAgg(nn.Module):
    """Per-source-frame damping and upsampling mask.

    The scatter-mean over edges sharing a source frame is a static-shape `segment_sum` over the
    fixed edge capacity; invalid edges contribute nothing.
    """

    num_frames: int

    @nn.compact
    def __call__(
        self, net: jax.Array, ii: jax.Array, valid: jax.Array
    ) -> tuple[jax.Array, jax.Array]:
        """net: (E, h, w, 128); ii: (E,) int source frame in [0, N); valid: (E,) bool.

        Returns:
            eta: (N, h, w) = 0.01·softplus(·); upmask: (N, h, w, 576).
        """
        a = nn.relu(_conv(128, 3, name="conv1")(net))
        wgt = valid.astype(a.dtype)
        seg = jnp.where(valid, ii, 0)
        total = jax.ops.segment_sum(a * wgt[:, None, None, None], seg, self.num_frames)
        count = jax.ops.segment_sum(wgt, seg, self.num_frames)
        b = total / jnp.maximum(count, 1.0)[:, None, None, None]
        b = nn.relu(_conv(128, 3, name="conv2")(b))
        eta = ETA_SCALE * nn.softplus(_conv(1, 3, name="eta_0")(b))[..., 0]
        upmask = _conv(8 * 8 * 9, 1, name="upmask_0")(b)
        return eta, upmask


class UpdateModule(nn.Module):
    """DROID's update operator: encoders, ConvGRU, flow/weight heads, GraphAgg."""

    num_frames: int

    @nn.compact
    def __call__(
        self,
        net: jax.Array,
        inp: jax.Array,
        corr: jax.Array,
        motion: jax.Array,
        ii: jax.Array,
        valid: jax.Array,
    ) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
        """See `apply_update` for shapes."""
        c = nn.relu(_conv(128, 1, name="corr_encoder_0")(corr))
        c = nn.relu(_conv(128, 3, name="corr_encoder_2")(c))
        m = nn.relu(_conv(128, 7, name="flow_encoder_0")(motion))
        m = nn.relu(_conv(64, 3, name="flow_encoder_2")(m))
        net = ConvGRU(name="gru")(net, jnp.concatenate([inp, c, m], axis=-1))
        delta = _conv(2, 3, name="delta_2")(nn.relu(_conv(128, 3, name="delta_0")(net)))
        weight = nn.sigmoid(
            _conv(2, 3, name="weight_2")(nn.relu(_conv(128, 3, name="weight_0")(net)))
        )
        eta, upmask = GraphAgg(self.num_frames, name="agg")(net, ii, valid)
        return net, delta, weight, eta, upmask


FNET = BasicEncoder(128, instance=True)
CNET = BasicEncoder(256, instance=False)


def _flax_init(key: jax.Array) -> Params:
    """Flax's own initialization, traced on a tiny 64×64 input (used for shapes only)."""
    k1, k2, k3 = jax.random.split(key, 3)
    img = jnp.zeros((1, 64, 64, 3), jnp.float32)
    feat = jnp.zeros((1, 8, 8, 128), jnp.float32)
    update = UpdateModule(1).init(
        k3,
        feat,
        feat,
        jnp.zeros((1, 8, 8, 196), jnp.float32),
        jnp.zeros((1, 8, 8, 4), jnp.float32),
        jnp.zeros((1,), jnp.int32),
        jnp.ones((1,), bool),
    )
    return {
        "fnet": FNET.init(k1, img)["params"],
        "cnet": CNET.init(k2, img)["params"],
        "update": update["params"],
    }


@functools.cache
def param_shapes() -> Params:
    """The params tree as `jax.ShapeDtypeStruct` leaves (kernels HWIO, biases (O,))."""
    return jax.eval_shape(_flax_init, jax.random.key(0))


@jax.jit
def init_params(key: jax.Array) -> Params:
    """Random parameters with the layout and shapes of a converted `droid.pth`.

    Kernels are LeCun-normal (std 1/sqrt(kh·kw·in)), biases zero: for tests and for training from
    scratch; real tracking loads converted `droid.pth` weights (`convert.load_params`).

    Args:
        key: PRNG key.
    """
    leaves, treedef = jax.tree.flatten(param_shapes())
    kernels = [s for s in leaves if len(s.shape) == 4]
    # one normal draw sliced into all kernels (one RNG op compiles far faster than 51)
    z = jax.random.normal(key, (sum(math.prod(s.shape) for s in kernels),), jnp.float32)
    out, start = [], 0
    for s in leaves:
        if len(s.shape) == 1:
            out.append(jnp.zeros(s.shape, s.dtype))
            continue
        n = math.prod(s.shape)
        fan_in = s.shape[0] * s.shape[1] * s.shape[2]
        out.append((z[start : start + n].reshape(s.shape) / math.sqrt(fan_in)).astype(s.dtype))
        start += n
    return jax.tree.unflatten(treedef, out)


def encode_features(params: Params, images: jax.Array) -> jax.Array:
    """Matching features of each frame (`fnet`).

    Args:
        params: network parameters (see module docstring).
        images: (N, H, W, 3) RGB in [0, 1]; H, W multiples of 8.

    Returns:
        fmap: (N, H/8, W/8, 128).
    """
    return FNET.apply({"params": params["fnet"]}, normalize_image(images))


def encode_context(params: Params, images: jax.Array) -> tuple[jax.Array, jax.Array]:
    """GRU hidden-state initializer and static context of each frame (`cnet`).

    Args:
        params: network parameters.
        images: (N, H, W, 3) RGB in [0, 1]; H, W multiples of 8.

    Returns:
        net: (N, H/8, W/8, 128) = tanh(first 128 channels);
        inp: (N, H/8, W/8, 128) = relu(last 128 channels).
    """
    c = CNET.apply({"params": params["cnet"]}, normalize_image(images))
    return jnp.tanh(c[..., :128]), nn.relu(c[..., 128:])


def motion_features(coords0: jax.Array, coords1: jax.Array, target: jax.Array) -> jax.Array:
    """Motion input of the update operator: [coords1 − coords0, target − coords1].

    Args:
        coords0: (h, w, 2) or (E, h, w, 2) pixel grid (x, y) of the source frame.
        coords1: (E, h, w, 2) current reprojection into the target frame.
        target: (E, h, w, 2) previous GRU target.

    Returns:
        (E, h, w, 4), unclamped (`apply_update` clamps to ±64).
    """
    return jnp.concatenate([coords1 - coords0, target - coords1], axis=-1)


def apply_update(
    params: Params,
    net: jax.Array,
    inp: jax.Array,
    corr: jax.Array,
    motion: jax.Array,
    ii: jax.Array,
    valid: jax.Array,
    num_frames: int,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """One application of DROID's update operator over a fixed-capacity edge list.

    Edge e runs from source frame `ii[e]` to some target frame; the target index is not needed
    here (it enters only through `corr` and `motion`). `num_frames` must be static under jit.

    Args:
        params: network parameters (only `params["update"]` is read).
        net: (E, h, w, 128) GRU hidden state per edge.
        inp: (E, h, w, 128) context of each edge's source frame (`inp[ii]`, from `encode_context`).
        corr: (E, h, w, 196) `corr_lookup` of the edge's pyramid at its current `coords1`.
        motion: (E, h, w, 4) `motion_features(...)`; clamped to [−64, 64] here.
        ii: (E,) int32 source frame per edge, in [0, num_frames).
        valid: (E,) bool; invalid edges are inert: their inputs are zeroed (any NaN in them is
            harmless), they do not enter the per-frame aggregation, and they return `net`
            unchanged, `delta` = 0 and `weight` = 0.
        num_frames: N, the number of frame slots of `eta` / `upmask`.

    Returns:
        net: (E, h, w, 128) new hidden state.
        delta: (E, h, w, 2) flow revision (Δx, Δy); the new BA target is `coords1 + delta`.
        weight: (E, h, w, 2) confidence in (0, 1) for x and y.
        eta: (N, h, w) damping 0.01·softplus(·) per source frame. Frames that are the source of
            no valid edge get the value of an all-zero aggregate: ignore them.
        upmask: (N, h, w, 576) convex-upsampling logits per source frame (`convex_upsample`);
            same caveat for frames without a valid edge.
    """
    keep = valid[:, None, None, None]
    net_in = jnp.where(keep, net, 0.0)
    inp = jnp.where(keep, inp, 0.0)
    corr = jnp.where(keep, corr, 0.0)
    motion = jnp.where(keep, jnp.clip(motion, -MOTION_CLAMP, MOTION_CLAMP), 0.0)
    new_net, delta, weight, eta, upmask = UpdateModule(num_frames).apply(
        {"params": params["update"]}, net_in, inp, corr, motion, ii, valid
    )
    new_net = jnp.where(keep, new_net, net)
    delta = jnp.where(keep, delta, 0.0)
    weight = jnp.where(keep, weight, 0.0)
    return new_net, delta, weight, eta, upmask
