"""``visslam eval`` against external truth poses: association, camera-frame truth through the
run's extrinsic, sim3, drift, NEES with the truth's own sigma, and the command line."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from visslam.cli.main import main
from visslam.core import se3
from visslam.eval import association, metrics
from visslam.eval.consistency import transport_pose_covariance, truth_pose_covariance
from visslam.eval.external_truth import anchor_truth, evaluate_against_poses, pair_truth
from visslam.filter.result import FilterResult
from visslam.io.results import load_result, save_result, save_tum
from visslam.io.trajectory_files import PoseFile

N = 300
# a KITTI-like extrinsic: camera x right, y down, z forward, 1.1 m ahead and 0.7 m up
IMU_T_CAM = np.array([[0.0, 0.0, 1.0, 1.1], [-1.0, 0.0, 0.0, -0.3], [0.0, -1.0, 0.0, 0.7], [0.0, 0.0, 0.0, 1.0]])


def _drive(rng: np.random.Generator, n: int = N) -> np.ndarray:
    T = [np.eye(4)]
    for k in range(n - 1):
        T.append(T[-1] @ se3.exp(np.r_[1.0, rng.normal(0, 0.02, 2), rng.normal(0, 0.003, 2), 0.02 * np.sin(k / 30)]))
    return np.array(T)


def _result(world_T_imu: np.ndarray, P: np.ndarray | None = None, imu_T_cam=IMU_T_CAM, nis=None) -> FilterResult:
    n = world_T_imu.shape[0]
    zeros = np.zeros(n, np.int64)
    nis = np.zeros(0) if nis is None else nis
    return FilterResult("predict", 1317386425.0 + np.arange(n) * 0.1, world_T_imu,
                        np.tile(1e-4 * np.eye(6), (n, 1, 1)) if P is None else P, np.zeros((0, 3)),
                        np.zeros((0, 3, 3)), np.zeros(0, bool), zeros, zeros, zeros, zeros, nis,
                        np.zeros(nis.size, np.int64), np.zeros(nis.size, np.int64), np.zeros(n), 0.0,
                        {"gate_probability": "1.0"}, imu_T_cam=imu_T_cam)


def _kitti_cam_truth(world_T_imu: np.ndarray, imu_T_cam: np.ndarray = IMU_T_CAM) -> np.ndarray:
    """Camera poses in KITTI's world: the camera at frame 0."""
    world_T_cam = world_T_imu @ imu_T_cam
    return se3.inverse(world_T_cam[0]) @ world_T_cam


def _file(poses: np.ndarray, stamps=None) -> PoseFile:
    kind = "tum" if stamps is not None else "kitti"
    return PoseFile(Path("truth.txt"), kind, poses, stamps, np.arange(1, poses.shape[0] + 1))


# --- association ---------------------------------------------------------------------------

def test_time_association_matches_evo():
    sync = pytest.importorskip("evo.core.sync")
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = np.sort(rng.uniform(0, 10, rng.integers(1, 60)))
        b = np.sort(rng.uniform(-1, 11, rng.integers(1, 60)))
        b[rng.integers(b.size)] = a[rng.integers(a.size)] + 0.005  # a near hit
        b = np.sort(np.r_[b, a[rng.integers(a.size, size=3)] + rng.uniform(-0.02, 0.02, 3)])
        for dt in (0.0, 0.01, 0.2):
            i, j = association.nearest_stamps(a, b, dt)
            ei, ej = sync.matching_time_indices(a, b, max_diff=dt)
            assert i.tolist() == ei and j.tolist() == ej


