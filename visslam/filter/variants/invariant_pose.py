"""``iekf`` with a non-Cartesian landmark chart: the invariant pose error, landmarks in their
chart, and the observability constraint that keeps the 6 unobservable directions.

Landmarks in a chart such as anchored inverse depth are not elements of SE_{1+K}(3), so the
right-invariant error covers the pose only: ``T = exp(xi^) T_hat`` (``F = I``, noise
``Ad(T_hat) W Ad(T_hat)'``, update ``T <- exp((K r)^) T``), and each landmark's error is additive
in its coordinates. In these coordinates a global motion ``v = [t; phi]`` of the world is
``xi = v`` for the pose and ``G_j v`` for landmark j, where ``G_j`` is the landmark's pose
Jacobian at its initialization (it moved with the world then, and ``F = I`` since). The
observation Jacobian at the current estimate annihilates the current-estimate version of those
directions, not ``[I; G_j]``, so each landmark's 4 x 9 Jacobian block is projected onto the
complement of its nullspace block, ``U <- U - U N (N'N)^-1 N'`` with ``N = [I_6; G_j]``
(observability-constrained EKF, Huang, Mourikis and Roumeliotis 2010): the smallest change of
the Jacobian that keeps the 6 directions unobservable.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.filter.charts import LandmarkChart, get_chart
from visslam.filter.predict import predict_mean
from visslam.filter.state import JointState
from visslam.filter.variants.base import SlamVariant


def constrain(U: NDArray, N: NDArray) -> NDArray:
    """``U - U N (N'N)^-1 N'`` batched: U (L, r, c), N (L, c, 6) -> (L, r, c), ``result N = 0``."""
    UN = U @ N
    NtN = np.swapaxes(N, 1, 2) @ N
    return U - UN @ np.linalg.solve(NtN, np.swapaxes(N, 1, 2))


class InvariantPoseEKF(SlamVariant):
    """``iekf`` for charts other than Cartesian. ``state.m_lin`` holds each landmark's
    unobservable-direction block ``G_j`` (A, 3, 6)."""

    name = "iekf"

    def __init__(self, chart: LandmarkChart | str) -> None:
        self.chart = get_chart(chart) if isinstance(chart, str) else chart

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray) -> JointState:
        mu = predict_mean(state.world_T_imu, u, tau)
        A = se3.adjoint(mu)
        P = state.P.copy()
        P[:6, :6] += A @ W @ A.T  # F = I; the twist noise enters the pose block only
        P[:6, :6] = 0.5 * (P[:6, :6] + P[:6, :6].T)
        return state.with_mean(mu, state.m_world, P)

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return np.eye(6)

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        z_hat, H_body, H_lm = self.chart.observation(camera, state.world_T_imu, state.m_world[slots],
                                                     state.anchors[slots])
        H_pose = H_body @ se3.adjoint(se3.inverse(state.world_T_imu))  # body xi_b = Ad(T^-1) xi
        L = slots.shape[0]
        N = np.concatenate([np.broadcast_to(np.eye(6), (L, 6, 6)), state.m_lin[slots]], axis=1)  # (L, 9, 6)
        U = constrain(np.concatenate([H_pose, H_lm], axis=2), N)
        return z_hat, U[:, :, :6], U[:, :, 6:]

    def correct(self, state: JointState, dx: NDArray, P: NDArray) -> JointState:
        mu = se3.exp(dx[:6]) @ state.world_T_imu  # T = exp((K r)^) T
        return state.with_mean(mu, state.m_world + dx[6:].reshape(-1, 3), P)

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        anchors = self.chart.anchors_for(camera, state.world_T_imu, z.shape[0])
        theta, G_body, G_z, valid = self.chart.initialize(camera, state.world_T_imu, z, min_disparity_px, anchors)
        G_pose = G_body @ se3.adjoint(se3.inverse(state.world_T_imu))
        return theta, G_pose, G_z, valid, G_pose.copy(), anchors  # G_j: the landmark's share of a global motion

    def in_front(self, camera: StereoCamera, state: JointState, slots: NDArray, min_depth_m: float) -> NDArray:
        return self.chart.in_front(camera, state.world_T_imu, state.m_world[slots], state.anchors[slots], min_depth_m)

    def landmark_points(self, state: JointState) -> NDArray:
        return self.chart.points(state.m_world, state.anchors)

    def pose_covariance(self, state: JointState) -> NDArray:
        A = se3.adjoint(se3.inverse(state.world_T_imu))
        return A @ state.P[:6, :6] @ A.T  # Ad(mu^-1) P_pp Ad(mu^-1)'

    def landmark_covariances(self, state: JointState) -> NDArray:
        J = self.chart.point_jacobian(state.m_world, state.anchors)  # landmarks are not moved by the pose error
        return J @ state.landmark_blocks() @ np.swapaxes(J, 1, 2)
