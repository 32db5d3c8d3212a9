"""Pixel errors against ground truth (visslam.eval.pixel_errors) recover simgen's noise model."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.eval.pixel_errors import observation_ages, pixel_errors, robust_sigma

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def kitti_like():
    return generate(override(load_scenario(ROOT / "scenarios" / "kitti03_like.toml"), trajectory__n_frames=150),
                    seed=5)


def test_robust_sigma_of_gaussian_samples_with_a_tail_of_mismatches():
    rng = np.random.default_rng(0)
    e = np.concatenate([rng.normal(0.0, 0.7, 20000), rng.uniform(-200, 200, 1000)])
    assert robust_sigma(e) == pytest.approx(0.7, rel=0.1)  # the 5 % tail moves it by 6 %
    assert np.std(e) > 20


def test_ages_count_frames_since_the_first_observation():
    frame = np.array([3, 4, 5, 0, 1, 9])
    landmark = np.array([0, 0, 0, 2, 2, 1])
    np.testing.assert_array_equal(observation_ages(frame, landmark, 3), [0, 1, 2, 0, 1, 0])


def test_generated_noise_and_outliers_are_recovered(kitti_like):
    """kitti03_like: sigma 1.0 / 0.22 / 1.0 / 0.22 px, 1 % outliers. The course's mirrored
    extrinsic is stored, and found."""
    e = pixel_errors(kitti_like)
    s = e.summary()
    for ch, sigma in zip(("uL", "vL", "uR", "vR"), (1.0, 0.22, 1.0, 0.22)):
        assert s[f"{ch}_robust_sigma_px"] == pytest.approx(sigma, rel=0.05), ch
    flagged = kitti_like.ground_truth.outlier
    gauss_tail = 1 - (1 - 2 * 0.00135) ** 2  # |e| > 3 sigma in uL or uR (vL, vR: 13 sigma)
    assert s["mismatch_rate"] == pytest.approx(flagged.mean() + gauss_tail, abs=0.004)
    assert np.all(e.mismatch()[flagged] | (np.abs(e.error_px[flagged]).max(axis=1) <= 3))


def test_a_wrong_baseline_is_caught(kitti_like):
    """Companion: the truth projected with a baseline 10 % off moves uR by a tenth of the
    disparity (median 6.6 px), which the uR bias shows; uL is untouched."""
    good = pixel_errors(kitti_like).summary()
    bad = replace(kitti_like, camera=replace(kitti_like.camera, baseline_m=kitti_like.camera.baseline_m * 1.1))
    s = pixel_errors(bad).summary()
    assert abs(good["uR_median_px"]) < 0.05 and s["uR_median_px"] > 0.4
    assert s["uL_median_px"] == pytest.approx(good["uL_median_px"], abs=0.01)  # (the inlier set moves a little)


def test_no_ground_truth_gives_none(kitti_like):
    assert pixel_errors(replace(kitti_like, ground_truth=None)) is None


def test_mismatch_rate_by_age_and_first_observations_left_out():
    from visslam.eval.pixel_errors import PixelErrors

    e = np.zeros((6, 4))
    e[1, 0] = 5.0  # age 1: one of two mismatched
    e[0, 0] = 50.0  # age 0: a first observation, left out of the summary
    pe = PixelErrors(error_px=e, age=np.array([0, 1, 1, 2, 2, 2]), in_front=np.ones(6, bool), extrinsic="as stored")
    assert pe.mismatch_rate_at(1) == 0.5 and pe.mismatch_rate_at(2) == 0.0 and np.isnan(pe.mismatch_rate_at(7))
    s = pe.summary()
    assert s["observations"] == 5 and s["mismatch_rate"] == pytest.approx(0.2)
