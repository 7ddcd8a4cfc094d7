"""Real trajectories in the synthetic room, and the real-camera nuisances (tiny renders)."""

from __future__ import annotations

import argparse

import cv2
import numpy as onp
import pytest
from scipy.spatial.transform import Rotation, Slerp

from igslam_jax.commands import synth as synth_cmd
from igslam_jax.config import load_config
from igslam_jax.data.nuisance import (
    GAIN_LIMIT,
    GAIN_RAMP_FRAMES,
    gain_schedule,
    sensor_noise,
    vignette_factor,
)
from igslam_jax.data.registry import open_dataset
from igslam_jax.data.synthetic import SyntheticDataset
from igslam_jax.data.synthetic_scene import scene_from_seed
from igslam_jax.data.synthetic_sequence import FAR_WALL, SyntheticSequence
from igslam_jax.data.trajectory_path import (
    BUILTIN_DIR,
    EUROC_T_BS_CAM0,
    ROOM_MARGIN,
    clearance,
    inward_shift,
    load_camera_trajectory,
    place_window,
    rig_heading,
)
from igslam_jax.errors import UserError

W, H = 64, 48
K = (48.0, 48.0, 31.5, 23.5)
SMALL = ["camera.W=64", "camera.H=48", "camera.fx=48.0", "camera.fy=48.0"]
SMALL += ["camera.cx=31.5", "camera.cy=23.5", "camera.W_out=64", "camera.H_out=48"]
# camera looking along the source frame's +x, level: columns = camera x (right), y (down), z
LEVEL = onp.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def _motion(t: onp.ndarray, reach: float = 1.0) -> tuple[onp.ndarray, Rotation]:
    """A smooth handheld-like source path: (N, 3) positions and camera rotations."""
    pos = onp.stack(
        [
            2.0 + reach * 0.15 * onp.sin(0.9 * t),
            -1.0 + reach * 0.1 * t,
            1.4 + 0.04 * onp.sin(2.0 * t),
        ],
        1,
    )
    wobble = Rotation.from_euler("zyx", onp.stack([0.3 * onp.sin(0.5 * t), 0.1 * t, 0.05 * t], 1))
    return pos, wobble * Rotation.from_matrix(LEVEL)


def _write_tum(path, duration=4.0, hz=100.0, reach=1.0):
    t = 1305031098.0 + onp.arange(0.0, duration, 1.0 / hz)
    pos, rot = _motion(t - t[0], reach)
    q = rot.as_quat()  # x y z w
    lines = ["# ground truth trajectory", "# file: 'x.bag'", "# timestamp tx ty tz qx qy qz qw"]
    lines += [" ".join(f"{v:.6f}" for v in (t[i], *pos[i], *q[i])) for i in range(len(t))]
    lines.insert(5, lines[4])  # a repeated mocap sample, as real files have
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_euroc(path, duration=3.0, hz=200.0):
    t_ns = 1403715524907143168 + onp.arange(int(duration * hz)) * int(1e9 / hz)
    tc = (t_ns - t_ns[0]) / 1e9
    pos_c, rot_c = _motion(tc)
    r_bs, t_bs = EUROC_T_BS_CAM0[:3, :3], EUROC_T_BS_CAM0[:3, 3]
    r_wb = rot_c * Rotation.from_matrix(r_bs).inv()  # so that R_WB R_BS = the camera rotation
    p_wb = pos_c - r_wb.apply(t_bs)
    q = r_wb.as_quat()[:, [3, 0, 1, 2]]  # w x y z
    head = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], ..."
    rows = [
        ",".join([str(int(t_ns[i]))] + [f"{v:.9f}" for v in (*p_wb[i], *q[i])] + ["0.0"] * 9)
        for i in range(len(t_ns))
    ]
    path.write_text(head + "\n" + "\n".join(rows) + "\n")
    return path


