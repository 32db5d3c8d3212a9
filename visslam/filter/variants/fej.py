"""First-estimate Jacobians (Huang, Mourikis and Roumeliotis 2008; as in OpenVINS) in the
standard EKF's chart (right-perturbation pose error, additive landmarks).

Every Jacobian of a landmark is evaluated at its first estimate ``m_lin`` (the triangulation
from the predicted pose of its first frame), and the pose Jacobians at the predicted,
pre-update pose of each frame, ``T_{k|k-1}``. Propagation uses the transition between the
linearization points, ``F_k = Ad(T_{k+1|k}^-1 T_{k|k-1})``, so the transitions telescope:
``F_{k-1} .. F_0 = Ad(T_{k|k-1}^-1 T_0)``. The unobservable directions at frame k,
``N_k = [Ad(T_{k|k-1}^-1); (I, -m_lin^)]``, are then exactly the propagated ``N_0``, and every
``H_k`` annihilates them: the linearized system keeps its 6 unobservable directions.
Innovations use the current means; only the Jacobians are frozen.
"""

from __future__ import annotations

from dataclasses import replace

from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.filter.predict import predict_mean, propagate_pose_rows, propagate_twist_error
from visslam.filter.state import JointState
from visslam.filter.variants.ekf import StandardEKF, _take, chart_data, pose_rows
from visslam.filter.velocity_frame import TwistJacobian

LIN_POSE, LIN_LANDMARKS = "world_T_imu_lin", "m_lin"  # fej's keys in the state's pose and landmark data


class FirstEstimateEKF(StandardEKF):
    """``fej``: the standard EKF's chart with first-estimate Jacobians.

    Its state data: ``pose_data["world_T_imu_lin"]`` is the predicted pose of the current
    frame, ``landmark_data["m_lin"]`` the landmarks' first estimates (a landmark's is stored when
    it is initialized: the first-estimate rule).
    """

    name = "fej"

    def start(self, state: JointState) -> JointState:
        return replace(state, pose_data={LIN_POSE: state.world_T_imu.copy()},
                       landmark_data={**state.landmark_data, LIN_LANDMARKS: state.m_world.copy()})

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return _transition(predict_mean(state.world_T_imu, u, tau), state)

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray,
                twist_jacobian: TwistJacobian | None = None) -> JointState:
        mu_next = predict_mean(state.world_T_imu, u, tau)
        if twist_jacobian is None:
            P = propagate_pose_rows(state.P, _transition(mu_next, state), W)
        else:  # the twist's Jacobian at the linearization point too (it annihilates heading there)
            P = propagate_twist_error(state.P, _transition(mu_next, state), pose_rows(state.P.shape[0]),
                                      twist_jacobian(state.pose_data[LIN_POSE]), W)
        return replace(state, world_T_imu=mu_next, P=P, pose_data={LIN_POSE: mu_next.copy()})

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        anchors = _take(state.anchors, slots)
        z_hat, _, _ = self.chart.observation(camera, state.world_T_imu, state.m_world[slots], anchors)  # at the means
        _, H_pose, H_lm = self.chart.observation(camera, state.pose_data[LIN_POSE],
                                                 state.landmark_data[LIN_LANDMARKS][slots], anchors)
        return z_hat, H_pose, H_lm

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        anchors = self.chart.anchors_for(camera, state.world_T_imu, z.shape[0])
        m, _, _, valid = self.chart.initialize(camera, state.world_T_imu, z, min_disparity_px, anchors)
        m_lin, G_pose, G_z, valid_lin = self.chart.initialize(camera, state.pose_data[LIN_POSE], z, min_disparity_px,
                                                              anchors)
        return m, G_pose, G_z, valid & valid_lin, {**chart_data(anchors), LIN_LANDMARKS: m_lin}


def _transition(mu_next: NDArray, state: JointState) -> NDArray:
    """``F_k = Ad(T_{k+1|k}^-1 T_{k|k-1})``: the transition between the linearization points."""
    return se3.adjoint(se3.inverse(mu_next) @ state.pose_data[LIN_POSE])
