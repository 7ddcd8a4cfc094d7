"""The built-in synthetic scene: determinism, exact depth, multi-view consistency, writers."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as onp
import pytest

from igslam_jax.commands import synth as synth_cmd
from igslam_jax.config import load_config
from igslam_jax.data.registry import open_dataset
from igslam_jax.data.synthetic import (
    DEPTH_SCALE,
    JPEG_QUALITY,
    TUM_T0,
    SyntheticDataset,
    write_synthetic,
)
from igslam_jax.data.synthetic_scene import (
    Cylinder,
    Sphere,
    SyntheticScene,
    camera_path,
    sample_texture,
    scene_from_seed,
)
from igslam_jax.errors import UserError
from igslam_jax.io.trajectory import quat_xyzw_to_matrix

K_SMALL = (60.0, 60.0, 39.5, 29.5)  # the default camera (fx 120 at 160 x 120) at half size
W_SMALL, H_SMALL = 80, 60


def _cfg(*overrides: str):
    """The built-in scene on its own rig (the tests below compare with `scene.rig`)."""
    return load_config(None, ["data.synthetic.trajectory=", *overrides])


def _rays(c2w, intrinsics, width, height):
    """Independent pinhole rays: origin (3,), world directions (H, W, 3) with camera z = 1."""
    fx, fy, cx, cy = intrinsics
    u, v = onp.meshgrid(onp.arange(width, dtype=float), onp.arange(height, dtype=float))
    cam = onp.stack([(u - cx) / fx, (v - cy) / fy, onp.ones_like(u)], -1)
    return c2w[:3, 3], cam @ c2w[:3, :3].T


# --- signed distances (independent of the ray caster): > 0 in free space ----------------------


def _sdf(prim, p: onp.ndarray) -> onp.ndarray:
    """Signed distance (m) of points p (M, 3) to a primitive; positive in the room's free space."""
    if isinstance(prim, Sphere):
        return onp.linalg.norm(p - prim.center, axis=1) - prim.radius
    if isinstance(prim, Cylinder):
        radial = onp.linalg.norm(p[:, :2] - prim.center, axis=1) - prim.radius
        mid, half = (prim.z0 + prim.z1) / 2, (prim.z1 - prim.z0) / 2
        axial = onp.abs(p[:, 2] - mid) - half
        q = onp.stack([radial, axial], 1)
        return onp.linalg.norm(onp.maximum(q, 0), axis=1) + onp.minimum(q.max(1), 0)
    c, s = onp.cos(prim.yaw), onp.sin(prim.yaw)
    rot = onp.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    q = onp.abs((p - prim.center) @ rot) - prim.half
    outside = onp.linalg.norm(onp.maximum(q, 0), axis=1) + onp.minimum(q.max(1), 0)
    return -outside if prim.inside else outside


def _scene_sdf(scene: SyntheticScene, p: onp.ndarray) -> onp.ndarray:
    return onp.min([_sdf(prim, p) for prim in scene.primitives], axis=0)


# --- determinism -------------------------------------------------------------------------------


def test_same_seed_same_frames_other_seed_differs():
    a, b, c = SyntheticScene.from_seed(3), SyntheticScene.from_seed(3), SyntheticScene.from_seed(4)
    ta, pa = a.camera_path(12, 30.0)
    tb, pb = b.camera_path(12, 30.0)
    tc, pc = c.camera_path(12, 30.0)
    onp.testing.assert_array_equal(pa, pb)
    onp.testing.assert_allclose(ta, onp.arange(12) / 30.0)
    assert onp.abs(pa[:, :3, 3] - pc[:, :3, 3]).max() > 0.05  # another path
    ra, rb = a.render(pa[7], K_SMALL, W_SMALL, H_SMALL), b.render(pb[7], K_SMALL, W_SMALL, H_SMALL)
    onp.testing.assert_array_equal(ra[0], rb[0])
    onp.testing.assert_array_equal(ra[1], rb[1])
    rc = c.render(pa[7], K_SMALL, W_SMALL, H_SMALL)  # another layout and textures, same pose
    assert onp.abs(ra[0] - rc[0]).mean() > 0.05
    assert onp.abs(ra[1] - rc[1]).mean() > 0.01
    onp.testing.assert_array_equal(camera_path(3, 12, 30.0)[1], pa)