def _raw(path):
    """Independent read: (M,) seconds from the first pose, (M, 3) positions, Rotation."""
    a = onp.loadtxt(path, comments="#", delimiter="," if path.suffix == ".csv" else None)
    if path.suffix == ".csv":
        t, p, r = a[:, 0] / 1e9, a[:, 1:4], Rotation.from_quat(a[:, [5, 6, 7, 4]])
        p = p + r.apply(EUROC_T_BS_CAM0[:3, 3])
        r = r * Rotation.from_matrix(EUROC_T_BS_CAM0[:3, :3])
    else:
        t, p, r = a[:, 0], a[:, 1:4], Rotation.from_quat(a[:, 4:8])
    _, first = onp.unique(t, return_index=True)
    return t[first] - t[0], p[first], r[first]


def _relative(c2w: onp.ndarray) -> onp.ndarray:
    """(N, 4, 4) poses relative to the first: inv(c2w[0]) @ c2w[i]."""
    return onp.linalg.inv(c2w[0]) @ c2w


def _expected(path, times):
    """(N, 4, 4) source poses at `times` by scipy Slerp + linear positions on the raw file."""
    t, p, r = _raw(path)
    out = onp.tile(onp.eye(4), (len(times), 1, 1))
    out[:, :3, :3] = Slerp(t, r)(times).as_matrix()
    out[:, :3, 3] = onp.stack([onp.interp(times, t, p[:, k]) for k in range(3)], 1)
    return out


def _syn(*overrides: str):
    """Small frames of the built-in scene; its own rig unless a trajectory is given."""
    return load_config(None, [*SMALL, "data.synthetic.trajectory=", *overrides])


@pytest.mark.parametrize("kind", ["tum", "euroc"])
def test_window_matches_independent_resampling_and_keeps_relative_motion(tmp_path, kind):
    path = _write_tum(tmp_path / "gt.txt") if kind == "tum" else _write_euroc(tmp_path / "gt.csv")
    rate = {"tum": 30.0, "euroc": 20.0}[kind]
    scene = scene_from_seed(0)
    traj = load_camera_trajectory(path)
    assert traj.kind == kind and traj.rate == rate
    w = place_window(traj, scene, 0.5, 30, 1.0)
    times = 0.5 + onp.arange(30) / rate
    onp.testing.assert_allclose(w.path_times, times, atol=1e-12)
    onp.testing.assert_allclose(w.timestamps, onp.arange(30) / rate, atol=1e-12)
    src = _expected(path, times)
    # the placement is rigid: relative motions between frames are those of the source
    onp.testing.assert_allclose(_relative(w.c2w), _relative(src), atol=1e-6)
    T = w.c2w @ onp.linalg.inv(src)
    onp.testing.assert_allclose(T, onp.broadcast_to(T[0], T.shape), atol=1e-6)
    onp.testing.assert_allclose(T[0, 2, :3], [0, 0, 1], atol=1e-9)  # a rotation about z only
    onp.testing.assert_allclose(w.c2w[:, :3, 3].mean(0), scene.rig.base, atol=1e-9)
    axes = w.c2w[:, :2, 2] / onp.linalg.norm(w.c2w[:, :2, 2], axis=1, keepdims=True)
    mean = axes.mean(0)
    assert abs(onp.arctan2(mean[1], mean[0]) - rig_heading(scene.rig)) < 1e-6


def test_euroc_camera_is_body_times_extrinsic(tmp_path):
    path = _write_euroc(tmp_path / "data.csv")
    a = onp.loadtxt(path, comments="#", delimiter=",")
    traj = load_camera_trajectory(path)
    T_wb = onp.eye(4)
    T_wb[:3, :3] = Rotation.from_quat(a[7, [5, 6, 7, 4]]).as_matrix()
    T_wb[:3, 3] = a[7, 1:4]
    onp.testing.assert_allclose(traj.c2w[7], T_wb @ EUROC_T_BS_CAM0, atol=1e-9)
    onp.testing.assert_allclose(traj.times[7], 7 / 200.0, atol=1e-6)  # ns read as float64


