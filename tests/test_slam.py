"""`slam_step` over a 100-frame tiny synthetic run: one compilation while keyframes are added
and removed and mapping cycles insert Gaussians, and the mapper only ever maps
keyframe slots that tracking no longer moves (at most count - 2); `finish` (its final global BA
and last cycles through the same compiled step) and `evaluate` give finite metrics with an ATE
cross-checked against a direct alignment (evo)."""

from __future__ import annotations

import jax
import numpy as onp
import pytest
from slam_tiny import TINY

from igslam_jax import slam
from igslam_jax.config import load_config
from igslam_jax.data.synthetic import SyntheticDataset


@pytest.fixture(scope="module")
def run():
    cfg = load_config(None, TINY)
    ds = SyntheticDataset(cfg, cache_dir=None)
    state = slam.init_state(cfg, cfg.hyper.to_hyper(), ds[0])
    step = slam.make_step()
    outs = []
    for i in range(len(ds)):
        state, out = step(state, slam.frame_input(ds[i], ds.timestamps[0]))
        outs.append(jax.device_get(out) | {"next_map": int(state.next_map)})
    return cfg, ds, step, state, outs


def test_no_retrace_over_100_frames(run):
    cfg, ds, step, state, outs = run
    assert len(outs) == 100
    assert step._cache_size() == 1
    m = jax.device_get(state.tracker.metrics)
    assert int(m["keyframes_added"]) >= 8 and int(m["removed"]) >= 1
    cycles = sum(bool(o["mapped"]) for o in outs)
    assert cycles >= 4
    levels = len(cfg.mapping.pyramid_scales)
    assert int(state.mapper.step) == cycles * (levels * cfg.mapping.iters_per_level + 1)
    g = [int(o["num_gaussians"]) for o in outs]
    assert max(g) > 0


def test_mapper_takes_only_settled_keyframes(run):
    _, _, _, _, outs = run
    for o in outs:
        if o["mapped"]:
            assert o["next_map"] - 1 <= int(o["num_keyframes"]) - 2
    mapped_slots = [o["next_map"] - 1 for o in outs if o["mapped"]]
    assert mapped_slots == list(range(len(mapped_slots)))  # in order, one per cycle


def test_finish_and_evaluate(run, monkeypatch):
    from evo.core.geometry import umeyama_alignment

    cfg, ds, _, state, _ = run
    before = jax.device_get(state.tracker.metrics)
    traced = []
    track_step = slam.track.track_step
    monkeypatch.setattr(
        slam.track, "track_step", lambda *a, **k: traced.append(1) or track_step(*a, **k)
    )
    compiled = []  # module names of the programs compiled (or read from the disk cache)
    compile_or_get_cached = jax._src.compiler.compile_or_get_cached

    def recording(backend, computation, *a, **k):
        compiled.append(str(computation.operation.attributes["sym_name"]).strip('"'))
        return compile_or_get_cached(backend, computation, *a, **k)

    monkeypatch.setattr(jax._src.compiler, "compile_or_get_cached", recording)
    own = {"jit_post_processing", "jit_fill_chunk", "jit_eval_render"}
    slam.precompile_finish(slam.finish_specs(state))  # (a test run before may have compiled them)
    compiled.clear()
    res = slam.finish(state, ds)
    assert not traced  # final global BA and last cycles ran in the run's compiled step
    assert res.c2w.shape == (100, 4, 4) and onp.all(onp.isfinite(res.c2w))
    assert res.mapper_no_post is not None
    assert int(res.state.next_map) == len(res.kf_frames)  # every keyframe mapped at the end
    after = res.metrics
    assert after["global_ba_runs"] == int(before["global_ba_runs"]) + 1  # the final global BA
    for k in ("frames", "keyframes_added", "skipped", "duplicate"):  # no frame was counted
        assert after[k] == int(before[k]), k
    assert int(state.next_map) < len(res.kf_frames)  # the caller's state is left as it was
    ev = slam.evaluate(res, ds)
    assert not own & set(compiled)  # finish and evaluate reused the precompiled programs
    im = ev["images"]
    assert im["num_eval_frames"] > 0 and onp.isfinite(im["psnr"]) and onp.isfinite(im["ssim"])
    assert {r["frame"] for r in ev["per_frame"]}.isdisjoint(set(res.kf_frames.tolist()))
    est, gt = res.c2w[:, :3, 3], ds.gt_poses[:, :3, 3]
    R, t, s = umeyama_alignment(est.T, gt.T, True)
    ref = onp.sqrt(onp.mean(onp.sum((s * est @ R.T + t - gt) ** 2, axis=1)))
    onp.testing.assert_allclose(ev["trajectory"]["ate_rmse_m"], ref, rtol=1e-6)
