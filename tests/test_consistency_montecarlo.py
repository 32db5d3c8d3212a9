"""The consistency harness on the real filter: consistent where theory says so, optimistic where
the docs find the standard EKF SLAM overconfident, and it catches deliberately broken filters
(W or V mis-scaled, a sign error in a Jacobian block).

Fixed seeds: every study derives its run seeds from the scenario's seed, so these tests are
deterministic. Small scenarios under tests/data keep the whole file at a few seconds.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from visslam.core.stereo import observation_jacobians
from visslam.eval.montecarlo import consistency_checks, run_montecarlo
from visslam.filter.config import FilterConfig

DATA = Path(__file__).resolve().parent / "data"
NEAR_FIELD = DATA / "mc_near_field.toml"  # landmarks within 20 m: stereo nearly linear
NEAR_FIELD_SLAM = DATA / "mc_near_field_24s.toml"  # the same, 240 frames
NEAR_FIELD_SLAM_LOW_NOISE = DATA / "mc_near_field_24s_lownoise.toml"  # and every sigma / 100
PREDICT = DATA / "mc_predict.toml"

# Runs per study; their margins and the verdicts with twice as many runs are in
# docs/consistency.md ("How the statistical tests are sized"): python -m tests.sizing
MAPPING_RUNS = 40
PREDICT_RUNS = 60
PIXEL_NOISE_RUNS = 20
SLAM_RUNS = 20
BROKEN_JACOBIAN_RUNS = 10

pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore::RuntimeWarning")]  # slow: Monte Carlo studies of the real filter


def verdicts(mc, alpha=0.01):
    return {c.quantity: c.verdict for c in consistency_checks(mc, alpha)}


def study(path, mode, runs, config=None, **kw):
    return run_montecarlo(path, runs, mode, config, workers=1, progress=False, **kw)


def test_mapping_with_true_poses_is_consistent():
    mc = study(NEAR_FIELD, "mapping", MAPPING_RUNS, FilterConfig(poses="truth"))
    v = verdicts(mc)
    assert v["landmark"] == "consistent" and v["nis"] == "consistent"
    assert mc.landmark_nees[np.isfinite(mc.landmark_nees)].size > 1000


def test_predict_with_matched_noise_is_consistent():
    mc = study(PREDICT, "predict", PREDICT_RUNS)
    assert verdicts(mc) == {"pose": "consistent", "position": "consistent", "rotation": "consistent"}


@pytest.mark.parametrize("w_scale,expected", [(0.1, "optimistic"), (10.0, "pessimistic")])
def test_mis_scaled_process_noise_is_caught(w_scale, expected):
    mc = study(PREDICT, "predict", PREDICT_RUNS, w_scale=w_scale)
    assert verdicts(mc)["pose"] == expected


def test_too_small_pixel_noise_is_caught():
    mc = study(NEAR_FIELD, "mapping", PIXEL_NOISE_RUNS, FilterConfig(poses="truth"), v_scale=0.1)
    v = verdicts(mc)
    assert v["landmark"] == "optimistic" and v["nis"] == "optimistic"


def test_standard_ekf_slam_is_optimistic_on_a_near_field_run():
    """docs/consistency.md: the standard EKF SLAM is optimistic, already on a near-field run of
    24 s. With 20 runs the worst checkpoints stand far above their Bonferroni bounds (pose about
    15 against 8.9), and stay there with 40 runs; every block is overconfident, not just one.

    (This replaces a test that asserted the opposite and held only at the run count it used.)
    The invariant EKF on the same study is the next test.
    """
    v = verdicts(study(NEAR_FIELD_SLAM, "slam", SLAM_RUNS, FilterConfig(variant="ekf", landmark_chart="cartesian")))
    assert (v["pose"], v["position"], v["rotation"]) == ("optimistic",) * 3


def test_invariant_ekf_slam_is_consistent_on_the_same_near_field_run():
    """The consistent variant on the same study (same seeds, SLAM_RUNS runs): the right-invariant
    EKF with Cartesian landmarks (the course's chart; the default's inverse depth is the next
    test). Worst-checkpoint ANEES, Bonferroni interval, and the same with twice the runs:

    ========  ========================  ======================  ========================
    quantity  20 runs                   interval                40 runs (interval)
    ========  ========================  ======================  ========================
    pose      5.713 (margin 37 %)       [3.773, 8.880]          7.254 [4.360, 7.967] (20 %)
    position  2.771 (35 %)              [1.517, 5.135]          3.765 [1.887, 4.440] (26 %)
    rotation  2.281 (21 %)              [1.517, 5.135]          3.791 [1.887, 4.440] (25 %)
    ========  ========================  ======================  ========================

    Landmarks are not asserted: consistent at 20 runs (3.105 in [2.865, 3.139]), optimistic at
    40 (3.311 against 3.098).
    """
    v = verdicts(study(NEAR_FIELD_SLAM, "slam", SLAM_RUNS, FilterConfig(variant="inekf", landmark_chart="cartesian")))
    assert (v["pose"], v["position"], v["rotation"]) == ("consistent",) * 3


def test_default_filter_slam_is_consistent_on_the_same_near_field_run():
    """The default filter (invariant EKF, inverse-depth landmarks) on the same study:

    ========  ====================  ======================  ========================
    quantity  20 runs               interval                40 runs (interval)
    ========  ====================  ======================  ========================
    pose      5.738 (margin 38 %)   [3.773, 8.880]          7.258 [4.360, 7.967] (20 %)
    position  2.780 (35 %)          [1.517, 5.135]          3.737 [1.887, 4.440] (27 %)
    rotation  2.299 (22 %)          [1.517, 5.135]          3.780 [1.887, 4.440] (26 %)
    ========  ====================  ======================  ========================

    Landmarks not asserted: consistent at 20 runs (3.071; lm (chart) 3.069), optimistic at 40
    (3.261 against 3.098).
    """
    v = verdicts(study(NEAR_FIELD_SLAM, "slam", SLAM_RUNS, FilterConfig()))
    assert (v["pose"], v["position"], v["rotation"]) == ("consistent",) * 3


def test_companion_the_same_slam_with_all_noise_x0_01_is_consistent():
    """The check is not a rubber stamp: the same filter on the same run with every noise sigma
    divided by 100 (linearization error negligible) is consistent in every block."""
    v = verdicts(study(NEAR_FIELD_SLAM_LOW_NOISE, "slam", SLAM_RUNS, FilterConfig(variant="ekf", landmark_chart="cartesian")))
    assert (v["pose"], v["position"], v["rotation"]) == ("consistent",) * 3


@dataclass(frozen=True)
class SignError:
    """A stereo measurement model with the wrong sign (the bug) in one block of dz/dxi
    (``pose_block``) or in dz/dm (``landmark``); passed to the filter as its
    ``observation_jacobians`` (a module-level class: picklable for worker processes)."""

    pose_block: slice | None = None
    landmark: bool = False

    def __call__(self, camera, mu, m_world):
        z_hat, H_pose, H_lm = observation_jacobians(camera, mu, m_world)
        if self.pose_block is not None:
            H_pose = H_pose.copy()
            H_pose[..., self.pose_block] *= -1.0
        return z_hat, H_pose, -H_lm if self.landmark else H_lm


POSE_BLOCKS = {"rotation": slice(3, 6), "translation": slice(0, 3)}


@pytest.mark.parametrize("block", POSE_BLOCKS)
def test_sign_error_in_a_pose_jacobian_block_is_caught(block):
    config = FilterConfig(variant="ekf", landmark_chart="cartesian", observation_jacobians=SignError(POSE_BLOCKS[block]))
    v = verdicts(study(NEAR_FIELD, "slam", BROKEN_JACOBIAN_RUNS, config))  # the EKF uses H_pose as given
    assert v["pose"] == "optimistic" and v["nis"] == "optimistic"


def test_sign_error_in_the_landmark_jacobian_is_caught_in_mapping():
    config = FilterConfig(poses="truth", observation_jacobians=SignError(landmark=True))
    v = verdicts(study(NEAR_FIELD, "mapping", BROKEN_JACOBIAN_RUNS, config))
    assert v["landmark"] == "optimistic"


def test_sign_error_in_the_invariant_filter_jacobian_is_caught(monkeypatch):
    """The invariant filter's own pose Jacobian (``H_pose = [-H_m, 0]``, Cartesian chart) with the wrong sign."""
    from visslam.filter.variants.inekf import RightInvariantEKF

    original = RightInvariantEKF.observation_model

    def broken(self, camera, state, slots):
        z_hat, H_pose, H_lm = original(self, camera, state, slots)
        return z_hat, -H_pose, H_lm

    monkeypatch.setattr(RightInvariantEKF, "observation_model", broken)
    v = verdicts(study(NEAR_FIELD, "slam", BROKEN_JACOBIAN_RUNS, FilterConfig(variant="inekf", landmark_chart="cartesian")))
    assert v["pose"] == "optimistic" and v["nis"] == "optimistic"


def test_sign_error_in_the_default_filter_jacobian_is_caught(monkeypatch):
    """The default filter (invariant pose error, inverse-depth landmarks): dz/dtheta with the wrong sign."""
    from visslam.filter.variants.invariant_pose import InvariantPoseEKF

    original = InvariantPoseEKF.observation_model

    def broken(self, camera, state, slots):
        z_hat, H_pose, H_lm = original(self, camera, state, slots)
        return z_hat, H_pose, -H_lm

    monkeypatch.setattr(InvariantPoseEKF, "observation_model", broken)
    v = verdicts(study(NEAR_FIELD, "slam", BROKEN_JACOBIAN_RUNS, FilterConfig()))
    assert v["pose"] == "optimistic" and v["nis"] == "optimistic"