def test_speed_takes_every_kth_frame_at_the_same_rate(tmp_path):
    path = _write_tum(tmp_path / "gt.txt")
    one = SyntheticSequence.from_config(
        _syn(f"data.synthetic.trajectory={path}", "data.synthetic.num_frames=21").data.synthetic
    )
    two = SyntheticSequence.from_config(
        _syn(
            f"data.synthetic.trajectory={path}",
            "data.synthetic.num_frames=11",
            "data.synthetic.speed=2",
        ).data.synthetic
    )
    onp.testing.assert_allclose(two.timestamps, onp.arange(11) / 30.0, atol=1e-12)
    onp.testing.assert_allclose(_relative(two.c2w), _relative(one.c2w[::2]), atol=1e-6)
    step1 = onp.linalg.norm(onp.diff(one.c2w[:, :3, 3], axis=0), axis=1).mean()
    step2 = onp.linalg.norm(onp.diff(two.c2w[:, :3, 3], axis=0), axis=1).mean()
    assert step2 == pytest.approx(2 * step1, rel=0.01)  # twice as far per frame


def test_window_outside_the_room_or_past_the_end_is_a_user_error(tmp_path):
    far = _write_tum(tmp_path / "far.txt", duration=20.0, hz=50.0, reach=40.0)
    cfg = _syn(f"data.synthetic.trajectory={far}", "data.synthetic.num_frames=300")
    with pytest.raises(UserError, match=r"far\.txt: window .* does not fit the room") as e:
        SyntheticDataset(cfg, cache_dir=None)
    assert "\n" not in str(e.value)
    cfg = _syn(f"data.synthetic.trajectory={far}", "data.synthetic.trajectory_start=19.5")
    with pytest.raises(UserError, match=r"far\.txt: .* runs past the trajectory's end"):
        SyntheticDataset(cfg, cache_dir=None)
    with pytest.raises(UserError, match="trajectory file not found"):
        SyntheticDataset(_syn(f"data.synthetic.trajectory={tmp_path / 'no.txt'}"))


def test_inward_shift_moves_a_window_just_inside_the_walls_and_no_more():
    scene = scene_from_seed(0)
    room = scene.primitives[0]
    lo, hi = room.center - room.half, room.center + room.half
    inside = onp.stack([room.center, room.center + [0.5, -0.4, 0.2]])
    onp.testing.assert_array_equal(inward_shift(scene, inside), 0.0)  # fits: stays put
    # 0.2 m through the near (-y) wall: pushed to exactly the margin, x and z untouched
    through = inside.copy()
    through[:, 1] += lo[1] - 0.2 - through[:, 1].min()
    shift = inward_shift(scene, through)
    assert shift[0] == 0.0 and shift[2] == 0.0
    assert (through + shift)[:, 1].min() == pytest.approx(lo[1] + ROOM_MARGIN)
    # wider than the room along x: centred on that axis
    wide = onp.stack([[lo[0] - 1.0, 0.0, 1.2], [hi[0] + 3.0, 0.0, 1.2]])
    moved = wide + inward_shift(scene, wide)
    assert moved[:, 0].mean() == pytest.approx(room.center[0])


def test_shipped_trajectory_by_name_equals_reading_its_file():
    traj = load_camera_trajectory("fr1_xyz")
    assert traj.kind == "tum" and traj.rate == 30.0 and 11.5 < traj.duration <= 12.0
    rows = onp.loadtxt(BUILTIN_DIR / "fr1_xyz.txt")
    onp.testing.assert_allclose(traj.times, rows[:, 0] - rows[0, 0])
    onp.testing.assert_allclose(traj.c2w[:, :3, 3], rows[:, 1:4])
    with pytest.raises(UserError, match=r"fr9_nothing: trajectory file not found .*fr1_xyz"):
        load_camera_trajectory("fr9_nothing")