def test_render_output_types_and_poses_are_rigid():
    scene = scene_from_seed(0)
    _, c2w = scene.camera_path(5, 30.0)
    rgb, depth = scene.render(c2w[2], K_SMALL, W_SMALL, H_SMALL)
    assert rgb.shape == (H_SMALL, W_SMALL, 3) and rgb.dtype == onp.float32
    assert depth.shape == (H_SMALL, W_SMALL) and depth.dtype == onp.float32
    assert 0.0 <= rgb.min() and rgb.max() <= 1.0
    rot = c2w[:, :3, :3]
    onp.testing.assert_allclose(
        rot @ rot.transpose(0, 2, 1), onp.broadcast_to(onp.eye(3), rot.shape), atol=1e-12
    )
    onp.testing.assert_allclose(onp.linalg.det(rot), 1.0, atol=1e-12)
    onp.testing.assert_array_equal(c2w[:, 3], onp.broadcast_to([0, 0, 0, 1.0], (5, 4)))


# --- exact depth ---------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_depth_is_exact_nearest_surface(seed):
    """Unprojected pixels lie on a surface (|SDF| ~ 0) and the ray before them is free space."""
    scene = scene_from_seed(seed)
    _, c2w = scene.camera_path(40, 30.0)
    for i in (0, 39):
        _, depth = scene.render(c2w[i], K_SMALL, W_SMALL, H_SMALL)
        o, d = _rays(c2w[i], K_SMALL, W_SMALL, H_SMALL)
        p = (o + depth[..., None] * d).reshape(-1, 3)  # z-depth along camera-z-normalised rays
        onp.testing.assert_array_less(onp.abs(_scene_sdf(scene, p)), 2e-5 * depth.max())
        # free space along the ray: every point strictly before the hit is outside all solids
        frac = onp.linspace(0.02, 0.995, 12)
        before = o + (frac[:, None, None] * depth.reshape(1, -1, 1)) * d.reshape(1, -1, 3)
        assert _scene_sdf(scene, before.reshape(-1, 3)).min() > 0.0


def _look_at(eye: onp.ndarray, target: onp.ndarray) -> onp.ndarray:
    """Independent look-at camera-to-world (OpenCV axes, world z up)."""
    z = (target - eye) / onp.linalg.norm(target - eye)
    x = onp.cross(z, [0.0, 0.0, 1.0])
    x /= onp.linalg.norm(x)
    c2w = onp.eye(4)
    c2w[:3, :3] = onp.stack([x, onp.cross(z, x), z], axis=1)
    c2w[:3, 3] = eye
    return c2w


def test_every_primitive_is_hit_exactly():
    """Aim at each piece of furniture: the centre pixel lands on it, all pixels on surfaces."""
    scene = scene_from_seed(2)
    eye = scene.camera_path(1, 30.0)[1][0, :3, 3]
    kinds = set()
    K = (40.0, 40.0, 15.5, 11.5)
    for prim in scene.primitives[1:]:
        c2w = _look_at(eye, prim.bound[0])
        _, depth = scene.render(c2w, K, 32, 24)
        o, d = _rays(c2w, K, 32, 24)
        p = (o + depth[..., None] * d).reshape(-1, 3)
        onp.testing.assert_array_less(onp.abs(_scene_sdf(scene, p)), 1e-4)
        hit = o + depth[11:13, 15:17, None] * d[11:13, 15:17]  # pixels around the centre ray
        if onp.abs(_sdf(prim, hit.reshape(-1, 3))).min() < 1e-4:
            kinds.add(type(prim).__name__)
    assert kinds == {"Box", "Sphere", "Cylinder"}


def test_floor_depth_matches_ray_plane_formula():
    """Where the floor is visible, z-depth = (0 - o_z) / d_z with camera-z-normalised rays."""
    scene = scene_from_seed(0)
    _, c2w = scene.camera_path(30, 30.0)
    o, d = _rays(c2w[10], K_SMALL, W_SMALL, H_SMALL)
    _, depth = scene.render(c2w[10], K_SMALL, W_SMALL, H_SMALL)
    z_floor = -o[2] / onp.where(d[..., 2] < 0, d[..., 2], onp.nan)
    on_floor = onp.isclose(o[2] + depth * d[..., 2], 0.0, atol=1e-4)
    assert on_floor.mean() > 0.1  # the camera looks down at the floor
    onp.testing.assert_allclose(depth[on_floor], z_floor[on_floor], rtol=1e-6)
    # every other pixel sees something in front of the floor
    valid = onp.isfinite(z_floor) & ~on_floor
    assert (depth[valid] < z_floor[valid]).all()


