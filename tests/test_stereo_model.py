"""Stereo camera model: every Jacobian against central finite differences, triangulation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from visslam.core import se3, stereo
from visslam.core.stereo import StereoCamera

# KITTI-like rig: optical camera looking along IMU +x (x right = -y_imu, y down = -z_imu).
IMU_R_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def kitti_camera() -> StereoCamera:
    imu_T_cam = np.eye(4)
    imu_T_cam[:3, :3] = IMU_R_CAM
    imu_T_cam[:3, 3] = [1.5, 0.0, -0.6]
    K = np.array([[552.554, 0.0, 682.049], [0.0, 552.554, 238.770], [0.0, 0.0, 1.0]])
    return StereoCamera(K=K, baseline_m=0.6, imu_T_cam=imu_T_cam)


CAM = kitti_camera()
small = st.floats(-0.3, 0.3)
pose_twists = st.tuples(*[st.floats(-5, 5)] * 3, small, small, small).map(np.array)
# Camera-frame points in front of the camera at 2..80 m
cam_points = st.tuples(st.floats(-10, 10), st.floats(-5, 5), st.floats(2.0, 80.0)).map(np.array)


def central_difference(f, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for i in range(x.size):
        d = np.zeros_like(x)
        d[i] = eps
        cols.append((f(x + d) - f(x - d)) / (2 * eps))
    return np.stack(cols, axis=-1)


def world_point(world_T_imu, m_cam):
    m = world_T_imu @ CAM.imu_T_cam @ np.append(m_cam, 1.0)
    return m[:3]


@given(st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(0.5, 50), st.floats(0.2, 2)).map(np.array))
def test_dpi_dq(q):
    assert np.allclose(stereo.dpi_dq(q), central_difference(stereo.pi, q), atol=1e-6)


@pytest.mark.slow
@given(pose_twists, cam_points)
def test_observation_jacobian_pose(u, m_cam):
    mu = se3.exp(u)
    m = world_point(mu, m_cam)
    z, H_pose, _ = stereo.observation_jacobians(CAM, mu, m[None])
    numeric = central_difference(lambda d: stereo.observe(CAM, mu @ se3.exp(d), m), np.zeros(6))
    assert np.allclose(H_pose[0], numeric, rtol=1e-5, atol=1e-4)
    assert np.allclose(z[0], stereo.observe(CAM, mu, m))


@given(pose_twists, cam_points)
def test_observation_jacobian_landmark(u, m_cam):
    mu = se3.exp(u)
    m = world_point(mu, m_cam)
    _, _, H_m = stereo.observation_jacobians(CAM, mu, m[None])
    numeric = central_difference(lambda x: stereo.observe(CAM, mu, x), m)
    assert np.allclose(H_m[0], numeric, rtol=1e-5, atol=1e-5)


@given(cam_points)
def test_triangulate_inverts_observe(m_cam):
    z = stereo.observe(CAM, np.eye(4), world_point(np.eye(4), m_cam))
    tri = stereo.triangulate(CAM, z)
    assert tri.valid
    assert np.allclose(tri.m_cam, m_cam, rtol=1e-9, atol=1e-9)


@given(cam_points)
def test_triangulation_jacobian(m_cam):
    z = stereo.stereo_matrix(CAM.K, CAM.baseline_m) @ stereo.pi(np.append(m_cam, 1.0))
    z = z + np.array([0.0, 0.3, 0.0, -0.2])  # vL != vR, as in real data
    tri = stereo.triangulate(CAM, z)
    numeric = central_difference(lambda x: stereo.triangulate(CAM, x).m_cam, z, eps=1e-5)
    assert np.allclose(tri.J_cam, numeric, rtol=1e-6, atol=1e-6)


@pytest.mark.slow
@given(pose_twists, cam_points)
def test_triangulate_world_jacobians(u, m_cam):
    mu = se3.exp(u)
    z = stereo.observe(CAM, mu, world_point(mu, m_cam))[None]
    m, G_pose, G_z, valid = stereo.triangulate_world(CAM, mu, z)
    assert valid.all() and np.allclose(m[0], world_point(mu, m_cam), atol=1e-7)
    num_pose = central_difference(lambda d: stereo.triangulate_world(CAM, mu @ se3.exp(d), z)[0][0], np.zeros(6))
    num_z = central_difference(lambda x: stereo.triangulate_world(CAM, mu, x[None])[0][0], z[0], eps=1e-5)
    assert np.allclose(G_pose[0], num_pose, rtol=1e-6, atol=1e-6)
    assert np.allclose(G_z[0], num_z, rtol=1e-5, atol=1e-5)


def test_nonpositive_disparity_is_invalid_without_division_error():
    z = np.array([[600.0, 200.0, 600.0, 200.0], [600.0, 200.0, 610.0, 200.0], [600.0, 200.0, 590.0, 200.0]])
    with np.errstate(all="raise"):
        tri = stereo.triangulate(CAM, z)
    assert tri.valid.tolist() == [False, False, True]
    assert np.all(np.isnan(tri.m_cam[:2])) and np.all(np.isfinite(tri.m_cam[2]))
    assert stereo.triangulate(CAM, z, min_disparity_px=20.0).valid.tolist() == [False, False, False]


def test_stereo_matrix_layout():
    M = CAM.M
    fsu, cu = CAM.K[0, 0], CAM.K[0, 2]
    assert M[2, 3] == -fsu * CAM.baseline_m and M[2, 0] == fsu and M[2, 2] == cu
    assert np.array_equal(M[1], M[3])