def test_time_association_starts_from_the_shorter_and_honours_max_dt():
    run = np.arange(10) * 0.1
    truth = np.r_[0.002, 0.104, 0.3 + 0.02, 0.5, 0.5 + 1e-9]  # 0.32 is 20 ms off
    frames, rows = association.associate_by_time(run, truth, 0.01)
    assert frames.tolist() == [0, 1, 5, 5] and rows.tolist() == [0, 1, 3, 4]  # truth shorter: from the truth
    frames, rows = association.associate_by_time(run, truth, 0.03)
    assert frames.tolist() == [0, 1, 3, 5, 5]
    frames, rows = association.associate_by_time(run[:3], truth, 0.01)  # run shorter: from the run
    assert frames.tolist() == [0, 1] and rows.tolist() == [0, 1]


def test_index_association_and_relative_times():
    assert association.associate_by_index(5, 3)[0].tolist() == [0, 1, 2]
    run = 1317386425.5 + np.arange(4) * 0.1
    assert association.relative_times_offset(np.arange(4) * 0.1, run) == run[0]
    assert association.relative_times_offset(run, run) == 0.0
    assert association.relative_times_offset(np.arange(4) * 0.1, np.arange(4) * 0.1) == 0.0


def test_pair_truth_kitti_with_relative_times_and_left_out_frames():
    rng = np.random.default_rng(2)
    gt = _drive(rng, 50)
    res = _result(gt)
    times = np.arange(45) * 0.1 + rng.uniform(-0.002, 0.002, 45)
    times[0] = 0.0
    truth = pair_truth(_file(gt[:45]), res.timestamps_s, times_s=times)
    assert truth.n_pairs == 45 and truth.n_left_out == 5 and "offset" in truth.pairing
    assert np.array_equal(truth.frames, np.arange(45))
    by_index = pair_truth(_file(gt[:45]), res.timestamps_s)
    assert np.array_equal(by_index.frames, np.arange(45)) and "frame index" in by_index.pairing


# --- the comparison ------------------------------------------------------------------------

def test_camera_truth_is_compared_through_the_runs_extrinsic():
    rng = np.random.default_rng(3)
    gt = _drive(rng)
    truth = pair_truth(_file(_kitti_cam_truth(gt)), _result(gt).timestamps_s, body="cam")
    ev = evaluate_against_poses(_result(gt), truth, alignment="se3")
    assert ev.ate.position_rmse_m < 1e-9 and ev.ate.rotation_rmse_deg < 1e-6
    assert ev.kitti.translation_percent < 1e-9 and ev.drift.error_m < 1e-9
    # companions: the same truth read as IMU poses, or a run with another extrinsic, is far off
    as_imu = evaluate_against_poses(_result(gt), replace(truth, body="imu"), alignment="se3")
    assert as_imu.ate.rotation_rmse_deg > 10
    lever = IMU_T_CAM.copy()
    lever[:3, 3] = -lever[:3, 3]
    wrong = evaluate_against_poses(_result(gt, imu_T_cam=lever), truth, alignment="none")
    assert wrong.ate.position_rmse_m > 0.05


def test_covariance_transport_matches_the_camera_error():
    """Errors drawn with P in the IMU frame have the transported covariance in the camera frame."""
    rng = np.random.default_rng(4)
    P = np.diag([0.04, 0.01, 0.02, 1e-3, 4e-4, 2e-3])
    xi = rng.multivariate_normal(np.zeros(6), P, 20000)
    mu = se3.exp(rng.normal(size=6))
    xi_cam = se3.log(se3.inverse(mu @ IMU_T_CAM) @ (mu @ se3.exp(xi) @ IMU_T_CAM))
    P_cam = transport_pose_covariance(P[None], IMU_T_CAM)[0]
    np.testing.assert_allclose(np.cov(xi_cam.T), P_cam, atol=4 * np.sqrt(2 / 20000) * P_cam.max())