def test_depth_range_and_moderate_motion():
    """Depth stays in ~0.8-5 m and consecutive frames move by a few pixels at 160 x 120."""
    K = (120.0, 120.0, 79.5, 59.5)
    for seed in (0, 1):
        scene = scene_from_seed(seed)
        _, c2w = scene.camera_path(100, 30.0)
        flows = []
        for i in range(0, 99, 6):
            _, depth = scene.render(c2w[i], (30.0, 30.0, 19.5, 14.5), 40, 30, supersample=1)
            assert 0.6 < depth.min() and depth.max() < 5.5
            o, d = _rays(c2w[i], (30.0, 30.0, 19.5, 14.5), 40, 30)
            p = (o + depth[..., None] * d).reshape(-1, 3)
            w2c = onp.linalg.inv(c2w[i + 1])
            q = p @ w2c[:3, :3].T + w2c[:3, 3]
            u = K[0] * q[:, 0] / q[:, 2] + K[2]
            v = K[1] * q[:, 1] / q[:, 2] + K[3]
            u0, v0 = onp.meshgrid(onp.arange(40) * 4 + 1.5, onp.arange(30) * 4 + 1.5)
            flows.append(onp.hypot(u - u0.ravel(), v - v0.ravel()))
        flows = onp.concatenate(flows)
        assert 0.3 < flows.mean() < 4.0 and flows.max() < 10.0
        length = onp.linalg.norm(onp.diff(c2w[:, :3, 3], axis=0), axis=1).sum()
        assert 0.8 < length < 2.5


# --- multi-view consistency ------------------------------------------------------------------


def _edges(depth: onp.ndarray) -> onp.ndarray:
    """Pixels near a depth discontinuity: inverse depth is affine in (u, v) on a plane, so a
    large second difference in the 3 x 3 neighbourhood marks an edge."""
    disp = 1.0 / depth
    dd = onp.zeros_like(disp)
    dd[:, 1:-1] = onp.abs(disp[:, 2:] - 2 * disp[:, 1:-1] + disp[:, :-2])
    dd[1:-1] = onp.maximum(dd[1:-1], onp.abs(disp[2:] - 2 * disp[1:-1] + disp[:-2]))
    return cv2.dilate((dd > 0.01 * disp).astype(onp.uint8), onp.ones((3, 3), onp.uint8)) > 0


