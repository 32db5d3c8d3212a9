"""Landmark charts (Cartesian, anchored inverse depth): Jacobians against central differences,
the exactness of inverse-depth initialization, and the chart operations the filters rely on."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from visslam.core import se3
from visslam.core.stereo import StereoCamera, observe
from visslam.filter.charts import CHARTS, get_chart

R_IMU_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
STEP = 1e-6


def camera() -> StereoCamera:
    imu_T_cam = np.eye(4)
    imu_T_cam[:3, :3], imu_T_cam[:3, 3] = R_IMU_CAM, [0.2, -0.1, 0.3]
    return StereoCamera(np.array([[552.0, 0, 682.0], [0, 550.0, 238.0], [0, 0, 1]]), 0.54, imu_T_cam)


def scene(seed: int, L: int = 5):
    """A pose, an anchor pose near it, and L points 3-60 m ahead of both."""
    rng = np.random.default_rng(seed)
    T = se3.exp(rng.normal(size=6) * [3, 3, 1, 0.05, 0.05, 0.5])
    T_anchor = T @ se3.exp(rng.normal(size=6) * [0.5, 0.2, 0.1, 0.01, 0.01, 0.02])
    depth = rng.uniform(3, 60, L)
    m_cam = np.column_stack([rng.uniform(-0.4, 0.4, L) * depth, rng.uniform(-0.2, 0.2, L) * depth, depth])
    m_world = (T_anchor @ camera().imu_T_cam @ np.column_stack([m_cam, np.ones(L)]).T).T[:, :3]
    return rng, T, T_anchor, m_world


def chart_coordinates(name: str, cam, T_anchor, m_world):
    chart = get_chart(name)
    anchors = chart.anchors_for(cam, T_anchor, m_world.shape[0])
    z = observe(cam, T_anchor, m_world)
    theta, _, _, valid = chart.initialize(cam, T_anchor, z, 0.0, anchors)
    assert valid.all()
    return chart, theta, anchors


def central_difference(f, x: np.ndarray) -> np.ndarray:
    cols = []
    for i in range(x.shape[-1]):
        d = np.zeros_like(x)
        d[..., i] = STEP
        cols.append((f(x + d) - f(x - d)) / (2 * STEP))
    return np.stack(cols, axis=-1)


seeds = st.integers(0, 2**31 - 1)


@pytest.mark.slow
@pytest.mark.parametrize("name", CHARTS)
@given(seeds)
def test_observation_jacobians_match_central_differences(name, seed):
    _, T, T_anchor, m = scene(seed)
    cam = camera()
    chart, theta, anchors = chart_coordinates(name, cam, T_anchor, m)
    z, H_pose, H_theta = chart.observation(cam, T, theta, anchors)
    assert np.allclose(z, observe(cam, T, m), atol=1e-8)  # the chart names the same points
    for j in range(theta.shape[0]):
        fd_theta = central_difference(
            lambda t: chart.observation(cam, T, np.vstack([theta[:j], t, theta[j + 1:]]), anchors)[0][j], theta[j])
        fd_pose = central_difference(lambda x: chart.observation(cam, T @ se3.exp(x), theta, anchors)[0][j], np.zeros(6))
        assert np.allclose(H_theta[j], fd_theta, rtol=1e-5, atol=1e-5 * np.abs(fd_theta).max())
        assert np.allclose(H_pose[j], fd_pose, rtol=1e-5, atol=1e-5 * np.abs(fd_pose).max())


@pytest.mark.slow
@pytest.mark.parametrize("name", CHARTS)
@given(seeds)
def test_initialization_jacobians_match_central_differences(name, seed):
    """``G_pose = dtheta/dxi`` (pose ``T exp(xi^)``) and ``G_z = dtheta/dz``, from a pose that is
    not the anchor (first-estimate filters initialize from their linearization pose)."""
    _, T, T_anchor, m = scene(seed)
    cam = camera()
    chart = get_chart(name)
    anchors = chart.anchors_for(cam, T_anchor, m.shape[0])
    z = observe(cam, T, m)
    theta, G_pose, G_z, valid = chart.initialize(cam, T, z, 0.0, anchors)
    assert valid.all()
    assert np.allclose(chart.points(theta, anchors), m, rtol=1e-9, atol=1e-9)
    fd_pose = central_difference(lambda x: chart.initialize(cam, T @ se3.exp(x), z, 0.0, anchors)[0].T, np.zeros(6))
    fd_z = np.stack([central_difference(lambda zz: chart.initialize(cam, T, np.vstack([z[:j], zz, z[j + 1:]]), 0.0,
                                                                    anchors)[0][j], z[j]) for j in range(z.shape[0])])
    fd_pose = np.transpose(fd_pose, (1, 0, 2))
    assert np.allclose(G_pose, fd_pose, rtol=1e-5, atol=1e-6 * np.abs(fd_pose).max())
    assert np.allclose(G_z, fd_z, rtol=1e-5, atol=1e-6 * np.abs(fd_z).max())


@pytest.mark.slow
@pytest.mark.parametrize("name", CHARTS)
@given(seeds)
def test_point_motion_and_transform_jacobians(name, seed):
    rng, _, T_anchor, m = scene(seed)
    cam = camera()
    chart, theta, anchors = chart_coordinates(name, cam, T_anchor, m)
    J = chart.point_jacobian(theta, anchors)
    fd = np.stack([central_difference(lambda t: chart.points(np.vstack([theta[:j], t, theta[j + 1:]]), anchors)[j],
                                      theta[j]) for j in range(theta.shape[0])])
    assert np.allclose(J, fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())
    # transform moves the named points rigidly (a correction-sized motion that keeps them in front
    # of their anchors); motion_jacobian is its derivative at the identity
    G = se3.exp(rng.normal(size=6) * 0.05)
    assert np.allclose(chart.points(chart.transform(theta, anchors, G), anchors), m @ G[:3, :3].T + G[:3, 3],
                       rtol=1e-9, atol=1e-8)
    Mj = chart.motion_jacobian(theta, anchors)
    fd_motion = central_difference(lambda v: chart.transform(theta, anchors, se3.exp(v)).T, np.zeros(6))
    fd_motion = np.transpose(fd_motion, (1, 0, 2))
    assert np.allclose(Mj, fd_motion, rtol=1e-5, atol=1e-6 * np.abs(fd_motion).max())


@given(seeds)
def test_inverse_depth_initialization_is_the_linear_gaussian_solution(seed):
    """From the anchor, ``[uL, v, uR]`` (v the mean of vL and vR) is linear in ``(a, b, rho)``:
    ``uL = fsu a + cu``, ``v = fsv b + cv``, ``uR = fsu a + cu - fsu B rho``. With equal row
    variances the initial mean and covariance are then exactly the least-squares solution and
    its covariance ``(A' V^-1 A)^-1``, for any noise size (no linearization)."""
    rng, _, T_anchor, m = scene(seed)
    cam = camera()
    chart = get_chart("inverse_depth")
    anchors = chart.anchors_for(cam, T_anchor, m.shape[0])
    var = np.array([1.0, 0.3, 1.0, 0.3])
    z = observe(cam, T_anchor, m) + rng.normal(size=m.shape[:1] + (4,)) * np.sqrt(var) * 20  # large noise
    theta, _, G_z, valid = chart.initialize(cam, T_anchor, z, -np.inf, anchors)
    assert valid.all()
    fsu, fsv, cu, cv, B = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2], cam.baseline_m
    A = np.array([[fsu, 0, 0], [0, fsv, 0], [0, fsv, 0], [fsu, 0, -fsu * B]])  # rows uL, vL, vR, uR
    c = np.array([cu, cv, cv, cu])
    Vi = np.diag(1.0 / var[[0, 1, 3, 2]])
    P_ls = np.linalg.inv(A.T @ Vi @ A)
    for j in range(m.shape[0]):
        y = z[j, [0, 1, 3, 2]] - c
        assert np.allclose(theta[j], P_ls @ A.T @ Vi @ y, rtol=1e-10, atol=1e-12)
        assert np.allclose(G_z[j] @ np.diag(var) @ G_z[j].T, P_ls, rtol=1e-10, atol=1e-18)


def test_inverse_depth_represents_points_at_and_beyond_infinity():
    """Disparity 0 gives rho = 0 (a direction), negative disparity rho < 0: both initialize and
    project (the homogeneous point), but name no finite world point."""
    cam = camera()
    chart = get_chart("inverse_depth")
    z = np.array([[700.0, 240.0, 700.0, 240.0], [700.0, 240.0, 700.5, 240.0]])
    anchors = chart.anchors_for(cam, np.eye(4), 2)
    theta, _, _, valid = chart.initialize(cam, np.eye(4), z, -np.inf, anchors)
    assert valid.all() and theta[0, 2] == 0.0 and theta[1, 2] < 0.0
    z_hat, H_pose, H_theta = chart.observation(cam, np.eye(4), theta, anchors)
    assert np.allclose(z_hat, z) and np.all(np.isfinite(H_pose)) and np.all(np.isfinite(H_theta))
    assert np.allclose(H_pose[0, :, :3], 0.0)  # a direction carries no translation information
    assert np.all(np.isnan(chart.points(theta, anchors)))
    assert chart.in_front(cam, np.eye(4), theta, anchors, 0.1).all()
