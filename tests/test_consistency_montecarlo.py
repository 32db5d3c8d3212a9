"""The consistency harness on the real filter: consistent where theory says so, and it
catches deliberately broken filters (W or V mis-scaled, a sign error in a Jacobian block).

Fixed seeds: every study derives its run seeds from the scenario's seed, so these tests are
deterministic. Small scenarios under tests/data keep the whole file at a few seconds.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import visslam.filter.update as filter_update
from visslam.eval.montecarlo import consistency_checks, run_montecarlo
from visslam.filter.config import FilterConfig

DATA = Path(__file__).resolve().parent / "data"
NEAR_FIELD = DATA / "mc_near_field.toml"  # landmarks within 20 m: stereo nearly linear
PREDICT = DATA / "mc_predict.toml"

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def verdicts(mc, alpha=0.01):
    return {c.quantity: c.verdict for c in consistency_checks(mc, alpha)}


def study(path, mode, runs, config=None, **kw):
    return run_montecarlo(path, runs, mode, config, workers=1, progress=False, **kw)


def test_mapping_with_true_poses_is_consistent():
    mc = study(NEAR_FIELD, "mapping", 40, FilterConfig(poses="truth"))
    v = verdicts(mc)
    assert v["landmark"] == "consistent" and v["nis"] == "consistent"
    assert mc.landmark_nees[np.isfinite(mc.landmark_nees)].size > 1000


def test_predict_with_matched_noise_is_consistent():
    mc = study(PREDICT, "predict", 60)
    assert verdicts(mc) == {"pose": "consistent", "position": "consistent", "rotation": "consistent"}


@pytest.mark.parametrize("w_scale,expected", [(0.1, "optimistic"), (10.0, "pessimistic")])
def test_mis_scaled_process_noise_is_caught(w_scale, expected):
    mc = study(PREDICT, "predict", 60, w_scale=w_scale)
    assert verdicts(mc)["pose"] == expected


def test_too_small_pixel_noise_is_caught():
    mc = study(NEAR_FIELD, "mapping", 20, FilterConfig(poses="truth"), v_scale=0.1)
    v = verdicts(mc)
    assert v["landmark"] == "optimistic" and v["nis"] == "optimistic"


def test_slam_with_matched_noise_pose_consistent_on_short_near_field_run():
    # Short horizon: the pose has not yet drifted along unobservable directions.
    assert verdicts(study(NEAR_FIELD, "slam", 30, FilterConfig(variant="ekf")))["pose"] == "consistent"


@pytest.mark.parametrize("block", [slice(3, 6), slice(0, 3)], ids=["rotation", "translation"])
def test_sign_error_in_a_pose_jacobian_block_is_caught(monkeypatch, block):
    original = filter_update.observation_jacobians

    def broken(camera, mu, m_world):
        z_hat, H_pose, H_lm = original(camera, mu, m_world)
        H_pose = H_pose.copy()
        H_pose[..., block] *= -1.0  # the bug: one block of dz/dxi with the wrong sign
        return z_hat, H_pose, H_lm

    monkeypatch.setattr(filter_update, "observation_jacobians", broken)
    v = verdicts(study(NEAR_FIELD, "slam", 10, FilterConfig(variant="ekf")))  # the EKF uses H_pose as patched
    assert v["pose"] == "optimistic" and v["nis"] == "optimistic"


def test_sign_error_in_the_landmark_jacobian_is_caught_in_mapping(monkeypatch):
    original = filter_update.observation_jacobians

    def broken(camera, mu, m_world):
        z_hat, H_pose, H_lm = original(camera, mu, m_world)
        return z_hat, H_pose, -H_lm

    monkeypatch.setattr(filter_update, "observation_jacobians", broken)
    v = verdicts(study(NEAR_FIELD, "mapping", 10, FilterConfig(poses="truth")))
    assert v["landmark"] == "optimistic"


def test_sign_error_in_the_invariant_filter_jacobian_is_caught(monkeypatch):
    """The invariant filter's own pose Jacobian (``H_pose = [-H_m, 0]``) with the wrong sign."""
    from visslam.filter.variants.iekf import RightInvariantEKF

    original = RightInvariantEKF.observation_model

    def broken(self, camera, state, slots):
        z_hat, H_pose, H_lm = original(self, camera, state, slots)
        return z_hat, -H_pose, H_lm

    monkeypatch.setattr(RightInvariantEKF, "observation_model", broken)
    v = verdicts(study(NEAR_FIELD, "slam", 10, FilterConfig(variant="iekf")))
    assert v["pose"] == "optimistic" and v["nis"] == "optimistic"
