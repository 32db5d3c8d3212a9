"""The interface every SLAM filter variant implements, and the update loop they share.

A variant owns the meaning of the error (its chart): how the covariance propagates, which
Jacobians the update uses, how a correction is applied to the mean, how a new landmark's
covariance is attached, and how its covariance converts to the harness's convention. The
frame loop (:class:`visslam.filter.slam.SlamFilter`), the measurement model
(:class:`visslam.filter.measurement.StereoMeasurement`), the gate and the covariance algebra
(:func:`visslam.filter.update.kalman_update`) are shared.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3
from visslam.core.stereo import StereoCamera
from visslam.filter import update as _update
from visslam.filter.frame_policy import EkfSlamFrame, FramePolicy
from visslam.filter.gate import IDENTITY_WEIGHTS, Gate, RobustWeights
from visslam.filter.initialize import augment
from visslam.filter.layout import POSE_DIM
from visslam.filter.measurement import MeasurementPrediction, StereoMeasurement
from visslam.filter.state import JointState
from visslam.filter.velocity_frame import TwistJacobian


class SlamVariant(ABC):
    """A filter variant: predict, update, initialize, marginalize, covariance conversion.

    All methods are pure: they return new states and never modify their arguments.
    """

    name: str = ""
    charts: tuple[str, ...] = ()  # the landmark charts (visslam.filter.charts) it supports

    # --- per variant -------------------------------------------------------------------
    @abstractmethod
    def predict(self, state: JointState, u: NDArray[np.float64], tau: float, W: NDArray[np.float64],
                twist_jacobian: TwistJacobian | None = None) -> JointState:
        """Propagate with twist ``u`` (6,) over ``tau`` s; mean ``mu exp(tau u^)``; W (6, 6) the
        covariance of the body-frame twist noise ``T_{k+1} = T_k exp(tau u^) exp(w^)``.

        ``twist_jacobian`` (a velocity frame other than the body's,
        :mod:`visslam.filter.velocity_frame`): pose (4, 4) -> ``D`` (6, 6), the step's motion
        error ``T_{k+1} = T_k exp(tau u^) exp((D xi)^)`` per unit of the right-perturbation pose
        error at that pose (:func:`~visslam.filter.velocity_frame.step_error`); the variant
        evaluates it where it linearizes and lets ``D xi`` enter where a body perturbation of the
        step enters. None: u does not depend on the pose (the body frame; the covariance is then
        computed exactly as before)."""

    @abstractmethod
    def pose_transition(self, state: JointState, u: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
        """(6, 6) error transition of the pose block that :meth:`predict` applies (landmark
        blocks are the identity for every variant here); for the observability analysis.
        Body-frame twists: with a ``twist_jacobian``, predict adds ``G D S`` (its docstring)."""

    @abstractmethod
    def observation_model(
        self, camera: StereoCamera, state: JointState, slots: NDArray[np.int64]
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Predicted observations at the current means and the Jacobians the update uses.

        Returns
        -------
        z_hat : (L, 4), H_pose : (L, 4, 6), H_lm : (L, 4, 3) (w.r.t. each landmark's own error)
        """

    @abstractmethod
    def correct(self, state: JointState, dx: NDArray[np.float64], P: NDArray[np.float64]) -> JointState:
        """Apply the correction ``dx`` (n,) (laid out as ``state.layout``) to the mean, with the new covariance P."""

    @abstractmethod
    def initialization_jacobians(
        self, camera: StereoCamera, state: JointState, z: NDArray[np.float64], min_disparity_px: float
    ) -> tuple[NDArray, NDArray, NDArray, NDArray, dict[str, NDArray]]:
        """Initialize L new landmarks from the current pose.

        Returns
        -------
        m_world : (L, 3) means (chart coordinates), G_pose : (L, 3, 6) new landmark error w.r.t.
        the pose error, G_z : (L, 3, 4) w.r.t. the observation, valid : (L,) bool,
        landmark_data : name -> (L, ...) their data for ``JointState.landmark_data`` (the
        chart's anchors, a variant's linearization points)
        """

    @abstractmethod
    def in_front(self, camera: StereoCamera, state: JointState, slots: NDArray[np.int64],
                 min_depth_m: float) -> NDArray[np.bool_]:
        """(L,) landmarks at ``slots`` predicted deeper than ``min_depth_m`` in the left camera."""

    @abstractmethod
    def landmark_points(self, state: JointState) -> NDArray[np.float64]:
        """(A, 3) world points of the active landmarks (NaN where the chart names none)."""

    @abstractmethod
    def pose_covariance(self, state: JointState) -> NDArray[np.float64]:
        """(6, 6) pose covariance in the harness's convention ``T_true = mu exp(xi^)``."""

    @abstractmethod
    def landmark_covariances(self, state: JointState) -> NDArray[np.float64]:
        """(A, 3, 3) landmark covariances in the harness's convention ``m_true = m + e``."""

    def landmark_chart_covariances(self, state: JointState) -> NDArray[np.float64]:
        """(A, 3, 3) covariance of ``theta(m_true) - theta_hat`` in the landmarks' chart (where a
        non-Cartesian chart's Gaussian lives); the additive chart error by default."""
        return state.landmark_blocks().copy()

    def landmark_moments(
        self, world_T_imu: NDArray, m_world: NDArray, landmark_data: dict[str, NDArray], P_pose: NDArray,
        P_cross: NDArray, P_landmark: NDArray,
    ) -> tuple[NDArray, NDArray, NDArray]:
        """What the map keeps of K landmarks, each from its own snapshot at marginalization:
        :meth:`landmark_points`, :meth:`landmark_covariances` and :meth:`landmark_chart_covariances`
        of a state holding that landmark alone.

        Parameters
        ----------
        world_T_imu : (K, 4, 4) the pose mean at each one's marginalization
        m_world : (K, 3) chart coordinates, landmark_data : name -> (K, ...) their data
        P_pose : (K, 6, 6) the pose block, P_cross : (K, 6, 3) pose x landmark, P_landmark : (K, 3, 3)
            the landmark's own block, each at its marginalization

        Returns
        -------
        points (K, 3), covariances (K, 3, 3), chart covariances (K, 3, 3)

        This default asks the state methods landmark by landmark; the variants here override it
        with the same numbers, batched (the filter converts every marginalized landmark at once).
        """
        K = m_world.shape[0]
        out = np.full((K, 3), np.nan), np.full((K, 3, 3), np.nan), np.full((K, 3, 3), np.nan)
        for k in range(K):
            P = np.empty((POSE_DIM + 3, POSE_DIM + 3))
            P[:POSE_DIM, :POSE_DIM], P[:POSE_DIM, POSE_DIM:] = P_pose[k], P_cross[k]
            P[POSE_DIM:, :POSE_DIM], P[POSE_DIM:, POSE_DIM:] = P_cross[k].T, P_landmark[k]
            s = JointState(world_T_imu[k], np.zeros(1, np.int64), m_world[k:k + 1], P,
                           {name: v[k:k + 1] for name, v in landmark_data.items()})
            out[0][k], out[1][k], out[2][k] = (self.landmark_points(s)[0], self.landmark_covariances(s)[0],
                                               self.landmark_chart_covariances(s)[0])
        return out

    # --- shared ------------------------------------------------------------------------
    def frame_policy(self) -> FramePolicy:
        """The per-frame rule of this estimator (EKF-SLAM for the landmark-state variants)."""
        return EkfSlamFrame()

    def start(self, state: JointState) -> JointState:
        """Prepare the initial state (variants with linearization points set them here)."""
        return state

    def update(
        self, camera: StereoCamera, state: JointState, slots: NDArray[np.int64], z: NDArray[np.float64],
        pixel_variance: NDArray[np.float64], gate: Gate, covariance_form: str,
        robust: RobustWeights = IDENTITY_WEIGHTS,
    ) -> tuple[JointState, _update.UpdateOutcome]:
        """One gated, batched update with the observations z (L, 4) of the landmarks at ``slots``;
        ``pixel_variance`` (4,) shared, or (L, 4) per observation."""
        model = StereoMeasurement(pixel_variance)
        pred = self.measurement_prediction(camera, state, slots, model)
        r, nis_row = model.residual(z, pred)
        dx, P, out = _update.gated_update(state.P, pred, r, nis_row, gate, covariance_form, robust,
                                          nis_dof=pred.rows + 1)  # the fused rows + the row difference
        if dx is None:
            return state, out
        return self.correct(state, dx, P), out

    def measurement_prediction(self, camera: StereoCamera, state: JointState, slots: NDArray[np.int64],
                               model: StereoMeasurement) -> MeasurementPrediction:
        """The measurement model's prediction of the landmarks at ``slots`` (L,) with this
        variant's Jacobians (:meth:`observation_model`)."""
        return model.prediction(*self.observation_model(camera, state, slots), state.layout, slots)

    def initialize(
        self, camera: StereoCamera, state: JointState, ids: NDArray[np.int64], z: NDArray[np.float64],
        pixel_variance: NDArray[np.float64], min_disparity_px: float,
    ) -> tuple[JointState, NDArray[np.bool_]]:
        """Append the landmarks ``ids`` (L,) triangulated from z (L, 4); returns the state and
        which of them were valid (the others are not added)."""
        m, G_pose, G_z, valid, data = self.initialization_jacobians(camera, state, z, min_disparity_px)
        if not np.any(valid):
            return state, valid
        P = augment(state.P, G_pose[valid], G_z[valid], pixel_variance)
        return state.append(ids[valid], m[valid], P, {k: v[valid] for k, v in data.items()}), valid

    def marginalize(self, state: JointState, keep: NDArray[np.bool_]) -> JointState:
        """Drop the landmarks where ``keep`` is False (marginalizing a Gaussian in any chart)."""
        return state.keep(keep)


