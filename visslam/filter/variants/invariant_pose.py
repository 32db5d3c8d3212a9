"""``inekf`` with a non-Cartesian landmark chart: the invariant pose error, and each landmark's
error carried by it, so that the unobservable directions are the same at every estimate.

Landmarks in a chart such as anchored inverse depth are not elements of SE_{1+K}(3). The
right-invariant error of the pose, ``T = exp(xi^) T_hat``, is kept (``F = I``, update
``T <- exp((K r)^) T``), and a landmark's error ``e_j`` is defined in the world frame *moved by the
pose error*: ``m_true = exp(xi^) m(theta_hat + e_j)``. Then

- a global motion of the world is ``(xi, e) = (v, 0)``: the unobservable subspace is ``[I_6; 0]``
  whatever the estimates, and no Jacobian can gain information along it;
- the observation ``y = R_hat' (m(theta_hat + e) - p_hat)`` does not depend on ``xi``:
  ``H_pose = 0``, ``H_theta`` the chart's Jacobian at the current estimate (no first estimates,
  no projection); the pose is corrected through its correlation with the landmarks;
- a new landmark's error is ``-dtheta/dz n``, uncorrelated with the state;
- prediction ``xi <- xi + Ad(T_hat) w`` moves every landmark's error by
  ``-dtheta/dm [I, -m^] Ad(T_hat) w`` (the chart's :meth:`motion_jacobian`): ``P <- P + G W G'``;
- the update moves the landmarks with the pose correction: ``m <- exp(dxi^) m(theta + de)``.

With the Cartesian chart this is a linear change of the error coordinates of the classical
right-invariant EKF (:mod:`.inekf`), which ``inekf`` uses there.

Conversion to the harness: pose ``Ad(mu^-1) P_pp Ad(mu^-1)'``; landmark
``e_m = [I, -m^] xi + dm/dtheta e_j`` to first order.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3, so3
from visslam.core.stereo import ObservationJacobians, StereoCamera
from visslam.filter.charts import LandmarkChart, get_chart
from visslam.filter.layout import POSE, POSE_DIM
from visslam.filter.predict import predict_mean, propagate_twist_error
from visslam.filter.state import JointState
from visslam.filter.variants.ekf import chart_data
from visslam.filter.variants.base import (SlamVariant, invariant_twist_jacobian, right_perturbation_covariance,
                                          sqrt_psd)
from visslam.filter.velocity_frame import TwistJacobian


class InvariantPoseEKF(SlamVariant):
    """``inekf`` for charts other than Cartesian: ``P`` is the covariance of ``[xi; e_1..e_A]``."""

    name = "inekf"
    charts = ("inverse_depth",)

    def __init__(self, chart: LandmarkChart | str, jacobians: ObservationJacobians | None = None) -> None:
        self.chart = get_chart(chart, jacobians) if isinstance(chart, str) else chart

    def noise_jacobian(self, world_T_imu: NDArray, state: JointState) -> NDArray:
        """(n, 6) how the body twist noise w moves every error coordinate."""
        A = se3.adjoint(world_T_imu)
        G = np.empty((state.P.shape[0], POSE_DIM))
        G[POSE] = A
        G[state.layout.clones.slice] = 0.0  # clones are past poses: the step's noise does not move them
        if state.n_active:
            M = self.chart.motion_jacobian(state.m_world, state.anchors)  # (A, 3, 6)
            G[state.layout.landmarks.slice] = -(M @ A).reshape(-1, POSE_DIM)
        return G

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray,
                twist_jacobian: TwistJacobian | None = None) -> JointState:
        mu = predict_mean(state.world_T_imu, u, tau)
        G = self.noise_jacobian(mu, state)
        if twist_jacobian is None:
            B = G @ sqrt_psd(W)
            P = B @ B.T  # P = F P F' + G W G' with F = I; B B' is a symmetric (syrk) product
            P += state.P  # in place: no second n x n array
        else:  # the twist error moves the pose error and, against it, every landmark's (G's rows)
            P = propagate_twist_error(state.P, np.eye(6), G, invariant_twist_jacobian(state.world_T_imu,
                                                                                            twist_jacobian), W)
        return state.with_mean(mu, state.m_world, P)

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return np.eye(6)

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        z_hat, H_lm = self.chart.landmark_observation(camera, state.world_T_imu, state.m_world[slots],
                                                      state.anchors[slots])
        return z_hat, np.zeros(H_lm.shape[:-1] + (POSE_DIM,)), H_lm  # y does not depend on the pose error

    def correct(self, state: JointState, dx: NDArray, P: NDArray) -> JointState:
        E = se3.exp(dx[POSE])
        mu = E @ state.world_T_imu  # T = exp((K r)^) T
        de = dx[state.layout.landmarks.slice].reshape(-1, 3)
        theta = self.chart.transform(state.m_world + de, state.anchors, E)  # landmarks move along
        return state.with_mean(mu, theta, P)

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        anchors = self.chart.anchors_for(camera, state.world_T_imu, z.shape[0])
        theta, G_body, G_z, valid = self.chart.initialize(camera, state.world_T_imu, z, min_disparity_px, anchors)
        return theta, np.zeros_like(G_body), G_z, valid, chart_data(anchors)  # relative to the pose: no cross-covariance

    def in_front(self, camera: StereoCamera, state: JointState, slots: NDArray, min_depth_m: float) -> NDArray:
        return self.chart.in_front(camera, state.world_T_imu, state.m_world[slots], state.anchors[slots], min_depth_m)

    def landmark_points(self, state: JointState) -> NDArray:
        return self.chart.points(state.m_world, state.anchors)

    def pose_covariance(self, state: JointState) -> NDArray:
        return right_perturbation_covariance(state.world_T_imu, state.P[POSE, POSE])

    def landmark_covariances(self, state: JointState) -> NDArray:
        if state.n_active == 0:
            return np.zeros((0, 3, 3))
        P = state.P
        P_xe = state.layout.landmarks.cross(P, state.layout.pose)  # (A, 6, 3)
        return self._point_covariances(state.m_world, state.anchors, P[POSE, POSE], P_xe, state.landmark_blocks())

    def landmark_chart_covariances(self, state: JointState) -> NDArray:
        if state.n_active == 0:
            return np.zeros((0, 3, 3))
        P = state.P
        P_xe = state.layout.landmarks.cross(P, state.layout.pose)  # (A, 6, 3)
        return self._chart_covariances(state.m_world, state.anchors, P[POSE, POSE], P_xe, state.landmark_blocks())

    def landmark_moments(self, world_T_imu, m_world, landmark_data, P_pose, P_cross, P_landmark):
        anchors = landmark_data.get("anchors")
        return (self.chart.points(m_world, anchors), self._point_covariances(m_world, anchors, P_pose, P_cross, P_landmark),
                self._chart_covariances(m_world, anchors, P_pose, P_cross, P_landmark))

    def _point_covariances(self, theta: NDArray, anchors: NDArray, P_pose: NDArray, P_xe: NDArray,
                           P_landmark: NDArray) -> NDArray:
        """(A, 3, 3) of the points from the blocks: P_pose (6, 6) shared or (A, 6, 6), P_xe (A, 6, 3), P_landmark (A, 3, 3)."""
        m = self.chart.points(theta, anchors)
        J = self.chart.point_jacobian(theta, anchors)  # (A, 3, 3)
        Mx = np.zeros((theta.shape[0], 3, 6))
        Mx[:, :, :3] = np.eye(3)
        Mx[:, :, 3:] = -so3.hat(m)  # e_m = [I, -m^] xi + J e
        X = Mx @ P_xe @ np.swapaxes(J, 1, 2)
        cov = Mx @ P_pose @ np.swapaxes(Mx, 1, 2) + X + np.swapaxes(X, 1, 2) + J @ P_landmark @ np.swapaxes(J, 1, 2)
        return 0.5 * (cov + np.swapaxes(cov, 1, 2))

    def _chart_covariances(self, theta: NDArray, anchors: NDArray, P_pose: NDArray, P_xe: NDArray,
                           P_landmark: NDArray) -> NDArray:
        """(A, 3, 3) in the chart from the blocks (as :meth:`_point_covariances`)."""
        Mj = self.chart.motion_jacobian(theta, anchors)  # theta(m_true) = theta + e + Mj xi
        X = Mj @ P_xe
        cov = Mj @ P_pose @ np.swapaxes(Mj, 1, 2) + X + np.swapaxes(X, 1, 2) + P_landmark
        return 0.5 * (cov + np.swapaxes(cov, 1, 2))
