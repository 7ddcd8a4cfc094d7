"""ATE against evo (its Python API and `evo_ape` golden values) on real TUM/EuRoC trajectories."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from igslam_jax import cli
from igslam_jax.errors import UserError
from igslam_jax.eval.ate import associate, ate_from_files, ate_result_from_files, ate_rmse
from igslam_jax.evaluation import trajectory_metrics

# (gt file, estimate file, align, `evo_ape` RMSE in metres)
GOLDEN = [
    ("fr2_desk_groundtruth.txt", "fr2_desk_ORB.txt", "sim3", 0.006123),
    ("freiburg1_xyz-groundtruth.txt", "freiburg1_xyz-rgbdslam.txt", "se3", 0.013470),
    ("V102_groundtruth.csv", "V102.txt", "sim3", 0.083841),
]


def _evo_rmse(gt_path, est_path, align: str, max_diff: float = 0.01) -> float:
    """What `evo_ape tum|euroc GT EST -a [-s]` computes, through evo's Python API."""
    from evo.core import metrics, sync
    from evo.tools import file_interface

    if str(gt_path).endswith(".csv"):
        ref = file_interface.read_euroc_csv_trajectory(str(gt_path))
    else:
        ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff)
    if align != "none":
        est.align(ref, correct_scale=align == "sim3")
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return float(ape.get_statistic(metrics.StatisticsType.rmse))


@pytest.mark.parametrize("gt, est, align, golden", GOLDEN)
def test_real_trajectories_match_evo(evo_data, gt, est, align, golden):
    ours = ate_from_files(evo_data / gt, evo_data / est, align)
    assert ours == pytest.approx(_evo_rmse(evo_data / gt, evo_data / est, align), abs=1e-9)
    assert ours == pytest.approx(golden, abs=1e-6)


def test_other_alignments_match_evo(evo_data):
    gt, est = evo_data / "freiburg1_xyz-groundtruth.txt", evo_data / "freiburg1_xyz-ORB_kf_mono.txt"
    for align in ("sim3", "se3", "none"):
        ours = ate_from_files(gt, est, align)
        assert ours == pytest.approx(_evo_rmse(gt, est, align), abs=1e-9)
    assert ate_from_files(gt, est, "sim3") == pytest.approx(0.009755, abs=1e-6)


def _evo_pairs(t1: np.ndarray, t2: np.ndarray, max_diff: float) -> tuple[list, list]:
    """Index pairs evo keeps, recovered from positions that encode each pose's index."""
    from evo.core import sync
    from evo.core.trajectory import PoseTrajectory3D

    def traj(t):
        xyz = np.zeros((len(t), 3))
        xyz[:, 0] = np.arange(len(t))
        quat = np.tile([1.0, 0, 0, 0], (len(t), 1))
        return PoseTrajectory3D(xyz, quat, t)

    a, b = sync.associate_trajectories(traj(t1), traj(t2), max_diff=max_diff)
    return a.positions_xyz[:, 0].astype(int).tolist(), b.positions_xyz[:, 0].astype(int).tolist()


@pytest.mark.parametrize("seed", range(4))
def test_association_matches_evo_on_random_stamps(seed):
    rng = np.random.default_rng(seed)
    t_gt = np.sort(rng.uniform(0, 10, 300).round(2))  # rounding creates duplicates and ties
    t_est = np.sort(rng.uniform(-0.5, 10.5, 120 + 200 * (seed % 2)).round(2))
    if seed == 3:
        t_est = rng.permutation(t_est)  # unsorted estimate
    for max_diff in (0.005, 0.01, 0.05):
        i_gt, i_est = associate(t_gt, t_est, max_diff)
        ref_gt, ref_est = _evo_pairs(t_gt, t_est, max_diff)
        assert i_gt.tolist() == ref_gt
        assert i_est.tolist() == ref_est


def test_association_on_real_files(evo_data):
    from evo.core import sync
    from evo.tools import file_interface

    from igslam_jax.io.trajectory import read_tum_trajectory

    gt_path, est_path = evo_data / "fr2_desk_groundtruth.txt", evo_data / "fr2_desk_ORB.txt"
    t_gt, _ = read_tum_trajectory(gt_path)
    t_est, _ = read_tum_trajectory(est_path)
    i_gt, i_est = associate(t_gt, t_est)
    ref, est = sync.associate_trajectories(
        file_interface.read_tum_trajectory_file(str(gt_path)),
        file_interface.read_tum_trajectory_file(str(est_path)),
    )
    np.testing.assert_array_equal(t_gt[i_gt], ref.timestamps)
    np.testing.assert_array_equal(t_est[i_est], est.timestamps)


