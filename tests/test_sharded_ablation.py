"""The batched (vmapped) mapping ablation sharded over 2 forced host devices equals the same
batch on one device (same Gaussian count, rendered PSNR within 0.05 dB per batch member). Runs in a subprocess with XLA_FLAGS=--xla_force_host_platform_device_count=2
(the flag must be set before JAX starts)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

SCRIPT = r"""
import json, sys
import jax, jax.numpy as jnp, numpy as onp
from igslam_jax.config import load_config, stack_hypers
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.mapping.mapper import init_mapper
from igslam_jax.mapping.sequence import _compiled, keyframe_data, map_sequence_batched

assert len(jax.devices()) == 2, jax.devices()
cfg = load_config(None, [
    "camera.H=24", "camera.W=32", "camera.fx=24", "camera.fy=24", "camera.cx=15.5",
    "camera.cy=11.5", "camera.H_out=24", "camera.W_out=32", "data.synthetic.num_frames=9",
    "mapping.g_max=800", "mapping.iters_per_level=2", "mapping.window_size=2",
    "mapping.k_tile=64", "mapping.mask_kernel=8", "mapping.post_process_iters=4",
    "mapping.insert_mask=all",  # no coverage render inside the cycle: a smaller program
])
ds = SyntheticDataset(cfg, cache_dir=None)
fr = [ds[i] for i in (0, 4, 8)]
kfs = keyframe_data(
    onp.stack([f.image for f in fr]), onp.stack([f.gt_depth for f in fr]),
    onp.stack([onp.linalg.inv(f.gt_pose) for f in fr]).astype(onp.float32),
    fr[0].intrinsics.astype(onp.float32),
)
hypers = stack_hypers([cfg.hyper.to_hyper(lr_means_init=v, lr_means_final=v) for v in (1e-5, 1e-3)])
key = jax.random.PRNGKey(3)
mapped, post = map_sequence_batched(cfg.mapping, hypers, kfs, key)
sharded = len(post.gaussians.means.sharding.device_set)

cycle, pp = _compiled(cfg.mapping, True)  # the same program, every array on one device
d0 = jax.devices()[0]
st = init_mapper(cfg.mapping, 3, key)
st = jax.tree_util.tree_map(lambda x: jax.device_put(jnp.broadcast_to(x, (2,) + x.shape), d0), st)
h1 = jax.device_put(hypers, d0)
for slot in range(3):
    st, _ = cycle(st, kfs, jnp.int32(slot), h1)
ref = pp(st, kfs, h1)
a, b = jax.tree_util.tree_leaves(post), jax.tree_util.tree_leaves(ref)
err = max(float(onp.max(onp.abs(onp.asarray(x, float) - onp.asarray(y, float)), initial=0.0))
          for x, y in zip(a, b))
diff_batch = float(onp.max(onp.abs(onp.asarray(post.gaussians.means[0] - post.gaussians.means[1]))))
from igslam_jax.evaluation import evaluate_map
ev = (onp.stack([f.image for f in fr]), onp.stack([f.gt_depth for f in fr]),
      onp.asarray(kfs.viewmats), onp.asarray(kfs.intrinsics), cfg.mapping)
pick = lambda s, b: jax.tree_util.tree_map(lambda x: jax.device_get(x)[b], s)
psnr = [[evaluate_map(pick(s, b).gaussians, *ev)["psnr"] for b in range(2)] for s in (post, ref)]
print(json.dumps({"sharded_devices": sharded, "max_abs_diff": err, "batch_differs": diff_batch,
                  "num_gaussians": int(post.gaussians.valid[0].sum()),
                  "num_gaussians_ref": int(ref.gaussians.valid[0].sum()), "psnr": psnr}))
"""


def test_two_device_sharded_equals_unsharded():
    # Keeps the suite's other XLA flags (conftest.py: optimisation level 0, ~1/3 less compile).
    flags = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    env = dict(os.environ, XLA_FLAGS=flags.strip())
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, env=env, timeout=1200
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["sharded_devices"] == 2  # the batch axis really was split over the devices
    assert res["num_gaussians"] > 0
    assert res["batch_differs"] > 0  # the two schedules gave different maps
    # Same program, same inputs; the partitioned program may round differently, and Adam's
    # first steps (m / sqrt(v) ~ sign(g)) amplify last-bit differences of tiny gradients in
    # single parameters, so the maps are compared by what they render.
    assert res["num_gaussians"] == res["num_gaussians_ref"]
    (s0, s1), (r0, r1) = res["psnr"]
    assert abs(s0 - r0) < 0.05 and abs(s1 - r1) < 0.05, res
