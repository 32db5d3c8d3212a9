"""Low-parallax accuracy: on the course-like preset (median disparity ~5 px) the default filter
(invariant EKF, anchored inverse-depth landmarks) stays far inside dead reckoning, where the
course's standard EKF (Cartesian landmarks, one-shot triangulation) does not."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from simgen.generate import generate
from simgen.scenario import load_scenario, override
from visslam.eval.metrics import ate
from visslam.filter.config import FilterConfig
from visslam.filter.noise import from_dataset
from visslam.filter.predict import dead_reckoning
from visslam.filter.run import run_filter

pytestmark = pytest.mark.slow  # SLAM on four seeds of kitti03_like, both filters

KITTI03 = Path(__file__).resolve().parents[1] / "scenarios" / "kitti03_like.toml"
SEEDS = (1, 2, 3, 4)
N_FRAMES = 400
BOUND = 0.3  # SLAM ATE (align none) <= 0.3 x dead reckoning


@pytest.fixture(scope="module")
def ratios():
    """SLAM / dead-reckoning ATE (align none) per seed, for both filters."""
    out = {"standard": [], "default": []}
    for seed in SEEDS:
        ds = generate(override(load_scenario(KITTI03), trajectory__n_frames=N_FRAMES), seed=seed)
        gt = ds.ground_truth
        dr = ate(dead_reckoning(gt.world_T_imu[0], ds.twists_imu, ds.tau_s), gt.world_T_imu).position_rmse_m
        for key, cfg in (("standard", FilterConfig(noise=from_dataset(ds), variant="ekf", landmark_chart="cartesian")),
                         ("default", FilterConfig(noise=from_dataset(ds)))):
            out[key].append(ate(run_filter(ds, "slam", cfg).world_T_imu, gt.world_T_imu).position_rmse_m / dr)
    return {k: np.array(v) for k, v in out.items()}


def test_default_filter_beats_dead_reckoning_threefold_on_every_seed(ratios):
    """Measured (400 frames of kitti03_like, seeds 1-4): 0.107, 0.024, 0.197, 0.093; seeds 5 and 6
    give 0.037 and 0.073. Worst margin to the bound 34 %."""
    assert np.all(ratios["default"] <= BOUND), ratios["default"]


def test_companion_the_standard_ekf_fails_the_same_bound(ratios):
    """The course's EKF on the same data: 0.619, 0.133, 0.838, 0.391 (seeds 5, 6: 0.409, 0.340),
    failing on 3 of the 4 seeds: the check above is not one any filter passes. Asserted on the
    mean ratio (0.495; 65 % of the bound above it), which holds with margin at twice the seeds
    too; "3 of 4" would sit exactly at its edge."""
    assert np.mean(ratios["standard"]) > BOUND, ratios["standard"]