def test_sim3_recovers_a_scaled_trajectory():
    rng = np.random.default_rng(5)
    gt = _drive(rng)
    A = se3.exp(np.array([4.0, -1.0, 2.0, 0.2, -0.1, 0.7]))
    est = A @ gt
    est[:, :3, 3] *= 0.6  # a monocular-like scale error
    res = _result(est)
    truth = pair_truth(_file(gt), res.timestamps_s)
    sim3 = evaluate_against_poses(res, truth, alignment="sim3")
    assert sim3.ate_aligned.position_rmse_m < 1e-8 and sim3.ate_aligned.rotation_rmse_deg < 1e-6
    assert metrics.alignment_scale(sim3.ate_aligned.align_T) == pytest.approx(1 / 0.6, rel=1e-9)
    se3_only = evaluate_against_poses(res, truth, alignment="se3")
    assert se3_only.ate_aligned.position_rmse_m > 10  # without the scale it cannot fit


def test_final_drift_in_percent_of_the_truth_path():
    gt = np.tile(np.eye(4), (101, 1, 1))
    gt[:, 0, 3] = np.arange(101.0)
    est = gt.copy()
    est[-1, 1, 3] = 3.0
    d = metrics.final_drift(est, gt)
    assert (d.error_m, d.path_m, d.percent) == pytest.approx((3.0, 100.0, 3.0))
    # through the evaluation: the truth in another world, re-anchored first
    res = _result(est)
    ev = evaluate_against_poses(res, pair_truth(_file(se3.exp(np.ones(6)) @ gt), res.timestamps_s))
    assert ev.drift.percent == pytest.approx(3.0)


def test_anchor_truth_puts_the_first_poses_together():
    rng = np.random.default_rng(6)
    est, gt = se3.exp(rng.normal(size=(5, 6))), se3.exp(rng.normal(size=(5, 6)))
    g = anchor_truth(est, gt)
    np.testing.assert_allclose(g[0], est[0], atol=1e-12)
    np.testing.assert_allclose(se3.inverse(g[1]) @ g[3], se3.inverse(gt[1]) @ gt[3], atol=1e-12)


def _noisy_truth_case(seed: int, claimed: float):
    """A run whose errors follow P (growing as k^2 from 0: the world is the first pose) and a
    truth with its own white error of sigma (0.3 m, 0.02 rad) about a world fixed at its first
    pose; the run claims ``claimed * P``. Early on the truth's error dominates (20x P), late the
    run's (10x Q)."""
    rng = np.random.default_rng(seed)
    gt_imu = _drive(rng)
    k = np.arange(N)[:, None, None]
    A = rng.normal(size=(6, 6))
    D = np.diag(np.sqrt([1, 1, 1, 0.005, 0.005, 0.005]))  # rotation sigmas ~0.07x the position's
    P = D @ (A @ A.T + np.eye(6)) @ D * 2e-6 * k**2 + 1e-10 * np.eye(6)
    xi = np.einsum("nij,nj->ni", np.linalg.cholesky(P), rng.normal(size=(N, 6)))
    est = gt_imu @ se3.inverse(se3.exp(xi))  # log(est^-1 T_true) = xi
    Q = truth_pose_covariance(0.3, 0.02)
    eta = rng.normal(size=(N, 6)) * np.sqrt(np.diag(Q))
    eta[0] = 0.0  # the truth's world is its first pose
    truth_file = se3.exp(np.array([5.0, 1.0, -2.0, 0.1, 0.2, 0.3])) @ gt_imu @ se3.exp(eta)
    res = _result(est, claimed * P, imu_T_cam=np.eye(4))
    return res, pair_truth(_file(truth_file), res.timestamps_s), Q


def _verdicts(ev):
    return {c.quantity: c.verdict for c in ev.checks}


def test_truth_sigma_makes_a_consistent_run_consistent():
    res, truth, Q = _noisy_truth_case(7, 1.0)
    assert _verdicts(evaluate_against_poses(res, truth, truth_covariance=Q))["pose"] == "consistent"
    # without the truth's own error the same run looks optimistic: the truth is noisier than P early on
    assert _verdicts(evaluate_against_poses(res, truth))["pose"] == "optimistic"


