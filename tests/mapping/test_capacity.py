"""Capacity buckets: the bucket rule, and a map grown through the buckets equals (to float
rounding) the map of a buffer that holds g_max slots from the start (insertions and
densification included)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as onp
from slam_tiny import OFFICIAL_INSERTION

from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.mapping.capacity import bucket, insert_bound, slots_needed
from igslam_jax.mapping.sequence import ground_truth_keyframes, map_sequence

TINY_MAP = [
    "camera.H=24", "camera.W=32", "camera.fx=24", "camera.fy=24", "camera.cx=15.5",
    "camera.cy=11.5", "camera.H_out=24", "camera.W_out=32", "data.synthetic.num_frames=9",
    "mapping.g_max=800", "mapping.iters_per_level=2", "mapping.window_size=2",
    "mapping.k_tile=64", "mapping.mask_kernel=8", "mapping.post_processing=false",
    "mapping.densify_every=4", "mapping.densify_offset=2", "mapping.densify_grad=1e-7",
    "mapping.percent_dense=1e-4",  # every densified Gaussian splits: random children
    *OFFICIAL_INSERTION, "mapping.pyramid_scales=[1.0]", "mapping.thetas=[6.0]",
]  # fmt: skip


def test_buckets_double_up_to_g_max_and_cover_a_densification():
    cfg = load_config(None, ["mapping.g_max=200000", "mapping.g_start=16384", *OFFICIAL_INSERTION])
    cfg = cfg.mapping
    assert [bucket(cfg, n) for n in (1, 16384, 16385, 40000, 150000, 10**6)] == [
        16384, 16384, 32768, 65536, 200000, 200000
    ]  # fmt: skip
    m = insert_bound(cfg, 240, 320)  # 3 levels at theta 17.2 / 52.4 / 102.4
    assert m == 1817 + 938 + 750  # 153x204, 192x256, 240x320 pixels
    ticks = 3 * cfg.iters_per_level + 1  # counters 1..ticks hold no densify tick (50 mod 150)
    assert slots_needed(cfg, 5000, 0, 240, 320) == 5000 + m
    assert slots_needed(cfg, 5000, 50 - ticks, 240, 320) == 2 * (5000 + m)  # tick 50 inside
    assert slots_needed(cfg, 5000, 50, 240, 320) == 5000 + m


def test_grown_map_equals_the_fixed_capacity_map():
    cfg = load_config(None, TINY_MAP)
    ds = SyntheticDataset(cfg, cache_dir=None)
    fr = [ds[i] for i in (0, 4, 8)]
    kfs = ground_truth_keyframes(fr)
    hyper, key = cfg.hyper.to_hyper(), jax.random.PRNGKey(0)
    runs = {}
    for g_start in (200, 800):
        m = dataclasses.replace(cfg.mapping, g_start=g_start)
        runs[g_start] = map_sequence(m, hyper, kfs, key)[0]
    grown, fixed = runs[200], runs[800]
    assert int(fixed.overflow_densify) == int(fixed.overflow_insert) == 0
    n = int(fixed.gaussians.valid.sum())
    assert n > 200 and int(fixed.step) > cfg.mapping.densify_offset  # it grew, it densified
    cap = grown.gaussians.capacity
    for a, b in zip(
        jax.tree_util.tree_leaves(grown), jax.tree_util.tree_leaves(fixed), strict=True
    ):
        a, b = onp.asarray(a), onp.asarray(b)
        if a.shape != b.shape:  # per-Gaussian: the fixed buffer's slots beyond `cap` are free
            a, b = a, b[:cap]
        if a.dtype.kind == "f":  # XLA vectorises other shapes differently: float rounding
            onp.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
        else:
            onp.testing.assert_array_equal(a, b)
    assert not fixed.gaussians.valid[cap:].any()
