"""Property-based consistency test of the student's EKF (``ekf.py``) with ``visslam.testing``.

Run it with ``pytest examples/student_ekf`` (the project's suite runs it too, through
``tests/test_student_ekf_example.py``). Hypothesis draws small scenarios (a few seconds of
driving, near-field landmarks, drawn speeds and noise levels); on each, 20 Monte Carlo runs of
the student's filter must be consistent. The same test, given the broken copy
(``ekf_broken.py``, one sign in F), fails with the verdict table in its message.
"""

import numpy as np
import pytest
from hypothesis import Phase, given, settings

import ekf
import ekf_broken
from visslam.io.estimate import Estimate
from visslam.testing import ConsistencyError, assert_consistent
from visslam.testing import strategies as vst

RUNS = 20
# 3 drawn scenarios x 5 quantities (pose, position, rotation, landmark, nis): alpha 1e-3 each keeps the chance that a
# consistent filter fails anywhere near 2 %; a broken one fails by far more (docs/testing-your-filter.md)
ALPHA = 1e-3


# Drives long and fast enough (4-6 s at 4-8 m/s, gyro noise >= 4 mrad/s) that the rotation error
# moves the position visibly: where it does not, no pose covariance can be told wrong in 20 runs.
RANGES = vst.ScenarioRanges(min_frames=40, max_frames=60, speed_mps=(4.0, 8.0), sigma_w=(0.004, 0.01),
                            sigma_v=(0.02, 0.05))


def course_filter(student):
    """The student's parts (a) and (b) as one ``filter_fn``: the adapter from a visslam Dataset
    to the student's arrays and back. Part (b) maps with the true poses (the course gives (b)
    poses), so the landmark verdict is about the mapping alone, the pose verdict about (a)."""
    def filter_fn(d):
        tau = np.mean(np.diff(d.timestamps_s))  # the drawn scenarios have a constant rate
        W = tau**2 * np.diag(np.r_[d.noise.sigma_linear_velocity, d.noise.sigma_angular_velocity] ** 2)
        mu, Sigma = student.imu_prediction(d.timestamps_s[None], d.linear_velocity_imu.T,
                                           d.angular_velocity_imu.T, W)
        true_poses = np.moveaxis(d.ground_truth.world_T_imu, 0, -1)
        m, Sigma_m, nis = student.landmark_mapping(d.observations.to_dense(), true_poses, d.camera.K,
                                                   d.camera.baseline_m, d.camera.imu_T_cam,
                                                   np.diag(d.noise.sigma_pixel ** 2))
        return Estimate(d.timestamps_s, mu, pose_covariance=Sigma, m_world=m.T,
                        landmark_covariance=np.moveaxis(Sigma_m, -1, 0), nis=nis)
    return filter_fn


def consistency_property(student):
    """The property, for one implementation: consistent on every drawn scenario."""
    @settings(max_examples=3, deadline=None, derandomize=True, database=None, phases=(Phase.generate,))
    @given(scenario=vst.scenarios(ranges=RANGES))
    def check(scenario):
        assert_consistent(course_filter(student), scenario, runs=RUNS, alpha=ALPHA, label=student.__name__)
    check()


@pytest.mark.slow
def test_student_ekf_is_consistent_on_drawn_scenarios():
    consistency_property(ekf)


@pytest.mark.slow
def test_the_same_property_catches_the_broken_copy():
    with pytest.raises(ConsistencyError) as caught:
        consistency_property(ekf_broken)
    message = str(caught.value)
    assert "ekf_broken is not consistent" in message
    assert "pose: optimistic" in message
    for column in ("quantity", "ANEES", "interval", "verdict", "position", "rotation"):
        assert column in message  # the whole verdict table, not one line