def test_sim3_alignment_recovers_injected_transform():
    rng = np.random.default_rng(0)
    gt = rng.normal(0, 1, (200, 3))
    R = Rotation.from_rotvec([0.3, -1.2, 0.5]).as_matrix()
    s, t = 0.37, np.array([1.0, -2.0, 0.5])
    noise = rng.normal(0, 1e-3, gt.shape)
    est = ((gt - t) @ R) / s + noise  # gt = s R est + t up to noise
    rmse, aligned, (s_fit, R_fit, t_fit) = ate_rmse(gt, est, "sim3")
    assert s_fit == pytest.approx(s, rel=1e-3)
    np.testing.assert_allclose(R_fit, R, atol=1e-3)
    np.testing.assert_allclose(aligned, s_fit * est @ R_fit.T + t_fit, atol=1e-12)
    assert rmse == pytest.approx(s * np.sqrt(np.mean(np.sum(noise**2, 1))), rel=0.05)
    # Without scale correction the error stays large; without alignment it is the raw distance.
    assert ate_rmse(gt, est, "se3")[0] > 0.3
    raw = np.sqrt(np.mean(np.sum((gt - est) ** 2, 1)))
    assert ate_rmse(gt, est, "none")[0] == pytest.approx(raw, rel=1e-12)


def test_errors(tmp_path, evo_data):
    far = tmp_path / "far.txt"
    far.write_text("1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 0 1\n3.0 0 0 0 0 0 0 1\n")
    with pytest.raises(UserError, match="no pose within"):
        ate_from_files(evo_data / "fr2_desk_groundtruth.txt", far)
    with pytest.raises(UserError, match="--align"):
        ate_rmse(np.zeros((4, 3)), np.zeros((4, 3)), "sim2")
    with pytest.raises(UserError, match="se3 alignment of 2 poses: .*at least 3"):
        ate_rmse(np.zeros((2, 3)), np.zeros((2, 3)), "se3")
    assert ate_result_from_files(far, far, "none").num_matched == 3


@pytest.fixture
def ate_cli(monkeypatch):
    """`igslam` with only the `ate` sub-command registered (others may not exist yet)."""
    monkeypatch.setattr(cli, "COMMANDS", {"ate": cli.COMMANDS["ate"]})
    return cli.main


def test_cli_prints_rmse(evo_data, capsys, ate_cli):
    gt, est = evo_data / "freiburg1_xyz-groundtruth.txt", evo_data / "freiburg1_xyz-rgbdslam.txt"
    assert ate_cli(["ate", str(gt), str(est), "--align", "se3"]) == 0
    out, err = capsys.readouterr()
    assert out == "0.013470\n"
    assert "associated poses" in err


def test_cli_user_error(tmp_path, capsys, ate_cli):
    missing = tmp_path / "missing.txt"
    assert ate_cli(["ate", str(missing), str(missing)]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err.count("\n") == 1 and str(missing) in err


def test_run_trajectory_metrics_without_an_alignment():
    """A run's ATE: the Sim(3) fit of a scaled, shifted copy is exact; None with the reason (not
    an error that loses the run) when the estimate never moved, so no alignment exists."""
    rng = np.random.default_rng(0)
    gt = np.tile(np.eye(4), (12, 1, 1))
    gt[:, :3, 3] = rng.normal(size=(12, 3))
    est = gt.copy()
    est[:, :3, 3] = 2.0 * gt[:, :3, 3] + 1.0
    ok = trajectory_metrics(est, gt, "sim3")
    assert ok["ate_error"] is None and ok["ate_rmse_m"] < 1e-9 and abs(ok["ate_scale"] - 0.5) < 1e-9
    still = trajectory_metrics(np.tile(np.eye(4), (12, 1, 1)), gt, "sim3")
    assert still["ate_rmse_m"] is None and "coincident" in still["ate_error"]


def test_unknown_alignment_is_a_config_error():
    """A bad `eval.align` is refused naming the key, when the config is loaded and at an
    evaluation (not turned into a missing ATE like a degenerate trajectory)."""
    from igslam_jax.config import load_config

    with pytest.raises(UserError, match="config key 'eval.align': expected one of .*'sim4'"):
        load_config(None, ["eval.align=sim4"])
    poses = np.tile(np.eye(4), (4, 1, 1))
    with pytest.raises(UserError, match="config key 'eval.align'"):
        trajectory_metrics(poses, poses, "sim4")