def test_room_scale_scales_the_floor_and_frees_long_windows(tmp_path):
    one, big = scene_from_seed(0), scene_from_seed(0, 2.5)
    onp.testing.assert_allclose(big.size, one.size * [2.5, 2.5, 1.0])
    long = _write_tum(tmp_path / "long.txt", duration=30.0, hz=50.0, reach=10.0)
    args = (f"data.synthetic.trajectory={long}", "data.synthetic.num_frames=120")
    args += ("data.synthetic.trajectory_start=0.5",)
    with pytest.raises(UserError, match="does not fit the room"):
        SyntheticDataset(_syn(*args), cache_dir=None)
    seq = SyntheticSequence.from_config(_syn(*args, "data.synthetic.room_scale=2.5").data.synthetic)
    assert clearance(seq.scene, seq.c2w[:, :3, 3]).min() >= 0.0
    rig_key = lambda *o: SyntheticSequence.from_config(_syn(*o).data.synthetic).key  # noqa: E731
    assert rig_key() == "" and rig_key("data.synthetic.room_scale=2.5") != ""  # frame cache key
    with pytest.raises(UserError, match="data.synthetic.room_scale"):
        _syn("data.synthetic.room_scale=0")


def test_synth_traj_writes_a_tum_layout_read_back_with_the_poses(tmp_path, capsys):
    gt = _write_tum(tmp_path / "gt.txt")
    parser = argparse.ArgumentParser()
    synth_cmd.add_arguments(parser)
    out = tmp_path / "seq"
    argv = [str(out), "--format", "tum", "--traj", str(gt), "--traj-start-frame", "15"]
    argv += ["--frames", "4", "--speed", "2"] + sum((["--set", s] for s in SMALL), [])
    assert synth_cmd.main(parser.parse_args(argv)) == 0
    back = open_dataset(load_config(out / "igslam.yaml"))
    assert type(back).__name__ == "TumDataset" and len(back) == 4
    src = _expected(gt, 0.5 + onp.arange(4) * 2 / 30.0)
    onp.testing.assert_allclose(_relative(back.gt_poses), _relative(src), atol=2e-6)
    onp.testing.assert_allclose(back.timestamps - back.timestamps[0], onp.arange(4) / 30, atol=1e-6)
    assert back[0].image.shape == (H, W, 3)


# --- nuisances ---------------------------------------------------------------------------------


def _frames(*overrides: str, n: int = 3, frames=(0,)):
    seq = SyntheticSequence.from_config(
        _syn(f"data.synthetic.num_frames={n}", *overrides).data.synthetic
    )
    return seq, [seq.render(i, K, W, H) for i in frames]


def test_gain_schedule_steps_and_render_ratio():
    g = gain_schedule(300, 30.0, 0.25, seed=3)
    assert g[0] == 1.0 and onp.all((g >= 1 / GAIN_LIMIT) & (g <= GAIN_LIMIT))
    ratios = g[1:] / g[:-1]
    changing = onp.flatnonzero(onp.abs(ratios - 1) > 1e-12)
    assert len(changing) >= 3 * GAIN_RAMP_FRAMES  # steps every 1-2 s over 10 s
    starts = changing[onp.concatenate([[True], onp.diff(changing) > 1])]
    for s in starts:  # each step: held before, a 3-frame ramp, a factor 1 +- 0.25 * U(0.8, 1.2)
        total = g[s + GAIN_RAMP_FRAMES] / g[s]
        step = max(total, 1 / total) - 1
        assert 0.25 * 0.8 - 1e-9 <= step <= 0.25 * 1.2 + 1e-9
        assert onp.all(onp.abs(ratios[s + GAIN_RAMP_FRAMES : s + 30] - 1) < 1e-12)
    n = int(starts[0]) + GAIN_RAMP_FRAMES + 1
    seq, imgs = _frames("data.synthetic.gain_step=0.25", n=n, frames=(0, n - 1))
    _, ref = _frames(n=n, frames=(0, n - 1))
    onp.testing.assert_array_equal(imgs[0][0], ref[0][0])  # gain 1 at the start
    ok = ref[1][0] * seq.gains[n - 1] < 0.99
    onp.testing.assert_allclose(imgs[1][0][ok], ref[1][0][ok] * seq.gains[n - 1], rtol=1e-5)


