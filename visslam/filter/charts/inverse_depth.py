"""Anchored inverse depth (Civera, Davison and Montiel, IEEE T-RO 2008), anchored at a fixed frame.

A landmark's coordinates are ``theta = (a, b, rho)``: normalized image coordinates and inverse
depth in its anchor ``A = world_T_cam`` (the left camera at the filter's estimate of the frame
that first saw it; a constant, not a state). Its world point is the homogeneous
``s = A [a, b, 1, rho]``, i.e. ``m = A [a, b, 1] / rho``. At initialization (from the anchor)
the stereo observation is *linear* in theta: ``a = (uL - cu)/fsu``, ``b = (v - cv)/fsv`` with v
the mean of vL and vR, ``rho = (uL - uR)/(fsu b)``, so the initial Gaussian is exact for the
pixel noise (the pose error enters linearized, as in any chart). Far points and disparities at
or below zero are representable (``rho`` near or below 0). Observations are predicted with the
homogeneous point, so the projection is defined for any ``rho``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera, observation_jacobians_homogeneous
from visslam.filter.charts.base import LandmarkChart

_COLS = [0, 1, 3]  # entries of h = [a, b, 1, rho] that are coordinates


def _dtheta_dq(q: NDArray) -> NDArray:
    """(L, 3, 4) Jacobian of ``theta = (q0/q2, q1/q2, q3/q2)`` (homogeneous anchor point q)."""
    inv = 1.0 / q[:, 2]
    J = np.zeros((q.shape[0], 3, 4))
    J[:, 0, 0] = J[:, 1, 1] = J[:, 2, 3] = inv
    J[:, 0, 2] = -q[:, 0] * inv**2
    J[:, 1, 2] = -q[:, 1] * inv**2
    J[:, 2, 2] = -q[:, 3] * inv**2
    return J


def _homogeneous_anchor(theta: NDArray) -> NDArray:
    """(L, 4) ``h = [a, b, 1, rho]`` of coordinates theta (L, 3)."""
    h = np.empty((theta.shape[0], 4))
    h[:, :2] = theta[:, :2]
    h[:, 2] = 1.0
    h[:, 3] = theta[:, 2]
    return h


def homogeneous_camera_point(camera: StereoCamera, z: NDArray) -> tuple[NDArray, NDArray]:
    """``h = [a, b, 1, rho]`` (L, 4) of observations z (L, 4) in their own left camera, and
    ``dh/dz`` (4, 4) (the same for every observation: the map is linear)."""
    K, B = camera.K, camera.baseline_m
    fsu, fsv, cu, cv = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    h = np.column_stack([(z[:, 0] - cu) / fsu, (0.5 * (z[:, 1] + z[:, 3]) - cv) / fsv, np.ones(z.shape[0]),
                         (z[:, 0] - z[:, 2]) / (fsu * B)])
    dh = np.zeros((4, 4))
    dh[0, 0] = 1.0 / fsu
    dh[1, 1] = dh[1, 3] = 0.5 / fsv
    dh[3, 0], dh[3, 2] = 1.0 / (fsu * B), -1.0 / (fsu * B)
    return h, dh


class InverseDepthChart(LandmarkChart):
    """``theta = (a, b, rho)`` in a fixed anchor camera frame per landmark."""

    name = "inverse_depth"

    def anchors_for(self, camera: StereoCamera, world_T_imu: NDArray, n: int) -> NDArray:
        return np.broadcast_to(np.asarray(world_T_imu) @ camera.imu_T_cam, (n, 4, 4)).copy()

    def initialize(self, camera, world_T_imu, z, min_disparity_px, anchors):
        z = np.asarray(z, dtype=np.float64)
        h, dh_dz = homogeneous_camera_point(camera, z)
        # the observation as a homogeneous point in the anchor: q = A^-1 T imu_T_cam h
        C = se3.inverse(anchors) @ (np.asarray(world_T_imu) @ camera.imu_T_cam)  # (L, 4, 4)
        q = np.einsum("lij,lj->li", C, h)
        valid = np.all(np.isfinite(z), axis=1) & (z[:, 0] - z[:, 2] > min_disparity_px) & (q[:, 2] > 0)
        q = np.where(valid[:, None], q, [0.0, 0.0, 1.0, 0.0])
        J = _dtheta_dq(q)
        theta = q[:, [0, 1, 3]] / q[:, 2:3]
        s_imu = np.einsum("ij,lj->li", camera.imu_T_cam, h)
        G_pose = J @ se3.inverse(anchors) @ np.asarray(world_T_imu) @ se3.odot(s_imu)  # dq/dxi = A^-1 T odot(s)
        G_z = J @ C @ dh_dz
        return theta, G_pose, G_z, valid

    @staticmethod
    def homogeneous_world(theta: NDArray, anchors: NDArray) -> NDArray:
        """(L, 4) ``s = A [a, b, 1, rho]``."""
        return np.einsum("lij,lj->li", anchors, _homogeneous_anchor(theta))

    def observation(self, camera, world_T_imu, theta, anchors):
        z, H_pose, H_s = observation_jacobians_homogeneous(camera, world_T_imu, self.homogeneous_world(theta, anchors))
        return z, H_pose, H_s @ anchors[:, :, _COLS]  # dz/dtheta = dz/ds ds/dtheta

    def landmark_observation(self, camera, world_T_imu, theta, anchors):
        z, _, H_s = observation_jacobians_homogeneous(camera, world_T_imu, self.homogeneous_world(theta, anchors),
                                                      pose_jacobian=False)
        return z, H_s @ anchors[:, :, _COLS]

    def in_front(self, camera, world_T_imu, theta, anchors, min_depth_m):
        s = self.homogeneous_world(theta, anchors)
        q = np.einsum("ij,lj->li", camera.cam_T_imu @ se3.inverse(world_T_imu), s)
        w = s[:, 3]  # depth q2 / w: in front when q2 > 0 and (at infinity or beyond, or deeper than min)
        return np.isfinite(q[:, 2]) & (q[:, 2] > 0) & ((w <= 0) | (q[:, 2] > min_depth_m * w))

    def points(self, theta, anchors):
        s = self.homogeneous_world(theta, anchors)
        ok = s[:, 3] > 1e-9
        return np.where(ok[:, None], s[:, :3] / np.where(ok, s[:, 3], 1.0)[:, None], np.nan)

    def point_jacobian(self, theta, anchors):
        s = self.homogeneous_world(theta, anchors)
        w = s[:, 3]
        ok = w > 1e-9
        wi = 1.0 / np.where(ok, w, 1.0)
        dm_ds = np.zeros((theta.shape[0], 3, 4))  # m = s[:3] / w
        dm_ds[:, :, :3] = np.eye(3) * wi[:, None, None]
        dm_ds[:, :, 3] = -s[:, :3] * (wi**2)[:, None]
        J = dm_ds @ anchors[:, :, _COLS]
        return np.where(ok[:, None, None], J, np.nan)

    def motion_jacobian(self, theta, anchors):
        h = _homogeneous_anchor(theta)
        s = np.einsum("lij,lj->li", anchors, h)
        # the homogeneous point moves by v^ s = odot(s) v; in the anchor, h moves by A^-1 odot(s) v
        return _dtheta_dq(h) @ se3.inverse(anchors) @ se3.odot(s)

    def transform(self, theta, anchors, G):
        s = np.einsum("ij,lj->li", G, self.homogeneous_world(theta, anchors))
        q = np.einsum("lij,lj->li", se3.inverse(anchors), s)
        return q[:, [0, 1, 3]] / q[:, 2:3]

    def coordinates(self, m_world, anchors):
        m = np.asarray(m_world, dtype=np.float64)
        q = np.einsum("lij,lj->li", se3.inverse(anchors), np.column_stack([m, np.ones(m.shape[0])]))
        return q[:, [0, 1, 3]] / q[:, 2:3]  # (x/z, y/z, 1/z) in the anchor camera
