"""Noisy synthetic loop (fixed seeds): SLAM beats dead reckoning; mapping with true poses puts
landmarks inside their 3-sigma ellipsoids at the expected rate, and a broken filter fails it."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2, norm

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.filter.config import FilterConfig
from visslam.filter.noise import from_dataset
from visslam.filter.run import run_filter

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "loop_small.toml"
P_3SIGMA = 2 * norm.cdf(3.0) - 1  # 0.9973: the 3-sigma-equivalent probability
# Allowed shortfall of the inside rate below P_3SIGMA: the binomial 3-sigma band for ~1000
# landmarks is 0.5 points; one more point covers the triangulation's non-Gaussian depth error.
RATE_TOLERANCE = 0.01


SEED = 11


def noisy_loop_dataset(seed: int = SEED):
    """loop_small with a KITTI-grade IMU (noisier than the preset) so dead reckoning drifts."""
    sc = override(load_scenario(SCENARIO), imu__noise_sigma_v=[0.2] * 3, imu__noise_sigma_w=[0.02] * 3)
    return generate(sc, seed=seed)


@pytest.fixture(scope="module")
def noisy_loop():
    return noisy_loop_dataset()


def position_rmse(result, gt) -> float:
    return float(np.sqrt(np.mean(np.sum((result.positions_xyz - gt.world_T_imu[:, :3, 3]) ** 2, axis=1))))


@pytest.fixture(scope="module")
def dead_reckoning_rmse(noisy_loop) -> float:
    """The position RMSE of predict with the file's noise, which the SLAM check and its companions share."""
    return position_rmse(run_filter(noisy_loop, "predict", FilterConfig(noise=from_dataset(noisy_loop))),
                         noisy_loop.ground_truth)


@pytest.mark.slow
def test_slam_position_error_clearly_below_dead_reckoning(noisy_loop, dead_reckoning_rmse):
    slam = run_filter(noisy_loop, "slam", FilterConfig(noise=from_dataset(noisy_loop)))
    assert position_rmse(slam, noisy_loop.ground_truth) < 0.5 * dead_reckoning_rmse
    assert 3.0 < float(np.mean(slam.nis)) < 5.0  # innovations consistent with their covariance (4 dof)


@pytest.mark.slow
@pytest.mark.parametrize("sigma_scale", [0.1, 100.0])
def test_companion_broken_filters_fail_the_slam_check(noisy_loop, dead_reckoning_rmse, sigma_scale):
    """Overconfident vision (sigma_px x 0.1) or vision all but ignored (x 100): the same
    position-error check fails. (x 30 is not enough for the invariant EKF, the default: it
    reaches 0.54 and 0.44 of dead reckoning on seeds 11 and 12; x 100 gives 0.84 and 0.80.)"""
    noise = from_dataset(noisy_loop)
    broken = noise.with_overrides({"sigma_pixel": sigma_scale * np.asarray(noise.sigma_pixel)}, "test")
    slam = run_filter(noisy_loop, "slam", FilterConfig(noise=broken))
    assert not position_rmse(slam, noisy_loop.ground_truth) < 0.5 * dead_reckoning_rmse


def mapping_landmark_nees(ds, pixel_variance_scale: float) -> np.ndarray:
    """(L,) 3-dof NEES of the initialized landmarks of mapping with true poses and V scaled."""
    noise = from_dataset(ds)
    noise = replace(noise, sigma_pixel=tuple(np.sqrt(pixel_variance_scale) * np.asarray(noise.sigma_pixel)))
    r = run_filter(ds, "mapping", FilterConfig(noise=noise, poses="truth"))
    ok = r.landmark_initialized
    d = r.m_world[ok] - ds.ground_truth.m_world[ok]
    return np.einsum("li,lij,lj->l", d, np.linalg.inv(r.landmark_covariance[ok]), d)


def inside_rate(ds, pixel_variance_scale: float) -> float:
    return float(np.mean(mapping_landmark_nees(ds, pixel_variance_scale) <= chi2.ppf(P_3SIGMA, 3)))


def test_mapping_with_true_poses_landmarks_inside_3_sigma(noisy_loop):
    rate = inside_rate(noisy_loop, 1.0)
    assert P_3SIGMA - RATE_TOLERANCE <= rate <= 1.0


def test_companion_overconfident_pixel_noise_fails_the_rate(noisy_loop):
    """The same check on a broken filter (V scaled by 0.1) must fail."""
    assert inside_rate(noisy_loop, 0.1) < P_3SIGMA - RATE_TOLERANCE


def test_companion_overcautious_pixel_noise_is_visible_too(noisy_loop):
    """V scaled by 10: nearly every landmark inside, so the rate alone cannot tell; the NIS can."""
    noise = from_dataset(noisy_loop)
    noise = replace(noise, sigma_pixel=tuple(np.sqrt(10.0) * np.asarray(noise.sigma_pixel)))
    r = run_filter(noisy_loop, "mapping", FilterConfig(noise=noise, poses="truth"))
    assert float(np.mean(r.nis)) < 1.0
