"""``msckf``: the multi-state constraint Kalman filter (Mourikis and Roumeliotis 2007; OpenVINS).

The state is the current pose and a sliding window of clones of past poses,
``[pose | clones]`` (:class:`visslam.filter.layout.Layout`); no landmark is ever in it.
Features are triangulated over the clones that saw them and used through the left null space
of their Jacobian (:mod:`.features`, :mod:`.window`).

The error of the pose and of every clone is right-invariant, ``T = exp(xi^) T_hat``:

- prediction: ``xi <- xi + Ad(T_hat_{k+1}) w`` (``F = I``; the clones are static and so is
  their cross-covariance with the pose), ``P_pp <- P_pp + Ad W Ad'``;
- update: ``T <- exp((K r)^) T`` for the pose and every clone;
- a global translation and rotation of the world are the same ``xi`` for every clone and
  leave every feature residual unchanged at any estimate: the unobservable subspace keeps
  dimension 6 without first estimates (tests/test_filter_observability.py).

Pose covariance in the harness's convention: ``Ad(mu^-1) P_pp Ad(mu^-1)'``. It keeps no map:
the run reports no landmark estimates (``landmark_initialized`` all False), like predict mode.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import ObservationJacobians, StereoCamera
from visslam.errors import ConfigError
from visslam.filter.charts import DEFAULT_CHART
from visslam.filter.layout import POSE, POSE_DIM
from visslam.filter.msckf.window import SlidingWindowFrame, correct
from visslam.filter.predict import predict_mean, propagate_twist_error
from visslam.filter.state import JointState
from visslam.filter.variants.base import SlamVariant, invariant_twist_jacobian, right_perturbation_covariance
from visslam.filter.velocity_frame import TwistJacobian

NO_LANDMARKS = "msckf keeps no landmarks in its state (features are projected out)"


class MultiStateEKF(SlamVariant):
    """``msckf``: sliding window of right-invariant pose clones (module docstring).

    Parameters
    ----------
    chart : the default chart's name (the only one it declares): the MSCKF keeps no landmark in
        its state, so it uses no chart
    jacobians : must be None: the features' batched stereo model is :func:`.features.project`
    window, min_track : the frame policy's (:class:`.window.SlidingWindowFrame`); None: the
        run's config (``[filter] msckf_window``, ``msckf_min_track``)
    """

    name = "msckf"
    charts = (DEFAULT_CHART,)

    def __init__(self, chart: str = DEFAULT_CHART, jacobians: ObservationJacobians | None = None,
                 window: int | None = None, min_track: int | None = None) -> None:
        if jacobians is not None:
            raise ConfigError("filter msckf: another observation_jacobians is not supported (its features use "
                              "their own batched stereo model)")
        self.window, self.min_track = window, min_track

    def frame_policy(self) -> SlidingWindowFrame:
        return SlidingWindowFrame(self.window, self.min_track)

    def start(self, state: JointState) -> JointState:
        if state.n_active:
            raise ValueError(NO_LANDMARKS)
        return replace(state, clones=np.zeros((0, 4, 4)))

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray,
                twist_jacobian: TwistJacobian | None = None) -> JointState:
        mu = predict_mean(state.world_T_imu, u, tau)
        A = se3.adjoint(mu)
        if twist_jacobian is None:
            P = state.P.copy()
            P[POSE, POSE] += A @ W @ A.T  # P_pp = P_pp + Ad W Ad' (F = I; clones static)
        else:
            G = np.zeros((state.P.shape[0], POSE_DIM))
            G[POSE] = A
            P = propagate_twist_error(state.P, np.eye(6), G, invariant_twist_jacobian(state.world_T_imu,
                                                                                      twist_jacobian), W)
        return state.with_mean(mu, state.m_world, P)

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return np.eye(6)

    def correct(self, state: JointState, dx: NDArray, P: NDArray) -> JointState:
        return correct(state, dx, P)

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray):
        raise NotImplementedError(NO_LANDMARKS)

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        raise NotImplementedError(NO_LANDMARKS)

    def in_front(self, camera: StereoCamera, state: JointState, slots: NDArray, min_depth_m: float) -> NDArray:
        raise NotImplementedError(NO_LANDMARKS)

    def landmark_points(self, state: JointState) -> NDArray:
        return np.zeros((0, 3))

    def pose_covariance(self, state: JointState) -> NDArray:
        return right_perturbation_covariance(state.world_T_imu, state.P[POSE, POSE])

    def landmark_covariances(self, state: JointState) -> NDArray:
        return np.zeros((0, 3, 3))
