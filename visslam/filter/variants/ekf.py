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
from visslam.core.stereo import StereoCamera
from visslam.filter import update as _update
from visslam.filter.predict import predict_joint_covariance, predict_mean
from visslam.filter.initialize import triangulate_new
from visslam.filter.state import JointState
from visslam.filter.variants.base import SlamVariant


class StandardEKF(SlamVariant):
    """``ekf``: the course's filter. ``P`` is the covariance of ``[xi; e_1..e_A]``."""

    name = "ekf"

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray) -> JointState:
        # P_pp = F P_pp F' + W, P_pl = F P_pl with F = Ad(exp(-tau u))
        return state.with_mean(predict_mean(state.world_T_imu, u, tau), state.m_world,
                               predict_joint_covariance(state.P, u, tau, W))

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return se3.transition(u, tau)

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        # looked up in the update module, the one place a test patches the Jacobians of every variant
        return _update.observation_jacobians(camera, state.world_T_imu, state.m_world[slots])

    def correct(self, state: JointState, dx: NDArray, P: NDArray) -> JointState:
        mu = state.world_T_imu @ se3.exp(dx[:6])  # mu = mu exp((K r)^)
        return state.with_mean(mu, state.m_world + dx[6:].reshape(-1, 3), P)  # landmarks additive

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        m, G_pose, G_z, valid = triangulate_new(camera, state.world_T_imu, z, min_disparity_px)
        return m, G_pose, G_z, valid, None

    def pose_covariance(self, state: JointState) -> NDArray:
        return state.P[:6, :6].copy()

    def landmark_covariances(self, state: JointState) -> NDArray:
        return state.landmark_blocks().copy()
