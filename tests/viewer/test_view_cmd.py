"""`igslam view`: a real process serving a small finished run, read back by a websocket client
that speaks viser's protocol (what a browser receives and sends: a click on a keyframe, the
toggle), a run whose dataset is gone, and the command's one-line errors."""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import sys
import threading

import numpy as onp
import pytest
import viser_client
from plyfile import PlyData
from viewer_run import KEYFRAMES, NUM_FRAMES

from igslam_jax import cli
from igslam_jax.io.trajectory import read_tum_trajectory
from igslam_jax.viewer.run_dir import load_run


def _terminal_sigint() -> None:
    """In the child before exec: SIGINT as in a terminal (default action, not blocked), whatever
    the test worker inherited or changed."""
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _signal_state(pid: int) -> str:
    """The process's blocked / ignored / caught signal masks (Linux), for a failure message."""
    try:
        lines = open(f"/proc/{pid}/status").read().splitlines()
    except OSError:
        return "no /proc status"
    return " ".join(x for x in lines if x.startswith(("SigBlk", "SigIgn", "SigCgt", "State")))


@pytest.fixture(scope="module")
def served(run_dir):
    """(port, the scene a browser receives) of `igslam view run_dir --port 0`."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "igslam_jax.cli", "view", str(run_dir), "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        preexec_fn=_terminal_sigint,
    )
    try:
        out = []
        for line in proc.stdout:
            out.append(line)
            found = re.match(r"viewer: http://localhost:(\d+)", line)
            if found:
                break
        assert found, "".join(out)
        out.append(next(proc.stdout))
        assert "ssh -N -L" in out[-1]  # the forwarding hint
        # keep reading: on a loaded machine XLA's slow-compilation warnings alone can fill the
        # pipe, and a process blocked writing to it never gets to exit
        threading.Thread(target=lambda: out.extend(proc.stdout), daemon=True).start()
        port = int(found.group(1))
        yield port, viser_client.scene(port)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=180)
        except subprocess.TimeoutExpired:
            code = f"still running; {_signal_state(proc.pid)}"
        finally:
            proc.kill()
        assert code == 0, f"{code}\n" + "".join(out)[-4000:]


def test_scene_holds_the_run(served, run_dir):
    _, nodes = served
    n_ply = PlyData.read(str(run_dir / "map.ply"))["vertex"].count
    assert nodes["/map"]["type"] == "GaussianSplatsMessage"
    assert viser_client.splat_count(nodes["/map"]) == n_ply
    frusta = sorted(k for k, v in nodes.items() if v["type"] == "CameraFrustumMessage")
    n_kf = len(read_tum_trajectory(run_dir / "keyframes.txt")[0])
    assert frusta == [f"/keyframes/frame{f:06d}" for f in KEYFRAMES] and len(frusta) == n_kf
    assert all(nodes[k]["props"]["_image_data"] for k in frusta)  # the thumbnails
    est = viser_client.segments(nodes["/trajectory/estimate"])
    gt = viser_client.segments(nodes["/trajectory/ground_truth"])
    assert est.shape == gt.shape == (NUM_FRAMES - 1, 2, 3)
    _, c2w = read_tum_trajectory(run_dir / "trajectory.txt")
    onp.testing.assert_allclose(est[:, 0], c2w[:-1, :3, 3], atol=1e-6)
    # the ground truth is brought into the map frame: it lies on the estimate (which is an
    # exact similarity transform of it), up to the float32 transport
    onp.testing.assert_allclose(gt, est, atol=1e-5)


def test_user_errors(run_dir, tmp_path, capsys, monkeypatch):
    def error(*args):
        capsys.readouterr()
        code = cli.main(["view", *args])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        return err

    assert "not a directory" in error(str(tmp_path / "nothing"))
    no_map = shutil.copytree(run_dir, tmp_path / "run")
    (no_map / "map.ply").unlink()
    assert f"{no_map / 'map.ply'}: missing" in error(str(no_map))
    assert "--port: must be in 0..65535, got 70000" in error(str(run_dir), "--port", "70000")
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None)
    assert 'pip install -e ".[viewer]"' in error(str(run_dir))


def _gui(replay: list[dict], kind: str, **props) -> str:
    """The uuid of the GUI element of message type `kind` whose props include `props`."""
    (uuid,) = [
        m["uuid"]
        for m in replay
        if m["type"] == kind and all(m["props"].get(k) == v for k, v in props.items())
    ]
    return uuid


def _updates(received: list[dict], uuid: str, key: str) -> list:
    return [
        m["updates"][key]
        for m in received
        if m["type"] == "GuiUpdateMessage" and m["uuid"] == uuid and key in m["updates"]
    ]


def test_click_a_keyframe_then_toggle(served, run_dir):
    """A click on a frustum moves that browser's camera to the keyframe and shows its input
    frame; the toggle shows the map rendered from there instead. (The camera goes to the one
    client, the panel to all: the two arrive in either order.)"""
    port, _ = served
    replay = viser_client.interact(port, [])[0]
    button = _gui(replay, "GuiButtonGroupMessage", label="Show")
    image = _gui(replay, "GuiImageMessage")
    caption = _gui(replay, "GuiMarkdownMessage", _markdown="Click a keyframe's frustum.")
    frame = KEYFRAMES[2]
    click = {
        "type": "SceneNodeClickMessage", "name": f"/keyframes/frame{frame:06d}",
        "instance_index": None, "ray_origin": (0.0, 0.0, 0.0), "ray_direction": (0.0, 0.0, 1.0),
        "screen_pos": (0.5, 0.5), "modifier": None,
    }  # fmt: skip
    toggle = {"type": "GuiUpdateMessage", "uuid": button, "updates": {"value": "rendered map"}}
    _, clicked, toggled = viser_client.interact(
        port,
        [
            (
                [viser_client.camera_message(), click],
                lambda got: (
                    _updates(got, image, "_data")
                    and any(m["type"] == "SetCameraPositionMessage" for m in got)
                ),
            ),
            ([toggle], lambda got: _updates(got, image, "_data")),
        ],
    )
    moved = [m["position"] for m in clicked if m["type"] == "SetCameraPositionMessage"]
    _, kf_c2w = read_tum_trajectory(run_dir / "keyframes.txt")
    onp.testing.assert_allclose(moved[-1], kf_c2w[2, :3, 3], atol=1e-6)
    assert (
        _updates(clicked, caption, "_markdown")[-1]
        == f"Keyframe at frame {frame}: its input frame."
    )
    assert _updates(toggled, caption, "_markdown")[-1] == (
        f"Keyframe at frame {frame}: the map from its pose."
    )
    assert _updates(toggled, image, "_data")[-1] != _updates(clicked, image, "_data")[-1]


def test_run_whose_dataset_is_gone(run_dir, tmp_path, capsys):
    """The run's own files are shown; the ground truth and thumbnails are left out, warned."""
    moved = shutil.copytree(run_dir, tmp_path / "run")
    config = (moved / "config.yaml").read_text()
    gone = tmp_path / "gone"
    config = config.replace("dataset: synthetic\n  path: ''", f"dataset: tum\n  path: {gone}")
    (moved / "config.yaml").write_text(config)
    run = load_run(moved)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("warning: dataset of") and str(gone) in err[0]
    assert run.ground_truth is None and all(k.image is None for k in run.keyframes)
    assert len(run.keyframes) == len(KEYFRAMES) and run.estimate.shape == (NUM_FRAMES, 3)