def test_truth_sigma_does_not_hide_an_overconfident_run():
    res, truth, Q = _noisy_truth_case(8, 0.02)
    assert _verdicts(evaluate_against_poses(res, truth, truth_covariance=Q))["pose"] == "optimistic"


def test_results_keep_the_extrinsic(tmp_path):
    gt = _drive(np.random.default_rng(9), 20)
    save_result(_result(gt), tmp_path / "results.npz")
    np.testing.assert_array_equal(load_result(tmp_path / "results.npz").imu_T_cam, IMU_T_CAM)
    save_result(_result(gt, imu_T_cam=None), tmp_path / "old.npz")
    assert load_result(tmp_path / "old.npz").imu_T_cam is None


def test_run_filter_records_the_extrinsic_after_the_fix():
    from simgen.plugin import generate

    from visslam.filter.config import FilterConfig
    from visslam.diagnostics.fixes import FLIP
    from visslam.filter.run import run_filter

    ds = generate(str(Path(__file__).resolve().parent / "data" / "mc_near_field.toml"), seed=3)
    r = run_filter(ds, "predict", FilterConfig(fix_extrinsic="flip"))
    np.testing.assert_allclose(r.imu_T_cam, FLIP @ ds.camera.imu_T_cam)
    r = run_filter(ds, "predict", FilterConfig(fix_extrinsic="none"))
    np.testing.assert_allclose(r.imu_T_cam, ds.camera.imu_T_cam)


# --- the command line ----------------------------------------------------------------------

def _write_kitti(path, poses):
    path.write_text("".join(" ".join(f"{x:.12e}" for x in T[:3].ravel()) + "\n" for T in poses))
    return path


@pytest.fixture
def run_dir(tmp_path):
    rng = np.random.default_rng(10)
    gt = _drive(rng)
    est = gt @ se3.exp(np.cumsum(rng.normal(0, 3e-3, (N, 6)), axis=0))
    res = _result(est, nis=rng.chisquare(4, 400))
    save_result(res, tmp_path / "run" / "results.npz")
    cam = _kitti_cam_truth(gt)
    save_tum(tmp_path / "truth.tum", res.timestamps_s[:290], cam[:290])
    _write_kitti(tmp_path / "07.txt", cam)
    (tmp_path / "times.txt").write_text("".join(f"{t:.6e}\n" for t in np.arange(N) * 0.1))
    return tmp_path


@pytest.mark.slow
def test_cli_tum_truth_in_the_camera_frame(run_dir, capsys):
    argv = ["eval", str(run_dir / "run"), "--truth", str(run_dir / "truth.tum"), "--truth-frame", "cam",
            "--align", "sim3", "--plots", str(run_dir / "plots")]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "290 pairs by time stamp" in out and "10 of 300 run frames without truth left out" in out
    assert "align sim3" in out and "KITTI odometry" in out and "deg/100m" in out and "drift" in out
    assert "no landmark truth" in out
    assert not [line for line in out.splitlines() if line.startswith(("landmark", "lm "))]
    rows = {line.split()[0] for line in out.splitlines() if "[" in line and line.split()}
    assert {"pose", "position", "rotation", "nis"} <= rows
    for name in ("pose_errors.png", "nees.png", "nis.png"):
        assert (run_dir / "plots" / name).stat().st_size > 1000
    assert not (run_dir / "plots" / "landmark_errors.png").exists()


def test_cli_kitti_truth_by_index_and_by_times_agree(run_dir, capsys):
    base = ["eval", str(run_dir / "run"), "--truth", str(run_dir / "07.txt"), "--truth-frame", "cam", "--no-plots"]
    assert main(base) == 0
    by_index = capsys.readouterr().out
    assert main(base + ["--truth-times", str(run_dir / "times.txt")]) == 0
    by_times = capsys.readouterr().out
    assert "by frame index" in by_index and "offset by the run's first time stamp" in by_times
    assert by_index.split("ATE", 1)[1] == by_times.split("ATE", 1)[1]