def test_sensor_noise_std_and_quantisation():
    rng = onp.random.default_rng(0)
    flat = onp.full((200, 200, 3), 0.5, onp.float32)
    noisy = sensor_noise(flat, 0.01, 4e-4, rng)
    assert noisy.std() == pytest.approx(onp.sqrt(0.01**2 + 4e-4 * 0.5), rel=0.03)
    _, (clean,) = _frames()
    _, (a,) = _frames("data.synthetic.read_noise=0.02")
    _, (b,) = _frames("data.synthetic.read_noise=0.02")
    onp.testing.assert_array_equal(a[0], b[0])  # deterministic from the seed
    onp.testing.assert_allclose(a[0] * 255, onp.rint(a[0] * 255), atol=1e-3)  # 8-bit levels
    mid = (clean[0] > 0.1) & (clean[0] < 0.9)
    assert (a[0] - clean[0])[mid].std() == pytest.approx(0.02, rel=0.15)
    onp.testing.assert_array_equal(a[1], clean[1])  # depth untouched


def test_vignette_falls_off_as_cos4_of_the_ray_angle():
    _, (clean,) = _frames()
    _, (vig,) = _frames("data.synthetic.vignette=1.0")
    factor = vignette_factor(W, H, K, 1.0)
    u, v = onp.meshgrid(onp.arange(W), onp.arange(H))
    theta = onp.arctan(onp.hypot((u - K[2]) / K[0], (v - K[3]) / K[1]))
    onp.testing.assert_allclose(factor, onp.cos(theta) ** 4, rtol=1e-5)
    r = onp.hypot(u - K[2], v - K[3]).ravel()
    order = onp.argsort(r)
    assert onp.all(onp.diff(factor.ravel()[order]) <= 1e-7)  # monotone in the radius
    onp.testing.assert_allclose(vig[0], clean[0] * factor[:, :, None], rtol=1e-5, atol=1e-7)


def test_blur_is_the_mean_of_subframe_renders_along_the_path():
    seq, ((rgb, depth),) = _frames(
        "data.synthetic.blur_exposure=0.2", "data.synthetic.blur_samples=3", n=4, frames=(2,)
    )
    scene = scene_from_seed(0)
    times = 2 / 30.0 + onp.array([-0.2 / 3, 0.0, 0.2 / 3])  # rig time of the 3 sub-frames
    subs = [scene.render(c, K, W, H) for c in scene.rig.poses(times)]
    onp.testing.assert_allclose(rgb, onp.mean([s[0] for s in subs], axis=0), atol=1e-6)
    onp.testing.assert_array_equal(depth, subs[1][1])  # depth of the frame's own pose
    assert onp.abs(rgb - subs[1][0]).mean() > 1e-3  # and the motion did blur it


def test_lowtex_flattens_the_far_wall_only():
    seq, (lt,) = _frames("data.synthetic.lowtex=0.95")
    _, (ref,) = _frames()
    o, rot = seq.c2w[0][:3, 3], seq.c2w[0][:3, :3]
    u, v = onp.meshgrid(onp.arange(W), onp.arange(H))
    d = onp.stack([(u - K[2]) / K[0], (v - K[3]) / K[1], onp.ones_like(u, float)], -1) @ rot.T
    t, prim, face = seq.scene.cast(o, d.reshape(-1, 3).T)
    wall = ((prim == 0) & (face == FAR_WALL)).reshape(H, W)
    assert wall.mean() > 0.2
    assert lt[0][wall].std(0).mean() < 0.25 * ref[0][wall].std(0).mean()
    near = cv2.dilate(wall.astype(onp.uint8), onp.ones((3, 3), onp.uint8)) > 0  # sub-samples
    onp.testing.assert_array_equal(lt[0][~near], ref[0][~near])
