"""Ground truth of front-end tracks from depth maps: landmarks under the first pixel, outlier flags."""

from __future__ import annotations

import numpy as np

from frontend_synth import small_dataset
from visslam.core import stereo
from visslam.frontend.stats import first_observations
from visslam.frontend.truth import depth_at_first, tracked_truth
from visslam.io.dataset import Observations


def test_landmarks_observations_and_flags():
    ds = small_dataset(5, truth=True)
    cam, T = ds.camera, ds.ground_truth.world_T_imu
    rng = np.random.default_rng(0)
    cam_T_world = np.linalg.inv(T[0] @ cam.imu_T_cam)
    world_T_cam = np.linalg.inv(cam_T_world)
    p_cam = np.column_stack([rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6), rng.uniform(8, 30, 6)])
    m_true = p_cam @ world_T_cam[:3, :3].T + world_T_cam[:3, 3]
    frame, column, z = [], [], []
    for j in range(6):
        for k in range(j % 2, 5):  # columns start at frame 0 or 1
            frame.append(k)
            column.append(j)
            z.append(stereo.observe(cam, T[k], m_true[j]))
    z = np.array(z)
    # first pixels on pixel centres, as corners are: move the truth there
    obs = Observations.from_arrays(frame, column, z, 5, 6)
    first, z0 = first_observations(obs)
    assert first.tolist() == [0, 1, 0, 1, 0, 1]
    depth = np.array([(np.linalg.inv(T[first[j]] @ cam.imu_T_cam) @ np.append(m_true[j], 1.0))[2] for j in range(6)])
    bad = np.zeros(len(obs), bool)
    zz = obs.z_px.copy()
    i = np.flatnonzero((obs.landmark == 2) & (obs.frame == 3))[0]
    zz[i, 0] += 5.0  # a mismatch
    bad[i] = True
    obs = Observations.from_arrays(obs.frame, obs.landmark, zz, 5, 6)
    depth[4] = 0.0  # no surface under column 4's first pixel
    tt = tracked_truth(obs, depth, T, cam)
    assert np.allclose(tt.m_world[[0, 1, 2, 3, 5]], m_true[[0, 1, 2, 3, 5]], atol=1e-9)
    flagged = tt.outlier
    assert flagged[obs.landmark == 4].all()
    assert np.array_equal(flagged[obs.landmark != 4], bad[obs.landmark != 4])


def test_depth_is_read_once_per_start_frame_at_the_first_pixel():
    obs = Observations.from_arrays([0, 1, 1, 2], [0, 0, 1, 1], [[3.0, 2.0, 1.0, 2.0], [4.0, 2.0, 2.0, 2.0],
                                                                [1.0, 0.0, 0.5, 0.0], [2.0, 1.0, 1.0, 1.0]], 3, 2)
    calls = []

    def depth_of(k: int) -> np.ndarray:
        calls.append(k)
        d = np.zeros((4, 5), np.float32)
        d[2, 3] = 7.0  # column 0 starts at (u, v) = (3, 2) in frame 0
        d[0, 1] = 9.0  # column 1 starts at (1, 0) in frame 1
        return d

    assert depth_at_first(obs, depth_of).tolist() == [7.0, 9.0]
    assert calls == [0, 1]