def _warp_error(scene, c2w_i, c2w_j, K, width, height, mask=None, warp_pose=None):
    """Forward-warp frame i into j (rendered at c2w_j) with i's depth and the poses c2w_i and
    `warp_pose` (default c2w_j).

    Returns:
        mean |rgb_i - rgb_j(warped)| over `mask` (default: the co-visible pixels away from depth
        edges) and that (H, W) mask.
    """
    rgb_i, depth_i = scene.render(c2w_i, K, width, height)
    rgb_j, depth_j = scene.render(c2w_j, K, width, height)
    o, d = _rays(c2w_i, K, width, height)
    p = o + depth_i[..., None] * d
    w2c = onp.linalg.inv(c2w_j if warp_pose is None else warp_pose)
    q = p @ w2c[:3, :3].T + w2c[:3, 3]
    u = (K[0] * q[..., 0] / q[..., 2] + K[2]).astype(onp.float32)
    v = (K[1] * q[..., 1] / q[..., 2] + K[3]).astype(onp.float32)
    warped = cv2.remap(
        rgb_j, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=-1
    )
    # co-visible: j sees the warped point (interpolated inverse depth agrees), not near an edge
    disp_j = cv2.remap(1.0 / depth_j, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    edge_j = cv2.remap(_edges(depth_j).astype(onp.uint8), u, v, cv2.INTER_NEAREST, borderValue=1)
    ok = (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1) & (q[..., 2] > 0)
    ok &= onp.abs(disp_j * q[..., 2] - 1.0) < 0.01
    ok &= (edge_j == 0) & ~_edges(depth_i)  # edge pixels mix two surfaces
    ok = ok if mask is None else mask
    return float(onp.abs(warped - rgb_i).mean(-1)[ok].mean()), ok


@pytest.mark.parametrize("seed, i, j", [(0, 0, 3), (0, 20, 30), (1, 50, 56)])
def test_multi_view_consistency(seed, i, j):
    """Warping with GT depth and poses reproduces the other view's colours (issue acceptance)."""
    scene = scene_from_seed(seed)
    _, c2w = scene.camera_path(60, 30.0)
    K = (120.0, 120.0, 79.5, 59.5)
    err, covisible = _warp_error(scene, c2w[i], c2w[j], K, 160, 120)
    assert covisible.mean() > 0.5
    assert err < 0.02
    # the same pixels warped with a pose 2 cm off sideways do not match: the check can fail
    off = c2w[j].copy()
    off[:3, 3] += 0.02 * off[:3, 0]
    wrong, _ = _warp_error(scene, c2w[i], c2w[j], K, 160, 120, mask=covisible, warp_pose=off)
    assert wrong > 3 * err


# --- texture richness --------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_texture_is_rich(seed):
    """Few 8 x 8 patches are flat at the working resolution (correlation tracking needs texture)."""
    scene = scene_from_seed(seed)
    _, c2w = scene.camera_path(100, 30.0)
    flat = []
    for i in (0, 49, 99):
        rgb, _ = scene.render(c2w[i], (120.0, 120.0, 79.5, 59.5), 160, 120)
        gray = rgb.mean(-1).reshape(15, 8, 20, 8)
        flat.append((gray.std(axis=(1, 3)) < 0.01).mean())
        assert 0.15 < rgb.mean() < 0.85 and rgb.std() > 0.08
    assert max(flat) < 0.05


# --- dataset -----------------------------------------------------------------------------------


def test_dataset_frames_clipping_and_cache(tmp_path):
    cfg = _cfg(
        "data.synthetic.num_frames=20",
        "data.start_idx=3",
        "data.stride=4",
        "data.max_frames=3",
        "camera.H_out=48",
        "camera.W_out=64",
    )
    ds = SyntheticDataset(cfg, cache_dir=tmp_path)
    assert len(ds) == 3 and ds.name
    t, c2w = camera_path(0, 20, 30.0)
    onp.testing.assert_allclose(ds.timestamps, t[[3, 7, 11]])
    onp.testing.assert_array_equal(ds.gt_poses, c2w[[3, 7, 11]])
    f = ds[1]
    assert f.index == 1 and f.timestamp == pytest.approx(7 / 30.0)
    assert f.image.shape == (48, 64, 3) and f.image.dtype == onp.float32
    assert f.gt_depth.shape == (48, 64) and f.gt_depth.dtype == onp.float32
    onp.testing.assert_allclose(f.intrinsics, cfg.camera.intrinsics_out())
    onp.testing.assert_array_equal(f.gt_pose, c2w[7])
    rgb, depth = scene_from_seed(0).render(c2w[7], cfg.camera.intrinsics_out(), 64, 48)
    onp.testing.assert_array_equal(f.image, rgb)
    onp.testing.assert_array_equal(f.gt_depth, depth)
    assert len(list(tmp_path.rglob("*.npz"))) == 1
    again = SyntheticDataset(cfg, cache_dir=tmp_path)[1]  # served from the disk cache
    onp.testing.assert_array_equal(again.image, rgb)
    with pytest.raises(IndexError):
        ds[3]
    with pytest.raises(UserError, match="data.start_idx"):
        SyntheticDataset(_cfg("data.synthetic.num_frames=5", "data.start_idx=5"), cache_dir=None)


# --- writers -----------------------------------------------------------------------------------


def _small_cfg(*extra: str):
    cam = ("camera.W=64", "camera.H=48", "camera.fx=48.0", "camera.fy=50.0")
    return _cfg("data.synthetic.num_frames=4", *cam, "camera.cx=31.5", "camera.cy=23.0", *extra)


def test_write_tum_layout(tmp_path):
    cfg = _small_cfg()
    out = write_synthetic(tmp_path / "tum", "tum", cfg)
    scene = scene_from_seed(0)
    t, c2w = scene.camera_path(4, 30.0)
    lines = (out / "rgb.txt").read_text().splitlines()
    assert len(lines) == 7 and all(x.startswith("#") for x in lines[:3])
    gt = onp.loadtxt(out / "groundtruth.txt")
    assert (out / "groundtruth.txt").read_text().splitlines()[
        2
    ] == "# timestamp tx ty tz qx qy qz qw"
    onp.testing.assert_allclose(gt[:, 0] - gt[0, 0], t, atol=2e-6)
    onp.testing.assert_allclose(gt[:, 1:4], c2w[:, :3, 3], atol=1e-6)
    onp.testing.assert_allclose(quat_xyzw_to_matrix(gt[:, 4:8]), c2w[:, :3, :3], atol=2e-6)
    for i, line in enumerate(lines[3:]):
        stamp, name = line.split()
        assert float(stamp) == pytest.approx(gt[i, 0], abs=1e-9)
        rgb, depth = scene.render(c2w[i], (48.0, 50.0, 31.5, 23.0), 64, 48)
        img = cv2.cvtColor(cv2.imread(str(out / name)), cv2.COLOR_BGR2RGB)
        onp.testing.assert_array_equal(img, onp.rint(rgb * 255).astype(onp.uint8))
        dep = cv2.imread(str(out / "depth" / f"{stamp}.png"), cv2.IMREAD_UNCHANGED)
        assert dep.dtype == onp.uint16
        onp.testing.assert_allclose(dep / 5000.0, depth, atol=0.5 / 5000.0 + 1e-7)
    assert onp.loadtxt(out / "calib.txt").tolist() == [48.0, 50.0, 31.5, 23.0]
    back = load_config(out / "igslam.yaml")
    assert back.data.dataset == "tum" and back.data.path == str(out.resolve())
    assert back.camera.png_depth_scale == DEPTH_SCALE["tum"] and back.camera.W == 64
    with pytest.raises(UserError, match="refusing to overwrite"):
        write_synthetic(out, "tum", cfg)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_write_replica_layout(tmp_path):
    cfg = _small_cfg("data.synthetic.seed=1")
    (tmp_path / "rep").mkdir()  # an existing empty folder is fine
    out = write_synthetic(tmp_path / "rep", "replica", cfg)
    scene = scene_from_seed(1)
    _, c2w = scene.camera_path(4, 30.0)
    traj = onp.loadtxt(out / "traj.txt")
    assert traj.shape == (4, 16)
    onp.testing.assert_allclose(traj.reshape(4, 4, 4), c2w, atol=1e-9)
    assert sorted(p.name for p in (out / "results").iterdir())[:2] == [
        "depth000000.png",
        "depth000001.png",
    ]
    for i in range(4):
        rgb, depth = scene.render(c2w[i], (48.0, 50.0, 31.5, 23.0), 64, 48)
        img = cv2.cvtColor(
            cv2.imread(str(out / "results" / f"frame{i:06d}.jpg")), cv2.COLOR_BGR2RGB
        )
        # JPEG (quality JPEG_QUALITY): mean error under 2 levels, PSNR > 35 dB
        err = img.astype(float) / 255 - rgb
        assert onp.abs(err).mean() < 2 / 255, JPEG_QUALITY
        assert -10 * onp.log10((err**2).mean()) > 35.0
        dep = cv2.imread(str(out / "results" / f"depth{i:06d}.png"), cv2.IMREAD_UNCHANGED)
        onp.testing.assert_allclose(dep / 6553.5, depth, atol=0.5 / 6553.5 + 1e-7)
    cam = json.loads((out / "cam_params.json").read_text())["camera"]
    assert (cam["w"], cam["h"], cam["fx"], cam["scale"]) == (64, 48, 48.0, 6553.5)


def test_write_refuses_bad_format_and_nonempty(tmp_path):
    cfg = _small_cfg()
    with pytest.raises(UserError, match="format"):
        write_synthetic(tmp_path / "x", "kitti", cfg)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "keep.txt").write_text("x")
    with pytest.raises(UserError, match="refusing"):
        write_synthetic(tmp_path / "full", "replica", cfg)
    assert (tmp_path / "full" / "keep.txt").read_text() == "x"


