"""TUM / EuRoC trajectory files against evo's readers, scipy rotations and hand-made bad files."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from igslam_jax.errors import UserError
from igslam_jax.io.trajectory import (
    matrix_to_quat_xyzw,
    quat_xyzw_to_matrix,
    read_euroc_groundtruth,
    read_tum_trajectory,
    write_tum_trajectory,
)


def test_quaternion_helpers_match_scipy():
    rot = Rotation.random(500, random_state=0)
    np.testing.assert_allclose(quat_xyzw_to_matrix(rot.as_quat()), rot.as_matrix(), atol=1e-12)
    q = matrix_to_quat_xyzw(rot.as_matrix())
    assert np.all(q[:, 3] >= 0)
    ref = rot.as_quat()
    ref = np.where(ref[:, 3:] < 0, -ref, ref)
    np.testing.assert_allclose(q, ref, atol=1e-12)
    # 180-degree rotations (w = 0) are the hard case for the trace formula.
    flips = Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix()
    np.testing.assert_allclose(quat_xyzw_to_matrix(matrix_to_quat_xyzw(flips)), flips, atol=1e-12)


def test_tum_reader_matches_evo(evo_data):
    from evo.tools import file_interface

    path = evo_data / "freiburg1_xyz-groundtruth.txt"
    t, c2w = read_tum_trajectory(path)
    traj = file_interface.read_tum_trajectory_file(str(path))
    assert len(t) == traj.num_poses == 3000
    np.testing.assert_array_equal(t, traj.timestamps)
    np.testing.assert_allclose(c2w, np.stack(traj.poses_se3), atol=1e-12)


def test_euroc_reader_matches_evo(evo_data):
    from evo.tools import file_interface

    path = evo_data / "V102_groundtruth.csv"
    t, T_wb = read_euroc_groundtruth(path)
    traj = file_interface.read_euroc_csv_trajectory(str(path))
    assert len(t) == traj.num_poses
    np.testing.assert_array_equal(t, traj.timestamps)
    np.testing.assert_allclose(T_wb, np.stack(traj.poses_se3), atol=1e-12)


def test_write_read_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    n = 40
    c2w = np.tile(np.eye(4), (n, 1, 1))
    c2w[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    c2w[:, :3, 3] = rng.normal(0, 3, (n, 3))
    t = 1305031102.175304 + np.arange(n) / 30.0
    path = tmp_path / "traj.txt"
    write_tum_trajectory(path, t, c2w)
    t2, c2w2 = read_tum_trajectory(path)
    np.testing.assert_allclose(t2, t, atol=1e-9, rtol=0)
    np.testing.assert_allclose(c2w2, c2w, atol=1e-9)
    assert path.read_text().startswith("#")
    assert [p.name for p in tmp_path.iterdir()] == ["traj.txt"]  # no temporary file left


def test_write_replaces_atomically(tmp_path):
    path = tmp_path / "traj.txt"
    path.write_text("old\n")
    write_tum_trajectory(path, np.zeros(1), np.eye(4)[None])
    assert read_tum_trajectory(path)[0].tolist() == [0.0]


@pytest.mark.parametrize(
    "body, line, match",
    [
        ("# c\n\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n", 4, "columns"),
        ("1 0 0 0 0 0 0 1\n2 0 0 x 0 0 0 1\n", 2, "non-numeric"),
        ("1 0 0 0 0 0 0 1\n\n2 0 0 0 0 0 0 0\n", 3, "quaternion"),
        ("1 0 0 nan 0 0 0 1\n", 1, "non-finite"),
    ],
)
def test_tum_malformed_lines(tmp_path, body, line, match):
    path = tmp_path / "bad.txt"
    path.write_text(body)
    with pytest.raises(UserError, match=rf"^{path}:{line}: .*{match}"):
        read_tum_trajectory(path)


def test_missing_and_empty_files(tmp_path):
    with pytest.raises(UserError, match="not found"):
        read_tum_trajectory(tmp_path / "nope.txt")
    (tmp_path / "empty.txt").write_text("# only a comment\n")
    with pytest.raises(UserError, match="no poses"):
        read_tum_trajectory(tmp_path / "empty.txt")


def test_euroc_malformed_line(tmp_path):
    good = "1403715273262142976," + ",".join(["0"] * 3 + ["1", "0", "0", "0"] + ["0"] * 9)
    path = tmp_path / "data.csv"
    path.write_text(f"#timestamp,...\n{good}\n{good[:-2]}\n")
    with pytest.raises(UserError, match=rf"^{path}:3: expected 17"):
        read_euroc_groundtruth(path)
    path.write_text(f"#timestamp,...\n{good}\n")
    t, T = read_euroc_groundtruth(path)
    assert t[0] == pytest.approx(1403715273.262142976)
    np.testing.assert_allclose(T[0], np.eye(4))


@pytest.mark.parametrize(
    "stamps, expect",
    [
        ([1.0, 2.0, 3.0, 4.0], []),
        ([1.0, 2.0, 2.0, 3.0], ["gt.txt:6: duplicate timestamp 2.000000 s (as on line 5;"]),
        ([1.0, 3.0, 2.0, 4.0], ["gt.txt:6: timestamp 2.000000 s is earlier than line 5's"]),
        ([2.0, 1.0, 2.0, 3.0], ["gt.txt:6: duplicate", "gt.txt:5: timestamp 1.000000 s"]),
    ],
)
def test_repeated_and_decreasing_timestamps_are_warned_naming_the_line(
    tmp_path, capsys, stamps, expect
):
    """A duplicate or an out-of-order timestamp changes what the nearest-time association
    picks: reading the file warns, naming the first such line, and still returns every row."""
    path = tmp_path / "gt.txt"
    rows = [f"{t} {i} 0 0 0 0 0 1" for i, t in enumerate(stamps)]
    path.write_text("# a\n# b\n# c\n" + "\n".join(rows) + "\n")
    t, _ = read_tum_trajectory(path)
    np.testing.assert_array_equal(t, stamps)
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == len(expect)
    for line, start in zip(lines, expect, strict=True):
        assert line.startswith("warning: ") and start in line, line
