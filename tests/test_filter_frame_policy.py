"""The per-frame rule belongs to the estimator: SlamFilter runs the variant's frame policy."""

from __future__ import annotations

import numpy as np

from tests.golden_results import synthetic_dataset
from visslam.filter.config import FilterConfig
from visslam.filter.frame_policy import EkfSlamFrame, FramePolicy
from visslam.filter.predict import dead_reckoning
from visslam.filter.run import initial_pose
from visslam.filter.slam import SlamFilter
from visslam.filter.variants import get_variant


class Nothing(FramePolicy):
    """Uses no observation: the filter is dead reckoning."""

    name = "nothing"

    def __init__(self):
        self.frames = []

    def process(self, flt, k):
        self.frames.append(k)


def run(policy_factory, n_frames=30):
    ds = synthetic_dataset()
    variant = get_variant("ekf", "cartesian")
    variant.frame_policy = policy_factory  # the estimator names its rule
    flt = SlamFilter(ds, FilterConfig(variant="ekf", landmark_chart="cartesian"), initial_pose(ds), variant=variant)
    poses = []
    for k in range(n_frames):
        flt.step(k)
        poses.append(flt.state.world_T_imu)
    return ds, flt, np.array(poses)


def test_the_variants_frame_policy_runs_every_frame_and_alone_decides_what_observations_do():
    ds, flt, poses = run(Nothing)
    assert isinstance(flt.frame_policy, Nothing) and flt.frame_policy.frames == list(range(30))
    assert flt.state.n_active == 0 and flt.counts.n_updates.sum() == 0
    expected = dead_reckoning(initial_pose(ds), ds.twists_imu[:30], ds.tau_s[:30])
    assert np.allclose(poses, expected, atol=1e-12)


def test_companion_the_ekf_slam_policy_maps_and_updates():
    _, flt, _ = run(EkfSlamFrame)
    assert flt.state.n_active > 0 and flt.counts.n_updates.sum() > 0 and flt.counts.n_initialized.sum() > 0
    assert isinstance(get_variant("fej", "inverse_depth").frame_policy(), EkfSlamFrame)
