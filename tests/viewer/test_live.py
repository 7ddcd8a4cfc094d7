"""`igslam run --viewer`'s hook on a stand-in of the loop's state: the page follows the
keyframe buffer (added, moved, dropped keyframes; each check is a browser that connects and
leaves, and the updates after it left go on), sends the map every N keyframes only, and a
failing viewer warns once and leaves the run alone; without viser, `--viewer` is refused in
one line. The real loop runs the hook in test_run_cmd."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as onp
import pytest
import viser_client
from slam_tiny import TINY
from viewer_run import random_gaussians

from igslam_jax import cli
from igslam_jax.io.trajectory import matrix_to_quat_xyzw
from igslam_jax.viewer.live import LiveViewer, c2w_from_poses
from igslam_jax.viewer.scene import Camera
from igslam_jax.viewer.server import start_server

KF_MAX, G_MAX = 8, 200
CAMERA = Camera(fx=48.0, fy=48.0, cx=31.5, cy=23.5, height=48, width=64)


def _poses(c2w: onp.ndarray) -> onp.ndarray:
    """The tracker's world->camera wxyz_xyz (K, 7) of camera->world (K, 4, 4)."""
    w2c = onp.linalg.inv(c2w)
    q = matrix_to_quat_xyzw(w2c[:, :3, :3])
    return onp.concatenate([q[:, [3, 0, 1, 2]], w2c[:, :3, 3]], axis=1)


def _c2w(frames, lift=0.0) -> onp.ndarray:
    """A camera moving along x and turning about y, one pose per stream index (`lift` m higher
    in z, as bundle adjustment might move them)."""
    out = []
    for f in frames:
        a = 0.05 * f
        m = onp.eye(4)
        m[:3, :3] = [[onp.cos(a), 0, onp.sin(a)], [0, 1, 0], [-onp.sin(a), 0, onp.cos(a)]]
        m[:3, 3] = [0.1 * f, 0.02 * f * f / 10, lift]
        out.append(m)
    return onp.asarray(out)


def _state(frames, num_g, lift=0.0):
    """The fields of `SlamState` the hook reads, for keyframes at stream indices `frames`."""
    k = len(frames)
    poses = onp.tile([1.0, 0, 0, 0, 0, 0, 0], (KF_MAX, 1))
    poses[:k] = _poses(_c2w(frames, lift))
    frame = onp.full(KF_MAX, -1, onp.int32)
    frame[:k] = frames
    g = random_gaussians(G_MAX)
    g = type(g)(**{**vars(g), "valid": onp.arange(G_MAX) < num_g})
    images = onp.zeros((KF_MAX, 48, 64, 3), onp.uint8) + onp.arange(KF_MAX)[:, None, None, None]
    kf = SimpleNamespace(poses=poses, frame=frame, images=images)
    state = SimpleNamespace(tracker=SimpleNamespace(kf=kf), mapper=SimpleNamespace(gaussians=g))
    out = {"num_keyframes": onp.int32(k), "num_gaussians": onp.int32(num_g), "is_keyframe": True}
    return state, out


@pytest.fixture
def live():
    server = start_server(0)
    gt = _c2w(range(40))
    yield LiveViewer(server, CAMERA, gt, "sim3", 40, map_every=2, renderer=None), server.get_port()
    server.stop()


def _frusta(nodes):
    return sorted(int(k[-6:]) for k, v in nodes.items() if v["type"] == "CameraFrustumMessage")


def test_page_follows_the_keyframes(live):
    viewer, port = live
    viewer.update(*_state([0, 4, 9], 100), frame=9)
    nodes = viser_client.scene(port)
    assert _frusta(nodes) == [0, 4, 9] and viser_client.splat_count(nodes["/map"]) == 100
    est = viser_client.segments(nodes["/trajectory/estimate"])
    onp.testing.assert_allclose(est[:, 0], _c2w([0, 4])[:, :3, 3], atol=1e-6)
    assert viser_client.segments(nodes["/trajectory/ground_truth"]).shape == (2, 2, 3)

    viewer.update(*_state([0, 4, 9, 13], 150), frame=13)  # one keyframe more: no new map yet
    nodes = viser_client.scene(port)
    assert _frusta(nodes) == [0, 4, 9, 13] and viser_client.splat_count(nodes["/map"]) == 100

    # frame 4 dropped, 2 more (the map is sent again), and every keyframe moved up by 0.5 m
    viewer.update(*_state([0, 9, 13, 17, 20], 180, lift=0.5), frame=20)
    nodes = viser_client.scene(port)
    assert _frusta(nodes) == [0, 9, 13, 17, 20] and viser_client.splat_count(nodes["/map"]) == 180
    onp.testing.assert_allclose(
        nodes["/keyframes/frame000013"]["position"], _c2w([13], 0.5)[0, :3, 3]
    )
    gt = viser_client.segments(nodes["/trajectory/ground_truth"])
    # the stand-in's ground truth is the estimate itself: aligned, it lies on it
    onp.testing.assert_allclose(gt, viser_client.segments(nodes["/trajectory/estimate"]), atol=1e-5)


def test_c2w_from_poses_inverts_the_tracker_layout():
    c2w = _c2w([3, 11])
    onp.testing.assert_allclose(c2w_from_poses(_poses(c2w)), c2w, atol=1e-12)


def test_a_failing_viewer_warns_once(live, capsys):
    viewer, _ = live

    def broken(*_):
        raise ConnectionError("browser went away")

    viewer.page.show_keyframes = broken
    viewer.update(*_state([0, 4, 9], 100), frame=9)
    viewer.update(*_state([0, 4, 9, 13], 100), frame=13)
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["warning: viewer stopped (ConnectionError: browser went away); the run goes on"]
    assert viewer.page is None


def test_run_viewer_without_viser_says_how_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None)
    sets = [a for k in [*TINY, "data.max_frames=5"] for a in ("--set", k)]
    code = cli.main(["run", "--out", str(tmp_path / "run"), "--viewer", *sets])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and 'pip install -e ".[viewer]"' in err[0], err
    assert not (tmp_path / "run").exists()  # refused before the run directory is made
