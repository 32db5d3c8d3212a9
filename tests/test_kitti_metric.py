"""The KITTI odometry error (visslam.eval.kitti_metric) against a loop-by-loop transcription of
the devkit's evaluate_odometry.cpp (tests/kitti_devkit_oracle.py), to 1e-9."""

from __future__ import annotations

import numpy as np
import pytest

import kitti_devkit_oracle as oracle
from visslam.core import se3
from visslam.eval.kitti_metric import kitti_odometry_error, last_frames, trajectory_distances


def _drive(rng: np.random.Generator, n: int, speed_m: float = 1.0, stop: tuple[int, int] | None = None):
    """A car-like path (x forward steps, yaw turns, small pitch/roll), optionally stopped."""
    T = [np.eye(4)]
    for k in range(n - 1):
        v = 0.0 if stop and stop[0] <= k < stop[1] else speed_m * (1 + 0.2 * np.sin(k / 50))
        u = np.r_[v, rng.normal(0, 0.02, 2), rng.normal(0, 0.002, 2), 0.03 * np.sin(k / 80) + rng.normal(0, 0.005)]
        T.append(T[-1] @ se3.exp(u))
    return np.array(T)


def _estimate(rng: np.random.Generator, gt: np.ndarray, drift: float = 0.01):
    """The truth with a drifting relative error and noise, in another world frame."""
    est = [gt[0]]
    for k in range(1, gt.shape[0]):
        d = se3.inverse(gt[k - 1]) @ gt[k]
        est.append(est[-1] @ d @ se3.exp(np.r_[rng.normal(drift, 0.01, 3), rng.normal(0, 1e-3, 3)]))
    return se3.exp(np.array([3.0, -2.0, 1.0, 0.1, 0.2, -0.3])) @ np.array(est)


def _check(est, gt):
    ours = kitti_odometry_error(est, gt)
    ref = oracle.calc_sequence_errors(list(gt), list(est))
    assert ours.n_subsequences == len(ref) > 0
    assert np.array_equal(ours.first_frame, [e[0] for e in ref])
    assert np.array_equal(ours.last_frame, [e[4] for e in ref])
    assert np.array_equal(ours.length_m, [e[3] for e in ref])
    np.testing.assert_allclose(ours.translation_error, [e[2] for e in ref], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ours.rotation_error_rad_per_m, [e[1] for e in ref], rtol=0, atol=1e-9)
    t_ref, r_ref = oracle.stats(ref)
    assert ours.translation_percent == pytest.approx(100 * t_ref, abs=1e-9)
    assert ours.rotation_deg_per_100m == pytest.approx(100 * np.degrees(r_ref), abs=1e-9)
    return ours


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matches_devkit_on_random_trajectories(seed):
    rng = np.random.default_rng(seed)
    gt = _drive(rng, 1200, speed_m=rng.uniform(0.5, 1.5))
    _check(_estimate(rng, gt), gt)


@pytest.mark.slow
def test_matches_devkit_on_a_drive_with_a_stop_and_random_poses():
    """A stop (distances stay constant for 100 frames) and, apart, poses drawn at random."""
    rng = np.random.default_rng(7)
    gt = _drive(rng, 1100, speed_m=1.2, stop=(400, 500))
    _check(_estimate(rng, gt, drift=0.03), gt)
    wild = se3.exp(rng.normal(0, 30, (300, 6)) * np.r_[10, 10, 10, 0.1, 0.1, 0.1])  # ~300 m jumps, any rotation
    _check(se3.exp(rng.normal(0, 0.5, (300, 6))) @ wild, wild)


def test_segment_end_is_strictly_beyond_the_length():
    """Exactly 1 m per frame: dist[first] + len is hit exactly, and the devkit takes the next frame."""
    gt = np.tile(np.eye(4), (901, 1, 1))
    gt[:, 0, 3] = np.arange(901, dtype=float)
    dist = trajectory_distances(gt)
    assert np.array_equal(last_frames(dist, np.array([0, 10, 100]), 100.0), [101, 111, 201])
    assert last_frames(dist, np.array([100]), 800.0)[0] == -1  # 900 = 100 + 800 is not beyond
    rng = np.random.default_rng(3)
    ours = _check(gt @ se3.exp(rng.normal(0, 0.01, (901, 6))), gt)
    # a non-strict comparison would also take the start at frame 100 for 800 m: one more subsequence
    assert not np.any((ours.first_frame == 100) & (ours.length_m == 800.0))


def test_independent_of_world_frames_and_zero_for_a_perfect_estimate():
    rng = np.random.default_rng(4)
    gt = _drive(rng, 600)
    est = _estimate(rng, gt)
    a = kitti_odometry_error(est, gt)
    b = kitti_odometry_error(se3.exp(rng.normal(size=6)) @ est, se3.exp(rng.normal(size=6)) @ gt)
    np.testing.assert_allclose(a.translation_error, b.translation_error, atol=1e-12)
    perfect = kitti_odometry_error(se3.exp(rng.normal(size=6)) @ gt, gt)
    assert perfect.translation_percent < 1e-9 and perfect.rotation_deg_per_100m < 1e-3  # acos near 1: ~1e-8 rad


def test_short_path_has_no_subsequence():
    gt = np.tile(np.eye(4), (50, 1, 1))
    gt[:, 0, 3] = np.arange(50.0)
    k = kitti_odometry_error(gt, gt)
    assert k.n_subsequences == 0 and np.isnan(k.translation_percent) and np.isnan(k.rotation_deg_per_100m)


def test_real_truth_trajectory(real_data_dir):
    """On the KITTI 07 truth itself (1101 poses), with a drifting estimate."""
    from visslam.io.trajectory_files import read_pose_file

    gt = read_pose_file(real_data_dir / "0027_gt_cam0.tum").world_T_body
    _check(_estimate(np.random.default_rng(5), gt), gt)
