"""The standard EKF of the course: right-perturbation pose error ``T = mu exp(xi^)``, additive
landmarks, every Jacobian at the current estimate.

Linearized at estimates that change with every update, it gains information along the
directions the data cannot observe (global translation and rotation): the textbook cause of
its optimism in SLAM (Huang, Mourikis and Roumeliotis 2008, 2010).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import ObservationJacobians, StereoCamera
from visslam.filter.charts import LandmarkChart, get_chart
from visslam.filter.layout import POSE, POSE_DIM
from visslam.filter.predict import predict_joint_covariance, predict_mean, propagate_twist_error
from visslam.filter.state import JointState
from visslam.filter.velocity_frame import TwistJacobian
from visslam.filter.variants.base import SlamVariant


class StandardEKF(SlamVariant):
    """``ekf``: the course's filter. ``P`` is the covariance of ``[xi; e_1..e_A]``, each
    landmark's error additive in its chart's coordinates (a component: Cartesian by default)."""

    name = "ekf"
    charts = ("cartesian", "inverse_depth")

    def __init__(self, chart: LandmarkChart | str = "cartesian", jacobians: ObservationJacobians | None = None) -> None:
        self.chart = get_chart(chart, jacobians) if isinstance(chart, str) else chart

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray,
                twist_jacobian: TwistJacobian | None = None) -> JointState:
        mu = predict_mean(state.world_T_imu, u, tau)
        if twist_jacobian is None:  # P_pp = F P_pp F' + W, P_pl = F P_pl with F = Ad(exp(-tau u))
            return state.with_mean(mu, state.m_world, predict_joint_covariance(state.P, u, tau, W))
        # xi' = (F + D) xi + w: the motion error enters like the noise, G = [I; 0]
        P = propagate_twist_error(state.P, se3.transition(u, tau), pose_rows(state.P.shape[0]),
                                  twist_jacobian(state.world_T_imu), W)
        return state.with_mean(mu, state.m_world, P)

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return se3.transition(u, tau)

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        return self.chart.observation(camera, state.world_T_imu, state.m_world[slots], _take(state.anchors, slots))

    def correct(self, state: JointState, dx: NDArray, P: NDArray) -> JointState:
        mu = state.world_T_imu @ se3.exp(dx[POSE])  # mu = mu exp((K r)^)
        dm = dx[state.layout.landmarks.slice].reshape(-1, 3)
        return state.with_mean(mu, state.m_world + dm, P)  # landmarks additive

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        anchors = self.chart.anchors_for(camera, state.world_T_imu, z.shape[0])
        m, G_pose, G_z, valid = self.chart.initialize(camera, state.world_T_imu, z, min_disparity_px, anchors)
        return m, G_pose, G_z, valid, chart_data(anchors)

    def in_front(self, camera: StereoCamera, state: JointState, slots: NDArray, min_depth_m: float) -> NDArray:
        return self.chart.in_front(camera, state.world_T_imu, state.m_world[slots], _take(state.anchors, slots),
                                   min_depth_m)

    def landmark_points(self, state: JointState) -> NDArray:
        return self.chart.points(state.m_world, state.anchors)

    def pose_covariance(self, state: JointState) -> NDArray:
        return state.P[POSE, POSE].copy()

    def landmark_covariances(self, state: JointState) -> NDArray:
        return self._point_covariances(state.m_world, state.anchors, state.landmark_blocks())

    def landmark_moments(self, world_T_imu, m_world, landmark_data, P_pose, P_cross, P_landmark):
        anchors = landmark_data.get("anchors")
        return (self.chart.points(m_world, anchors), self._point_covariances(m_world, anchors, P_landmark),
                P_landmark.copy())

    def _point_covariances(self, m_world: NDArray, anchors: NDArray | None, P_landmark: NDArray) -> NDArray:
        J = self.chart.point_jacobian(m_world, anchors)  # e_m = dm/dtheta e_theta
        return J @ P_landmark @ np.swapaxes(J, 1, 2)


def pose_rows(n: int) -> NDArray:
    """(n, 6) ``[I; 0]``: a body twist error moves the right-perturbation pose error alone."""
    G = np.zeros((n, POSE_DIM))
    G[POSE] = np.eye(POSE_DIM)
    return G


def chart_data(anchors: NDArray | None) -> dict[str, NDArray]:
    """The landmark data a chart keeps: its anchors (L, 4, 4), if it has any."""
    return {} if anchors is None else {"anchors": anchors}


def _take(a: NDArray | None, idx: NDArray) -> NDArray | None:
    return None if a is None else a[idx]
