"""The Cartesian landmark chart: a landmark's coordinates are its world point."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import so3
from visslam.core.stereo import ObservationJacobians, StereoCamera, observation_jacobians
from visslam.filter import update as _update
from visslam.filter.charts.base import LandmarkChart
from visslam.filter.initialize import triangulate_new


class CartesianChart(LandmarkChart):
    """``m = theta``: stereo triangulation, linearized (skewed and biased at low disparity).

    Parameters
    ----------
    jacobians : the stereo measurement function with its Jacobians,
        ``(camera, world_T_imu, m_world) -> (z_hat, H_pose, H_m)`` (default
        :func:`visslam.core.stereo.observation_jacobians`); another model is passed in here
    """

    name = "cartesian"

    def __init__(self, jacobians: ObservationJacobians | None = None) -> None:
        self.jacobians = observation_jacobians if jacobians is None else jacobians

    def anchors_for(self, camera: StereoCamera, world_T_imu: NDArray, n: int) -> None:
        return None

    def initialize(self, camera, world_T_imu, z, min_disparity_px, anchors=None):
        return triangulate_new(camera, world_T_imu, z, min_disparity_px)

    def observation(self, camera, world_T_imu, theta, anchors=None):
        return self.jacobians(camera, world_T_imu, theta)

    def in_front(self, camera, world_T_imu, theta, anchors, min_depth_m):
        return _update.in_front(camera, world_T_imu, theta, min_depth_m)

    def points(self, theta, anchors=None):
        return np.array(theta, dtype=float)

    def point_jacobian(self, theta, anchors=None):
        return np.broadcast_to(np.eye(3), (np.shape(theta)[0], 3, 3)).copy()

    def motion_jacobian(self, theta, anchors=None):
        J = np.zeros((np.shape(theta)[0], 3, 6))
        J[:, :, :3] = np.eye(3)
        J[:, :, 3:] = -so3.hat(theta)  # phi x m = -m^ phi
        return J

    def transform(self, theta, anchors, G):
        return np.asarray(theta) @ G[:3, :3].T + G[:3, 3]

    def coordinates(self, m_world, anchors=None):
        return np.array(m_world, dtype=float)
