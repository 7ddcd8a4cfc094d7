"""`igslam run` on a tiny synthetic setting: the run directory (trajectory, keyframes, PLY,
renders, plots, metrics), Ctrl-C mid-run leaves a checkpoint and `--resume` ends with exactly
the trajectory and metrics of an uninterrupted run (which serves the live `--viewer` page); the TUM and Replica layouts written by
`igslam synth` run end to end with the shipped dataset configs; a run whose tracking never
initialises says so; an existing --out is refused; an unreadable frame is skipped with a warning
naming it."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time

import jax
import numpy as onp
import pytest
from plyfile import PlyData
from slam_tiny import TINY

from igslam_jax import cli, evaluation
from igslam_jax.commands import run as run_cmd
from igslam_jax.config import load_config
from igslam_jax.errors import UserError
from igslam_jax.io.rundir import METRIC_KEYS
from igslam_jax.io.trajectory import read_tum_trajectory
from igslam_jax.tracking import filler

SETS = [*TINY, "data.max_frames=30", "run.checkpoint_every=10"]
SYNTH_SETS = [k for k in SETS if k.startswith(("camera.", "data.synthetic."))]  # igslam synth's


def _flags(sets):
    return [a for k in sets for a in ("--set", k)]


def _args(out, *extra, sets=SETS):
    return ["run", "--out", str(out), "--no-progress", *_flags(sets), *extra]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("run")
    full = root / "full"
    assert cli.main(_args(full, "--viewer", "--port", "0")) == 0  # the live page changes nothing

    cut = root / "cut"
    orig = run_cmd.SafeFrames.track_input

    def interrupt(self, i, t0):
        if i == 15:
            raise KeyboardInterrupt
        return orig(self, i, t0)

    mp = pytest.MonkeyPatch()
    mp.setattr(run_cmd.SafeFrames, "track_input", interrupt)
    assert cli.main(_args(cut)) == 130
    mp.undo()
    assert (cut / "checkpoint.npz").is_file() and not (cut / "metrics.json").exists()
    assert cli.main(_args(cut, "--resume")) == 0
    return full, cut


def test_run_directory(runs):
    full, _ = runs
    m = json.loads((full / "metrics.json").read_text())
    assert tuple(m)[: len(METRIC_KEYS)] == METRIC_KEYS  # the common keys of every command
    assert all(m[k] is not None for k in METRIC_KEYS if k != "lpips")  # all apply to a run
    assert m["num_frames"] == 30 and m["compilations"] == 1
    assert onp.isfinite(m["ate_rmse_m"]) and onp.isfinite(m["psnr"])
    t, c2w = read_tum_trajectory(full / "trajectory.txt")
    assert len(t) == 30 and onp.all(onp.isfinite(c2w))
    tk, _ = read_tum_trajectory(full / "keyframes.txt")
    assert len(tk) == m["num_keyframes"] and set(tk) <= set(t)
    assert PlyData.read(str(full / "map.ply"))["vertex"].count == m["num_gaussians"]
    renders = sorted(p.name for p in (full / "renders").glob("*.png"))
    per_frame = [
        f"frame{r['frame']:06d}{kind}.png" for r in m["per_frame"] for kind in ("", "_depth")
    ]
    assert renders == sorted(per_frame)  # each render, and its depth-error image
    for name in ("trajectory.png", "psnr_per_frame.png", "config.yaml"):
        assert (full / name).stat().st_size > 0


def test_resume_equals_uninterrupted(runs):
    full, cut = runs
    assert (full / "trajectory.txt").read_text() == (cut / "trajectory.txt").read_text()
    assert (full / "keyframes.txt").read_text() == (cut / "keyframes.txt").read_text()
    a = json.loads((full / "metrics.json").read_text())
    b = json.loads((cut / "metrics.json").read_text())
    for k in ("ate_rmse_m", "psnr", "ssim", "depth_l1_cm", "num_keyframes", "num_gaussians"):
        assert a[k] == b[k], k
    assert (full / "map.ply").read_bytes() == (cut / "map.ply").read_bytes()


def _tiny_sets_for(config: str) -> list[str]:
    """--set overrides, after SETS, that give `config` the tiny run's tracking, mapping,
    evaluation and hyper values (so the run reuses the compiled tiny step); its `data` section
    and its camera's depth scale stay the dataset's."""
    tiny, other = load_config(None, SETS), load_config(config, SETS)
    sets = []
    for section in ("tracking", "mapping", "eval", "hyper"):
        for f in dataclasses.fields(getattr(tiny, section)):
            value = getattr(getattr(tiny, section), f.name)
            if value != getattr(getattr(other, section), f.name):
                sets.append(f"{section}.{f.name}={json.dumps(value)}")
    return sets


# the programs of the tiny run that other runs with the same program config reuse
SHARED = {"jit_slam_step", "jit_post_processing", "jit_fill_chunk", "jit_eval_render"}


@pytest.fixture
def compiled(monkeypatch):
    """Module names of the programs compiled (or read from the disk cache) during a test."""
    names = []
    compile_or_get_cached = jax._src.compiler.compile_or_get_cached

    def recording(backend, computation, *a, **k):
        names.append(str(computation.operation.attributes["sym_name"]).strip('"'))
        return compile_or_get_cached(backend, computation, *a, **k)

    monkeypatch.setattr(jax._src.compiler, "compile_or_get_cached", recording)
    return names


def test_dataset_layouts_run_end_to_end(runs, tmp_path, compiled):
    """The tiny scene written by `igslam synth` in the TUM and the Replica layout, run with
    configs/tum.yaml and configs/replica.yaml: the readers, the depth scales and the evaluation
    against each layout's ground truth give what the built-in scene gives (its images are
    written as 8-bit PNGs, so tracking sees slightly other pixels), and neither run compiles a
    step or a finish program of its own (the Replica depth scale differs: it is not part of the
    programs' static config)."""
    ref = json.loads((runs[0] / "metrics.json").read_text())
    for fmt in ("tum", "replica"):
        data, out = tmp_path / fmt, tmp_path / f"run_{fmt}"
        assert (
            cli.main(["synth", str(data), "--format", fmt, "--frames", "30", *_flags(SYNTH_SETS)])
            == 0
        )
        compiled.clear()
        assert cli.main(["run", "--data", str(data), "--config", f"{fmt}.yaml", "--out", str(out),
                         "--no-progress", *_flags([*SETS, *_tiny_sets_for(f"{fmt}.yaml")])]) == 0  # fmt: skip
        assert not SHARED & set(compiled), (fmt, compiled)
        m = json.loads((out / "metrics.json").read_text())
        assert m["num_frames"] == 30 and m["tracking_initialized"]
        assert abs(m["num_keyframes"] - ref["num_keyframes"]) <= 2, (fmt, m["num_keyframes"])
        assert m["ate_rmse_m"] < 2 * ref["ate_rmse_m"] + 0.002, (fmt, m["ate_rmse_m"])
        assert abs(m["psnr"] - ref["psnr"]) < 1.0, (fmt, m["psnr"], ref["psnr"])
        assert abs(m["depth_l1_cm"] / ref["depth_l1_cm"] - 1) < 0.05, (fmt, m["depth_l1_cm"])


def test_run_that_never_initialises_says_so(runs, tmp_path, capsys, compiled):
    """Tracking that never reaches its warmup (the motion threshold is too high here) says so,
    builds no map and skips post-processing; the other `Hyper` value compiles no program of its
    own (it is traced, not part of the static config)."""
    out = tmp_path / "still"

    def never(*args, **kwargs):
        raise AssertionError("no filler and no render for a tracker that never initialised")

    mp = pytest.MonkeyPatch()
    mp.setattr(filler, "fill_trajectory", never)
    mp.setattr(evaluation, "render_frames", never)
    try:
        sets = [*SETS, "data.max_frames=10", "hyper.motion_thresh=100"]
        assert cli.main(_args(out, sets=sets)) == 0
    finally:
        mp.undo()
    assert not SHARED & set(compiled), compiled
    err = capsys.readouterr().err
    assert "tracking never initialised" in err and "hyper.motion_thresh = 100" in err
    assert run_cmd.NO_MAP in err
    m = json.loads((out / "metrics.json").read_text())
    assert not m["tracking_initialized"] and m["num_keyframes"] == 1
    assert m["num_gaussians"] == 0 and m["no_post"] is None  # no post-processing of no map
    assert m["seconds"].get("post_processing") is None
    assert m["psnr"] is None and m["num_eval_frames"] == 0
    _, c2w = read_tum_trajectory(out / "trajectory.txt")  # every frame: the keyframe's pose
    onp.testing.assert_allclose(c2w, onp.broadcast_to(onp.eye(4), (10, 4, 4)), atol=1e-6)


def test_run_with_no_readable_frame_is_refused(runs, tmp_path, capsys):
    """Every image of another size than camera.H x W: one error line naming the dataset and
    frame 0's problem, exit code 2 (the loop ran on blank frames; no metrics are written)."""
    data = tmp_path / "tum"
    assert (
        cli.main(["synth", str(data), "--format", "tum", "--frames", "6", *_flags(SYNTH_SETS)]) == 0
    )
    capsys.readouterr()
    sets = [*SETS, "camera.H=40"]
    argv = ["run", "--data", str(data), "--config", str(data / "igslam.yaml"), "--out",
            str(tmp_path / "o"), "--no-progress", *_flags(sets)]  # fmt: skip
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "tum: no frame could be read (frame 0: " in err and "expected 64x40" in err
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_existing_out_is_refused(runs, capsys):
    full, _ = runs
    assert cli.main(_args(full)) == 2
    assert "--resume" in capsys.readouterr().err


class _Flaky:
    name = "flaky"
    timestamps = onp.arange(4, dtype=float)
    gt_poses = None

    def __len__(self):
        return 4

    def __getitem__(self, i):
        from igslam_jax.data.frame import Frame

        if i == 2:
            raise UserError("/data/rgb/0002.png: cannot decode image")
        img = onp.full((6, 8, 3), 0.1 * (i + 1), onp.float32)
        return Frame(index=i, timestamp=float(i), image=img, intrinsics=onp.ones(4))


def test_unreadable_frame_is_skipped_with_a_warning(capsys):
    frames = run_cmd.SafeFrames(_Flaky(), (6, 8))
    inputs = [frames.track_input(i, 0.0) for i in range(4)]
    assert "0002.png" in capsys.readouterr().err
    assert frames.bad.keys() == {2}
    onp.testing.assert_array_equal(onp.asarray(inputs[2].image), 0.0)  # blank: tracker skips it
    onp.testing.assert_allclose(onp.asarray(inputs[3].image), 0.4)
    again = run_cmd.SafeFrames(_Flaky(), (6, 8))
    images = [again[i].image for i in range(4)]  # in order, as the trajectory filler reads
    onp.testing.assert_allclose(images[2], 0.2)  # the previous readable image stands in


def test_ctrl_c_while_the_first_step_compiles_exits_130_and_resumes(runs, tmp_path):
    """SIGINT to a real `igslam run` process while its first step is being compiled (traced,
    lowered and compiled, or read from the suite's compilation cache, while the precompile
    thread builds the finish programs: it aborted with SIGABRT there): it stops after that step
    (exit code 130, no abort, no traceback), and `--resume` then ends with exactly the
    uninterrupted run's trajectory."""
    out = tmp_path / "cut"
    cmd = [sys.executable, "-m", "igslam_jax.cli", *_args(out)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        while not (out / "config.yaml").exists():  # written right before the first step
            assert proc.poll() is None, proc.communicate()[1]
            time.sleep(0.05)
        time.sleep(0.5)  # inside the first step: tracing alone takes seconds
        proc.send_signal(signal.SIGINT)
        err = proc.communicate(timeout=600)[1]
    finally:
        proc.kill()
    assert proc.returncode == 130, err
    for crash in ("Traceback", "terminate called", "Fatal Python error"):
        assert crash not in err, err
    assert "stopping after the current step" in err
    assert "interrupted after frame 1;" in err, err  # the signal came during the first step
    assert (out / "checkpoint.npz").is_file() and not (out / "metrics.json").exists()
    assert cli.main(["run", "--out", str(out), "--resume", "--no-progress"]) == 0
    full, _ = runs
    assert (out / "trajectory.txt").read_text() == (full / "trajectory.txt").read_text()


class _NoDepth(_Flaky):
    def __getitem__(self, i):
        from igslam_jax.data.frame import DepthUnreadable

        frame = super().__getitem__(i if i != 2 else 1)
        if i == 2:
            raise DepthUnreadable("/data/depth/0002.png: cannot read depth image", frame)
        return frame


def test_a_frame_whose_depth_is_unreadable_is_kept_without_depth(capsys):
    """A zero-byte depth PNG loses the frame its depth only: its image is tracked (it used to
    skip the whole frame), with one warning naming the file."""
    frames = run_cmd.SafeFrames(_NoDepth(), (6, 8))
    inputs = [frames.track_input(i, 0.0) for i in range(4)]
    assert "0002.png" in capsys.readouterr().err
    assert frames.bad == {} and frames.no_depth.keys() == {2}
    onp.testing.assert_allclose(onp.asarray(inputs[2].image), 0.2)  # its own image, tracked
    assert frames[2].gt_depth is None


def test_no_readable_frame_is_found_before_anything_compiles(capsys):
    from igslam_jax.commands.frames import first_readable

    class _Unreadable(_Flaky):
        def __getitem__(self, i):
            raise UserError(f"/data/rgb/{i:04d}.png: cannot read image")

    assert first_readable(_Flaky()) == 0
    with pytest.raises(UserError, match=r"flaky: no frame could be read \(frame 0: /data/rgb/0000"):
        first_readable(_Unreadable())