def test_cli_truth_sigma_changes_only_the_nees(run_dir, capsys):
    base = ["eval", str(run_dir / "run"), "--truth", str(run_dir / "07.txt"), "--truth-frame", "cam", "--no-plots"]
    assert main(base) == 0
    plain = capsys.readouterr().out
    assert main(base + ["--truth-sigma", "0.5,0.02"]) == 0
    noisy = capsys.readouterr().out
    assert plain.split("consistency")[0] == noisy.split("consistency")[0]
    pose = [float(line.split()[3]) for out in (plain, noisy) for line in out.splitlines() if line.startswith("pose ")]
    assert pose[1] < pose[0]


@pytest.mark.parametrize("case,needle", [
    ("times_with_tum", "--truth-times"),
    ("times_count", "time stamps for the 300 poses"),
    ("cam_with_npz", "--truth-frame cam"),
    ("times_with_npz", "--truth-times"),
    ("no_extrinsic", "'imu_T_cam'"),
    ("no_pairs", "no truth pose pairs"),
    ("bad_sigma", "--truth-sigma"),
])
def test_cli_bad_truth_options_are_one_line_exit_2(run_dir, capsys, case, needle):
    from visslam.io.npz import save_dataset
    from test_eval_cli import _truth

    run, tum, kitti = str(run_dir / "run"), str(run_dir / "truth.tum"), str(run_dir / "07.txt")
    argv = {
        "times_with_tum": ["--truth", tum, "--truth-times", str(run_dir / "times.txt")],
        "times_count": ["--truth", kitti, "--truth-times", str(run_dir / "short.txt")],
        "cam_with_npz": ["--truth", str(run_dir / "data.npz"), "--truth-frame", "cam"],
        "times_with_npz": ["--truth", str(run_dir / "data.npz"), "--truth-times", str(run_dir / "times.txt")],
        "no_extrinsic": ["--truth", tum, "--truth-frame", "cam"],
        "no_pairs": ["--truth", str(run_dir / "late.tum")],
        "bad_sigma": ["--truth", tum, "--truth-sigma", "0.1,0.2,0.3"],
    }[case]
    (run_dir / "short.txt").write_text("0\n0.1\n")
    save_tum(run_dir / "late.tum", np.array([5e9, 5e9 + 1]), np.tile(np.eye(4), (2, 1, 1)))
    save_dataset(_truth(np.random.default_rng(0)), run_dir / "data.npz")
    if case == "no_extrinsic":
        res = load_result(run_dir / "run" / "results.npz")
        save_result(replace(res, imu_T_cam=None), run_dir / "run" / "results.npz")
    assert _exit_code(["eval", run, "--no-plots"] + argv) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if not line.startswith(("usage:", " "))]
    assert len(err) == 1 and needle in err[0] and "Traceback" not in err[0], err


def _exit_code(argv: list[str]) -> int:
    """``main``'s status, or argparse's (it exits for a bad option value)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def test_cli_choices_match_the_library():
    from visslam.cli import eval as eval_cli
    from visslam.eval.external_truth import TRUTH_FRAMES

    assert eval_cli.ALIGNMENTS == metrics.ALIGNMENTS and eval_cli.TRUTH_FRAMES == TRUTH_FRAMES


def test_no_pose_nees_without_the_runs_covariance_even_with_truth_sigma():
    from visslam.eval.external_truth import format_truth_evaluation

    gt = _drive(np.random.default_rng(11))
    res = _result(gt, P=np.zeros((N, 6, 6)))  # poses held fixed (mapping)
    ev = evaluate_against_poses(res, pair_truth(_file(gt), res.timestamps_s),
                                truth_covariance=truth_pose_covariance(0.1, 0.01))
    assert ev.pose_nees == {} and ev.checks == [] and "no pose NEES" in format_truth_evaluation(ev)