def sqrt_psd(W: NDArray) -> NDArray:
    """A square root ``L`` of a PSD matrix, ``W = L L'`` (diagonal W: elementwise); used for the
    process noise ``G W G' = (G L)(G L)'``, a symmetric product."""
    if np.count_nonzero(W - np.diag(np.diagonal(W))) == 0:
        return np.diag(np.sqrt(np.maximum(np.diagonal(W), 0.0)))
    w, V = np.linalg.eigh(W)
    return V * np.sqrt(np.maximum(w, 0.0))


def right_perturbation_covariance(world_T_imu: NDArray, P_pose: NDArray) -> NDArray:
    """The harness's pose covariance (6, 6) of an invariant pose error ``T = exp(xi^) mu``:
    ``T = mu exp((Ad(mu^-1) xi)^)``, so ``Ad(mu^-1) P Ad(mu^-1)'`` (exact)."""
    A = se3.adjoint(se3.inverse(world_T_imu))
    return A @ P_pose @ A.T


def invariant_twist_jacobian(world_T_imu: NDArray, twist_jacobian: TwistJacobian) -> NDArray:
    """The step's motion error (6, 6) per unit of a right-invariant pose error ``T = exp(xi^) mu``:
    ``D Ad(mu^-1)``, since the right perturbation is ``Ad(mu^-1) xi`` (at the pre-step mean)."""
    return twist_jacobian(world_T_imu) @ se3.adjoint(se3.inverse(world_T_imu))