def test_synth_command(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    synth_cmd.add_arguments(parser)
    args = parser.parse_args(
        [str(tmp_path / "o"), "--format", "tum", "--frames", "2", "--seed", "5"]
        + ["--set", "camera.W=32", "--set", "camera.H=24", "--set", "camera.fx=24.0"]
    )
    assert synth_cmd.main(args) == 0
    assert len(list((tmp_path / "o" / "rgb").iterdir())) == 2
    img = cv2.imread(str(next((tmp_path / "o" / "rgb").iterdir())))
    assert img.shape == (24, 32, 3)
    back = load_config(tmp_path / "o" / "igslam.yaml")
    assert back.data.synthetic.seed == 5 and dataclasses.asdict(back)["camera"]["fx"] == 24.0
    with pytest.raises(UserError):
        synth_cmd.main(parser.parse_args([str(tmp_path / "o"), "--format", "tum", "--frames", "0"]))


# --- round trip through the real readers -------------------------------------------------------


@pytest.mark.parametrize("fmt, fps", [("tum", 30.0), ("tum", 60.0), ("replica", 30.0)])
def test_round_trip_through_reader(tmp_path, fmt, fps):
    """write_synthetic -> igslam.yaml -> the dataset's reader: same frames, poses, intrinsics."""
    cfg = _small_cfg(
        "camera.H_out=48",
        "camera.W_out=64",
        "data.synthetic.trajectory=",  # the rig: its frame rate is data.synthetic.fps
        "data.synthetic.num_frames=5",
        f"data.synthetic.fps={fps}",
    )
    out = write_synthetic(tmp_path / fmt, fmt, cfg)
    back = open_dataset(load_config(out / "igslam.yaml"))
    assert type(back).__name__ == {"tum": "TumDataset", "replica": "ReplicaDataset"}[fmt]
    ref = SyntheticDataset(cfg, cache_dir=None)
    assert len(back) == len(ref) == 5
    onp.testing.assert_allclose(back.gt_poses, ref.gt_poses, atol=1e-6)
    if fmt == "tum":
        onp.testing.assert_allclose(back.timestamps - TUM_T0, ref.timestamps, atol=1e-6)
    for i in range(5):
        a, b = back[i], ref[i]
        onp.testing.assert_allclose(a.intrinsics, b.intrinsics, rtol=1e-12)
        onp.testing.assert_allclose(a.gt_pose, b.gt_pose, atol=1e-6)
        scale = DEPTH_SCALE[fmt]
        onp.testing.assert_allclose(a.gt_depth, b.gt_depth, atol=0.5 / scale + 1e-6)
        if fmt == "tum":  # lossless PNG: exactly the 8-bit quantisation of the float render
            onp.testing.assert_allclose(a.image, onp.rint(b.image * 255) / 255, atol=1e-6)
        else:  # JPEG quality 98, 4:4:4: see test_write_replica_layout
            assert onp.abs(a.image - b.image).mean() < 0.008


def test_texture_lookup_matches_mirror_tiled_bilinear():
    """Mirrored-tiling bilinear lookup == scipy's order-1 interpolation of an explicitly tiled
    texture (numpy 'symmetric' padding = edge-repeating mirror)."""
    from scipy.ndimage import map_coordinates

    rng = onp.random.default_rng(0)
    tex = rng.random((7, 5)).astype(onp.float32)
    s = rng.uniform(-23.0, 31.0, 500)
    t = rng.uniform(-19.0, 25.0, 500)
    pad = 40
    tiled = onp.pad(tex, pad, mode="symmetric")
    ref = map_coordinates(tiled, [t + pad, s + pad], order=1)
    onp.testing.assert_allclose(sample_texture(tex, s, t), ref, atol=1e-5)
    rgb = rng.random((6, 9, 3)).astype(onp.float32)
    got = sample_texture(rgb, s, t)
    for c in range(3):
        tiled = onp.pad(rgb[..., c], pad, mode="symmetric")
        ref = map_coordinates(tiled, [t + pad, s + pad], order=1)
        onp.testing.assert_allclose(got[:, c], ref, atol=1e-5)
