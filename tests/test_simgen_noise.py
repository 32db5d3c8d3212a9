"""Noise statistics of simgen match the sigmas it stores, and the check has power."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.core.stereo import observe

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
LOOP = load_scenario(SCENARIOS / "loop_small.toml")
SIGMA_PX = [0.5, 1.0, 1.5, 0.8]


def chi2_two_sided_p(residuals: np.ndarray, sigma: float) -> float:
    """p-value of sum((r / sigma)^2) under chi2(n), two-sided (too small or too large)."""
    r = np.asarray(residuals, dtype=np.float64).ravel()
    s = float(np.sum((r / sigma) ** 2))
    cdf = stats.chi2.cdf(s, df=r.size)
    return float(2 * min(cdf, 1 - cdf))


PIXEL_SEED, IMU_SEED = 11, 5


def pixel_dataset_and_residuals(seed: int = PIXEL_SEED):
    """loop_small with per-channel pixel sigmas and 5 % outliers; (Q, 4) residuals of the inliers."""
    d = generate(override(LOOP, camera__noise_sigma_px=SIGMA_PX, camera__outlier_fraction=0.05), seed=seed)
    o, gt = d.observations, d.ground_truth
    z_true = observe(d.camera, gt.world_T_imu[o.frame], gt.m_world[o.landmark])
    inlier = ~gt.outlier
    return d, (o.z_px - z_true)[inlier]


@pytest.fixture(scope="module")
def pixel_data():
    return pixel_dataset_and_residuals()


def test_pixel_noise_matches_each_channel_sigma(pixel_data):
    d, r = pixel_data
    np.testing.assert_array_equal(d.noise.sigma_pixel, SIGMA_PX)
    for c in range(4):
        assert chi2_two_sided_p(r[:, c], SIGMA_PX[c]) > 1e-3, f"channel {c}"
        assert abs(np.mean(r[:, c])) < 4 * SIGMA_PX[c] / np.sqrt(len(r))  # zero mean
    corr = np.corrcoef(r.T)
    assert np.all(np.abs(corr[np.triu_indices(4, 1)]) < 4 / np.sqrt(len(r))), "channels must be independent"


def test_chi_square_check_rejects_a_wrong_sigma(pixel_data):
    # companion: the same check, told a sigma 8 % off, must fail on the same data
    _, r = pixel_data
    for c in range(4):
        assert chi2_two_sided_p(r[:, c], 1.08 * SIGMA_PX[c]) < 1e-6
        assert chi2_two_sided_p(r[:, c], SIGMA_PX[c] / 1.08) < 1e-6


def test_outliers_are_far_from_truth_and_flagged(pixel_data):
    d, _ = pixel_data
    o, gt = d.observations, d.ground_truth
    assert gt.outlier.sum() == round(0.05 * len(o))
    z_true = observe(d.camera, gt.world_T_imu[o.frame], gt.m_world[o.landmark])
    err = np.linalg.norm((o.z_px - z_true)[gt.outlier][:, :2], axis=1)
    assert np.median(err) > 50.0  # a mismatch, not just noise


def imu_scenario_and_dataset(seed: int = IMU_SEED):
    s = override(
        LOOP,
        trajectory__n_frames=4000,
        landmarks__corridor_density_per_m=0.0,
        trajectory__timestamp_jitter_s=0.01,
        imu__noise_sigma_v=[0.1, 0.02, 0.05],
        imu__noise_sigma_w=[0.003, 0.004, 0.01],
        imu__bias_w=[0.01, 0.0, -0.02],
        imu__bias_walk_w=[0.001, 0.002, 0.0005],
    )
    return s, generate(s, seed=seed)


@pytest.fixture(scope="module")
def imu_data():
    return imu_scenario_and_dataset()


def imu_white_noise(d) -> np.ndarray:
    """(N, 6) measured twists minus the true ones and the gyro bias."""
    gt = d.ground_truth
    true = np.concatenate([gt.linear_velocity_imu, gt.angular_velocity_imu], axis=1)
    bias = np.concatenate([np.zeros_like(gt.bias_angular_velocity), gt.bias_angular_velocity], axis=1)
    return d.twists_imu - true - bias


def bias_walk_steps(d) -> np.ndarray:
    """(N - 1, 3) gyro bias increments divided by sqrt(tau)."""
    return np.diff(d.ground_truth.bias_angular_velocity, axis=0) / np.sqrt(d.tau_s[:-1])[:, None]


def test_imu_noise_and_bias_walk_match_their_parameters(imu_data):
    s, d = imu_data
    gt = d.ground_truth
    white = imu_white_noise(d)
    sigma = list(s.imu.noise_sigma_v) + list(s.imu.noise_sigma_w)
    for a in range(6):
        assert chi2_two_sided_p(white[:, a], sigma[a]) > 1e-3, f"axis {a}"
        assert chi2_two_sided_p(white[:, a], 1.1 * sigma[a]) < 1e-6, f"axis {a}: wrong sigma not caught"
    np.testing.assert_array_equal(gt.bias_angular_velocity[0], s.imu.bias_w)
    steps = bias_walk_steps(d)
    for a in range(3):
        assert chi2_two_sided_p(steps[:, a], s.imu.bias_walk_w[a]) > 1e-3
        assert chi2_two_sided_p(steps[:, a], 1.1 * s.imu.bias_walk_w[a]) < 1e-6
    np.testing.assert_array_equal(d.noise.sigma_angular_velocity, s.imu.noise_sigma_w)
