"""``inekf``: the invariant EKF (InEKF, RI-EKF; Barrau and Bonnabel 2015, 2017) for stereo SLAM.

:class:`InvariantEKF` is the registry's class; it takes either landmark chart and keeps the
right-invariant error of the chart: with the Cartesian chart the classical right-invariant EKF
on SE_{1+K}(3) (:class:`RightInvariantEKF`, below), with another chart the invariant pose error
carrying each landmark's chart error (:class:`visslam.filter.variants.invariant_pose.InvariantPoseEKF`).

The right-invariant EKF on SE_{1+K}(3):

The state ``X = (R, p, m_1..m_A)`` is one group element (:mod:`visslam.core.sek3`) and the
error is right-invariant, ``eta = X_true X_hat^-1 = exp(xi^)`` with ``xi = [rho; phi; rho_j]``.
Why this choice: the body-frame twist acts on the right (``X <- X Gamma``), which leaves a
right-invariant error unchanged, and the observation ``y = R' (m - p)`` depends on ``eta`` only
through differences of translations.

- Prediction: mean ``mu exp(tau u^)`` (the course's), error ``xi_{k+1} = xi_k + Ad(X_{k+1}) w``:
  ``F = I`` and ``P <- P + G W G'`` with ``G`` the pose columns of ``Ad(X_{k+1})``.
- Observation: ``dy = R_hat' (rho_j - rho)``, independent of ``phi`` and of the estimates
  except through the projection: ``H_pose = [-H_m, 0]``, ``H_m = M dpi(q) cam_R_imu R_hat'``.
- Update: ``X <- exp((K r)^) X`` (left multiplication, the invariant filter's retraction).
- A new landmark ``m = p + R c(z)`` has error ``rho_m = rho - R_hat dc/dz n``: pose Jacobian
  ``[I, 0]``, cross-covariance ``P_{rho, .}``.

The unobservable subspace is then the same at every estimate: global translation
``(rho, phi, rho_j) = (t, 0, t)`` and global rotation ``(0, phi, 0)``; no linearization point can
make the filter gain information along it.

Conversion to the harness's convention (first order, exact for the pose):
``T_true = exp(xi_p^) mu = mu exp((Ad(mu^-1) xi_p)^)``, so ``P_pose = Ad(mu^-1) P_pp Ad(mu^-1)'``;
``m_true = m + rho_j - m^ phi`` to first order, so ``P_m = J P J'`` with ``J = [0, -m^, I]``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from visslam.core import se3, sek3, so3
from visslam.core.stereo import ObservationJacobians, StereoCamera, observation_jacobians
from visslam.errors import ConfigError
from visslam.filter import update as _update
from visslam.filter.predict import predict_mean, propagate_twist_error
from visslam.filter.initialize import triangulate_new
from visslam.filter.layout import POSE
from visslam.filter.state import JointState
from visslam.filter.variants.base import (SlamVariant, invariant_twist_jacobian, right_perturbation_covariance,
                                          sqrt_psd)
from visslam.filter.velocity_frame import TwistJacobian

PHI = slice(3, 6)  # the rotation error's columns in the pose block [rho; phi]


class RightInvariantEKF(SlamVariant):
    """``inekf`` with the Cartesian chart: ``P`` is the covariance of the right-invariant error
    ``[rho; phi; rho_1..rho_A]``."""

    name = "inekf"
    charts = ("cartesian",)

    def __init__(self, chart: str = "cartesian", jacobians: ObservationJacobians | None = None) -> None:
        if getattr(chart, "name", chart) != "cartesian":  # landmarks are elements of the group: world points
            raise ConfigError("RightInvariantEKF supports the cartesian landmark chart only (inekf with another chart "
                              f"is InvariantPoseEKF), got {getattr(chart, 'name', chart)!r}")
        self.jacobians = observation_jacobians if jacobians is None else jacobians

    def predict(self, state: JointState, u: NDArray, tau: float, W: NDArray,
                twist_jacobian: TwistJacobian | None = None) -> JointState:
        mu = predict_mean(state.world_T_imu, u, tau)
        G = sek3.adjoint_pose_columns(mu, state.m_world)  # (6 + 3A, 6)
        if state.layout.n_clones:  # clones are past poses: the step's noise does not move them (zero rows)
            G = np.insert(G, np.full(state.layout.clones.size, POSE.stop), 0.0, axis=0)  # (n, 6)
        if twist_jacobian is None:
            B = G @ sqrt_psd(W)  # G W^(1/2)
            P = B @ B.T  # P = F P F' + G W G' with F = I; B B' is a symmetric (syrk) product
            P += state.P  # in place: no second n x n array
        else:  # xi' = xi + G (D Ad(mu^-1) xi_pose + w): the motion error enters like the noise
            P = propagate_twist_error(state.P, np.eye(6), G, invariant_twist_jacobian(state.world_T_imu,
                                                                                            twist_jacobian), W)
        return state.with_mean(mu, state.m_world, P)

    def pose_transition(self, state: JointState, u: NDArray, tau: float) -> NDArray:
        return np.eye(6)

    def observation_model(self, camera: StereoCamera, state: JointState, slots: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        z_hat, _, H_lm = self.jacobians(camera, state.world_T_imu, state.m_world[slots])
        H_pose = np.zeros(H_lm.shape[:-1] + (6,))
        H_pose[..., :3] = -H_lm  # dz/drho = -H_m, dz/dphi = 0
        return z_hat, H_pose, H_lm

    def correct(self, state: JointState, dx: NDArray, P: NDArray) -> JointState:
        clones = state.layout.clones
        if clones.count:  # the group element is pose and landmarks; each clone T_c = exp(dx_c^) T_c
            E = se3.exp(dx[clones.slice].reshape(-1, 6))
            state = replace(state, clones=E @ state.clones)
            dx = np.delete(dx, np.arange(clones.start, clones.stop))
        mu, m = sek3.retract_left(state.world_T_imu, state.m_world, dx)  # X = exp((K r)^) X
        return state.with_mean(mu, m, P)

    def initialization_jacobians(self, camera: StereoCamera, state: JointState, z: NDArray, min_disparity_px: float):
        m, _, G_z, valid = triangulate_new(camera, state.world_T_imu, z, min_disparity_px)
        G_pose = np.zeros((m.shape[0], 3, 6))
        G_pose[:, :, :3] = np.eye(3)  # rho_m = rho - R dc/dz n
        return m, G_pose, G_z, valid, {}

    def in_front(self, camera: StereoCamera, state: JointState, slots: NDArray, min_depth_m: float) -> NDArray:
        return _update.in_front(camera, state.world_T_imu, state.m_world[slots], min_depth_m)

    def landmark_points(self, state: JointState) -> NDArray:
        return state.m_world.copy()

    def pose_covariance(self, state: JointState) -> NDArray:
        return right_perturbation_covariance(state.world_T_imu, state.P[POSE, POSE])  # Ad(mu^-1) P_pp Ad(mu^-1)'

    def landmark_covariances(self, state: JointState) -> NDArray:
        A = state.n_active
        if A == 0:
            return np.zeros((0, 3, 3))
        P, lm = state.P, state.layout.landmarks
        P_fj = P[PHI, lm.slice].reshape(3, A, 3).transpose(1, 0, 2)  # (A, 3, 3): cov(phi, rho_j)
        return _point_covariances(state.m_world, P[PHI, PHI], P_fj, state.landmark_blocks())

    def landmark_chart_covariances(self, state: JointState) -> NDArray:
        return self.landmark_covariances(state)  # the Cartesian chart: the world point itself

    def landmark_moments(self, world_T_imu, m_world, landmark_data, P_pose, P_cross, P_landmark):
        cov = _point_covariances(m_world, P_pose[:, PHI, PHI], P_cross[:, PHI, :], P_landmark)
        return m_world.copy(), cov, cov.copy()


def _point_covariances(m_world: NDArray, P_ff: NDArray, P_fj: NDArray, P_jj: NDArray) -> NDArray:
    """(A, 3, 3) ``J P J'`` with ``J = [-m^, I]`` over (phi, rho_j) from the blocks: P_ff (3, 3)
    shared or (A, 3, 3), P_fj (A, 3, 3) ``cov(phi, rho_j)``, P_jj (A, 3, 3)."""
    Mh = so3.hat(m_world)  # (A, 3, 3)
    X = Mh @ P_fj  # m^ P_phi,j
    cov = P_jj - X - np.swapaxes(X, 1, 2) - Mh @ P_ff @ Mh  # m^' = -m^
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


_FORWARDED = ("start", "predict", "pose_transition", "observation_model", "correct", "initialization_jacobians",
              "in_front", "landmark_points", "pose_covariance", "landmark_covariances", "landmark_chart_covariances",
              "landmark_moments")


class InvariantEKF(SlamVariant):
    """``inekf``: the invariant EKF with either landmark chart (see the module docstring).

    Parameters
    ----------
    chart : "cartesian" (the right-invariant EKF on SE_{1+K}(3)) or "inverse_depth" (the
        invariant pose error carrying each landmark's error)
    jacobians : another stereo measurement function (the Cartesian chart's; see
        :class:`visslam.filter.charts.cartesian.CartesianChart`)

    Attributes
    ----------
    error : the error definition used, a :class:`RightInvariantEKF` or an
        :class:`~visslam.filter.variants.invariant_pose.InvariantPoseEKF`; every method is its
    """

    name = "inekf"
    charts = ("cartesian", "inverse_depth")

    def __init__(self, chart: str = "cartesian", jacobians: ObservationJacobians | None = None) -> None:
        from visslam.filter.variants.invariant_pose import InvariantPoseEKF

        cartesian = getattr(chart, "name", chart) == "cartesian"
        self.error = RightInvariantEKF(chart, jacobians) if cartesian else InvariantPoseEKF(chart, jacobians)
        self.chart = getattr(self.error, "chart", None)
        for name in _FORWARDED:  # the error's own methods, bound: no extra call per frame
            setattr(self, name, getattr(self.error, name))

    def start(self, state):
        return self.error.start(state)

    def predict(self, state, u, tau, W, twist_jacobian=None):
        return self.error.predict(state, u, tau, W, twist_jacobian)

    def pose_transition(self, state, u, tau):
        return self.error.pose_transition(state, u, tau)

    def observation_model(self, camera, state, slots):
        return self.error.observation_model(camera, state, slots)

    def correct(self, state, dx, P):
        return self.error.correct(state, dx, P)

    def initialization_jacobians(self, camera, state, z, min_disparity_px):
        return self.error.initialization_jacobians(camera, state, z, min_disparity_px)

    def in_front(self, camera, state, slots, min_depth_m):
        return self.error.in_front(camera, state, slots, min_depth_m)

    def landmark_points(self, state):
        return self.error.landmark_points(state)

    def pose_covariance(self, state):
        return self.error.pose_covariance(state)

    def landmark_covariances(self, state):
        return self.error.landmark_covariances(state)

    def landmark_chart_covariances(self, state):
        return self.error.landmark_chart_covariances(state)

    def landmark_moments(self, world_T_imu, m_world, landmark_data, P_pose, P_cross, P_landmark):
        return self.error.landmark_moments(world_T_imu, m_world, landmark_data, P_pose, P_cross, P_landmark)
